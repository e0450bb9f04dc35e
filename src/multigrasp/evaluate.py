"""Measure a model like the paper's Fig. 9, and the things Fig. 9 does not show.

Per split (training / validation object types), on the object images of a dataset:

- position: the peak of the channel that Eq. 2 selects against the observed grasp
  (pixels, and millimetres at the crop's metric scale), and the oracle (best channel);
- hand: depth error over the true hand pixels and mask IoU, psi fed the selected channel;
- certainty: Phi on every channel against the automatic label used in training (a
  channel is graspable when its peak lies within the training tolerance of an afforded
  position), absolute error, accuracy / precision / recall / F and the best-F threshold;
- modes: coverage (share of afforded grasp kinds that some graspable channel recalls
  within ``tol_px``), false recalls (graspable channels on look-alike places, and on no
  afforded place at all) and channel purity (which kinds each channel holds).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from scipy.stats import rankdata
from tqdm import tqdm

from multigrasp.camera import Crop, Intrinsics, crop_points, unproject
from multigrasp.conventions import heatmap_from_disk
from multigrasp.data.dataset import SPLITS, load_arrays
from multigrasp.grasp_pose import angle_deg, estimate_grasp_pose, rotation_angle_deg
from multigrasp.losses import select_channel
from multigrasp.recall import Recaller
from multigrasp.synth.hand import HandPose
from multigrasp.synth.objects import GRASP_KINDS
from multigrasp.train import heatmap_peaks

# Fig. 9 of the paper (Sec. 4.2), mean (std); accuracy and precision in per cent.
PAPER_FIG9 = {
    "training": {
        "position_px": (0.53, 0.55),
        "hand_depth_mm": (21.7, 10.4),
        "certainty_abs_error": (0.03, 0.13),
        "certainty_accuracy": 97.8,
        "certainty_precision": 99.1,
    },
    "validation": {
        "position_px": (2.04, 1.80),
        "hand_depth_mm": (33.3, 21.1),
        "certainty_abs_error": (0.07, 0.20),
        "certainty_accuracy": 93.8,
        "certainty_precision": 96.5,
    },
}
# The goals for the shipped model on held-out types (issue 5).
GOALS = {
    "position_px": 2.04,
    "position_mm": 10.0,
    "hand_depth_mm": 25.0,
    "certainty_accuracy": 95.0,
    "certainty_precision": 97.0,
    "coverage": 95.0,
    "false_recalls": 5.0,
}


@dataclass
class EvalConfig:
    tol_px: float = 3.0  # a recalled peak "hits" a place within this many crop pixels
    max_views: int | None = None  # per split; evenly spread over the split's object images
    batch: int = 64
    figure_views: int = 6  # object images per split in the figure
    grasp_pose: bool = True  # wrist pose, approach and width against the true hand
    grasp_pose_every: int = 1  # of the observations (the rule costs ~5 ms each)


def _mean_std(x) -> dict:
    x = np.asarray(x, float)
    if x.size == 0:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(x.mean()), "std": float(x.std()), "n": int(x.size)}


def _median_mean(x) -> dict:
    x = np.asarray(x, float)
    return {**_mean_std(x), "median": float(np.median(x)) if x.size else None}


def grasp_pose_errors(arrays, v: int, s: int, hand_mm, peak_uv, grasp_xyz=None) -> dict | None:
    """The grasp pose rule on one observation's hand image (mm, 0 = none) against the true
    hand: approach (deg), wrist position (mm), hand orientation (deg), width (mm)."""
    c = arrays["crop"][v]
    crop = Crop(float(c[0]), float(c[1]), float(c[2]), float(c[3]), hand_mm.shape[0])
    k = arrays["intrinsics"][v]
    K = Intrinsics(*map(float, k[:4]), int(k[4]), int(k[5]))
    obj_mm = arrays["object_depth_mm"][v].astype(np.float64)
    obj = crop_points(np.where(arrays["object_mask"][v] > 0, obj_mm, 0.0), crop, K)
    hand = crop_points(hand_mm, crop, K)
    if grasp_xyz is None:  # the recalled grasp point: depth at the peak (nearest valid)
        u, vv = int(peak_uv[0]), int(peak_uv[1])
        vs, us = np.nonzero(obj_mm > 0)
        if not len(vs):
            return None
        i = np.argmin((vs - vv) ** 2 + (us - u) ** 2)
        grasp_xyz = unproject(
            crop.to_frame(np.array([u, vv], float)), obj_mm[vs[i], us[i]] / 1e3, K
        )
    est = estimate_grasp_pose(hand, obj, grasp_xyz)
    if est is None:
        return None
    T = arrays["wrist_pose"][s].astype(np.float64)
    width = HandPose.from_joint_vector(arrays["joints"][s], arrays["hand_scale"][s]).aperture()
    return {
        "approach_deg": angle_deg(est.approach, arrays["approach"][s]),
        "wrist_position_mm": 1000 * float(np.linalg.norm(est.position_m - T[:3, 3])),
        "orientation_deg": rotation_angle_deg(est.rotation, T[:3, :3]),
        "width_mm": 1000 * abs(est.width_m - width),
    }


def hand_scores(region, depth_mm, true_mask, true_depth_mm, errors: list, ious: list) -> None:
    """Per observation (N, S, S): mean absolute depth error over the true hand pixels
    (none without a visible hand) appended to ``errors``, region IoU to ``ious``."""
    for r, d, t, td in zip(region, depth_mm, true_mask, true_depth_mm):
        if t.any():
            errors.append(float(np.abs(d[t] - td[t]).mean()))
        union = (t | r).sum()
        ious.append(float((t & r).sum() / union) if union else 1.0)


def _binary_scores(pred: np.ndarray, label: np.ndarray) -> dict:
    tp = float(np.sum(pred & label))
    fp = float(np.sum(pred & ~label))
    fn = float(np.sum(~pred & label))
    acc = float(np.mean(pred == label)) if pred.size else 0.0
    p = tp / (tp + fp) if tp + fp else 0.0
    r = tp / (tp + fn) if tp + fn else 0.0
    f = 2 * p * r / (p + r) if p + r else 0.0
    return {"accuracy": 100 * acc, "precision": 100 * p, "recall": 100 * r, "f": 100 * f}


def auc(score: np.ndarray, label: np.ndarray) -> float | None:
    """Area under the ROC curve: the chance that a graspable channel scores above an
    ungraspable one (ties count half); None without both kinds."""
    pos, neg = int(label.sum()), int((~label).sum())
    if pos == 0 or neg == 0:
        return None
    r = rankdata(score)
    return float((r[label].sum() - pos * (pos + 1) / 2) / (pos * neg))


def best_threshold(cert: np.ndarray, label: np.ndarray) -> tuple[float, float]:
    """The threshold in (0, 1) that maximises F on these channels, and that F (%)."""
    best = (0.5, -1.0)
    for t in np.linspace(0.05, 0.95, 91):
        f = _binary_scores(cert > t, label)["f"]
        if f > best[1] + 1e-9:
            best = (round(float(t), 4), f)
    return best


def _split_views(arrays, split: str, max_views: int | None) -> np.ndarray:
    views = np.nonzero(arrays["split"] == SPLITS[split])[0]
    if max_views is not None and len(views) > max_views:
        views = views[np.linspace(0, len(views) - 1, max_views).round().astype(int)]
    return views


def view_measures(peaks, cert, arrays, v: int, threshold: float, tol: float, cert_tol: float):
    """One object image's channels (peaks (C, 2), certainties (C,)) against its afforded
    and look-alike places: certainty labels, which afforded kinds are recalled, the kind
    each channel's peak is on (len(GRASP_KINDS) = none), off-target and look-alike hits,
    and per afforded kind the nearest channel's distance and certainty."""
    C = len(peaks)
    ak = arrays["afforded_kind"][v]
    ok = ak >= 0
    kinds_here = ak[ok].astype(int)
    auv = arrays["afforded_uv"][v][ok].astype(np.float64)
    luv = arrays["lookalike_uv"][v][arrays["lookalike_kind"][v] >= 0].astype(np.float64)
    d_aff = np.linalg.norm(peaks[:, None] - auv[None], axis=-1)  # (C, A)
    grasp = cert > threshold
    hit = d_aff <= tol
    out = {
        "label": (d_aff.min(1) <= cert_tol) if len(auv) else np.zeros(C, bool),
        "graspable": grasp,
        "covered": [],
        "covered_any": [],
        "nearest": [],
        "channel_kind": np.full(C, len(GRASP_KINDS), int),
        "off_target": 0,
        "on_lookalike": 0,
    }
    for a in sorted(set(kinds_here.tolist())):
        cols = kinds_here == a
        out["covered"].append(bool((hit[:, cols] & grasp[:, None]).any()))
        out["covered_any"].append(bool(hit[:, cols].any()))
        d = d_aff[:, cols].min(1)
        c = int(np.argmin(d))
        out["nearest"].append((a, float(d[c]), float(cert[c])))
    for c in range(C):
        near = np.nonzero(hit[c])[0]
        if len(near):
            out["channel_kind"][c] = kinds_here[near[np.argmin(d_aff[c, near])]]
        elif grasp[c]:
            out["off_target"] += 1
            if len(luv) and np.linalg.norm(luv - peaks[c], axis=1).min() <= tol:
                out["on_lookalike"] += 1
    return out


def evaluate_split(r: Recaller, arrays, info, split: str, cfg: EvalConfig, progress=True):
    """Every measure of one split -> (metrics dict, per-view records for figures)."""
    kinds = info["grasp_kinds"]
    types = [t["name"] for t in info["object_types"]]
    cert_tol = float(r.meta.get("training", {}).get("certainty_tol_px", 2.0))
    # a model trained on the paper's per-family channel labels is also scored on them
    chosen = r.meta.get("certainty_channels")
    family = [t["family"] for t in info["object_types"]] if chosen else []
    label_pt = []
    mm_per_px = 1000.0 * r.crop_size_m / r.crop_px
    views = _split_views(arrays, split, cfg.max_views)
    if len(views) == 0:
        return None, []
    sample_view = arrays["view"]
    by_view: dict[int, list[int]] = {}
    for s in np.nonzero(np.isin(sample_view, views))[0]:
        by_view.setdefault(int(sample_view[s]), []).append(int(s))

    pos_err, oracle_err, hand_err, iou = [], [], [], []
    pose_err: dict[str, dict[str, list]] = {"recalled": {}, "true": {}}
    cert_all, label_all, channel_all = [], [], []
    coverage, coverage_any, per_type = [], [], {}
    graspable_n = lookalike_hits = off_target = 0
    C = None
    purity = None
    records = []
    bar = tqdm(total=len(views), desc=f"eval {split}", unit="image", disable=not progress)
    for i in range(0, len(views), cfg.batch):
        vb = views[i : i + cfg.batch]
        x, ref = r.inputs(arrays["object_depth_mm"][vb])
        with torch.no_grad():
            phi = r.nets["position"](x)
        C = phi.shape[1]
        if purity is None:
            purity = np.zeros((C, len(kinds) + 1), np.int64)  # last column: no kind
        peaks = heatmap_peaks(phi).cpu().numpy().astype(np.float64)
        cert = r.certainties(x, phi).cpu().numpy()
        # samples of these views: Eq. 2 channel against each observed heatmap
        srows = [(j, s) for j, v in enumerate(vb) for s in by_view.get(int(v), [])]
        if srows:
            js = torch.tensor([j for j, _ in srows], device=r.device)
            ss = np.array([s for _, s in srows])
            y = torch.from_numpy(heatmap_from_disk(arrays["heatmap"][ss])).to(r.device)
            k = select_channel(
                phi[js], y, float(r.meta.get("training", {}).get("binary_threshold", 0.5))
            )
            heat = phi[js, k]
            region, depth = r.hand_shapes(x[js], heat[:, None], ref[js])
            region, depth = region.cpu().numpy(), depth.cpu().numpy()
            kk = k.cpu().numpy()
            guv = arrays["grasp_uv"][ss].astype(np.float64)
            jj = js.cpu().numpy()
            pk = peaks[jj, kk]
            pos_err += list(np.linalg.norm(pk - guv, axis=1))
            oracle_err += list(np.linalg.norm(peaks[jj] - guv[:, None], axis=2).min(1))
            true_mask = arrays["hand_mask"][ss] > 0
            true_depth = arrays["hand_depth_mm"][ss].astype(np.float32)
            hand_scores(region, depth, true_mask, true_depth, hand_err, iou)
            for n in range(len(ss)):
                t = true_mask[n]
                v = int(vb[jj[n]])
                if cfg.grasp_pose and n % cfg.grasp_pose_every == 0:
                    for key, hand_img, g in (
                        ("recalled", np.where(region[n], depth[n], 0.0), None),
                        ("true", np.where(t, true_depth[n], 0.0), arrays["grasp_xyz"][ss[n]]),
                    ):
                        e = grasp_pose_errors(arrays, v, int(ss[n]), hand_img, pk[n], g)
                        if e is not None:
                            for name, val in e.items():
                                pose_err[key].setdefault(name, []).append(val)
        for j, v in enumerate(vb):
            v = int(v)
            vm = view_measures(peaks[j], cert[j], arrays, v, r.threshold, cfg.tol_px, cert_tol)
            cert_all.append(cert[j])
            label_all.append(vm["label"])
            if chosen:
                fam = family[arrays["object_type"][v]]
                label_pt.append(np.isin(np.arange(C), chosen[fam]["channels"]))
            channel_all.append(np.arange(C))
            if vm["covered"]:
                coverage.append(np.mean(vm["covered"]))
                coverage_any.append(np.mean(vm["covered_any"]))
                per_type.setdefault(types[arrays["object_type"][v]], []).append(
                    np.mean(vm["covered"])
                )
            for c in range(C):
                purity[c, vm["channel_kind"][c]] += 1
            graspable_n += int(vm["graspable"].sum())
            off_target += vm["off_target"]
            lookalike_hits += vm["on_lookalike"]
            seen = {rec["type"] for rec in records}
            vtype = types[arrays["object_type"][v]]
            if len(records) < cfg.figure_views and by_view.get(v) and vtype not in seen:
                s = by_view[v][0]
                n = next(n for n, (jn, sn) in enumerate(srows) if sn == s)
                records.append(
                    {
                        "view": v,
                        "type": vtype,
                        "depth_mm": arrays["object_depth_mm"][v],
                        "heatmaps": phi[j].cpu().numpy(),
                        "certainty": cert[j],
                        "selected": int(kk[n]),
                        "true_heatmap": heatmap_from_disk(arrays["heatmap"][s]),
                        "hand_pred_mm": np.where(region[n], depth[n], np.nan),
                        "hand_true_mm": np.where(true_mask[n], true_depth[n], np.nan),
                    }
                )
        bar.update(len(vb))
    bar.close()
    cert_all = np.concatenate(cert_all)
    label_all = np.concatenate(label_all)
    channel_all = np.concatenate(channel_all)
    scores = _binary_scores(cert_all > r.threshold, label_all)
    t_best, f_best = best_threshold(cert_all, label_all)
    pos = _mean_std(pos_err)
    names = [*kinds, "none"]
    metrics = {
        "object_images": len(views),
        "observations": len(pos_err),
        "position_px": pos,
        "position_mm": _mean_std(np.asarray(pos_err) * mm_per_px),
        "position_within_tol": 100 * float(np.mean(np.asarray(pos_err) <= cfg.tol_px)),
        "oracle_px": _mean_std(oracle_err),
        "hand_depth_mm": _mean_std(hand_err),
        "hand_iou": _mean_std(iou),
        "grasp_pose": {
            f"from_{k}_hand": {name: _median_mean(v) for name, v in d.items()}
            for k, d in pose_err.items()
        },
        "certainty_abs_error": _mean_std(np.abs(cert_all - label_all)),
        "certainty_positive_rate": 100 * float(label_all.mean()),
        "certainty_auc": auc(cert_all, label_all),
        **{f"certainty_{k}": v for k, v in scores.items()},
        "certainty_best_threshold": t_best,
        "certainty_best_f": f_best,
        **(
            {
                "certainty_vs_per_type_labels": _binary_scores(
                    cert_all > r.threshold, np.concatenate(label_pt)
                )
            }
            if chosen
            else {}
        ),
        "coverage": 100 * float(np.mean(coverage)) if coverage else None,
        "coverage_any_channel": 100 * float(np.mean(coverage_any)) if coverage_any else None,
        "coverage_per_type": {k: 100 * float(np.mean(v)) for k, v in sorted(per_type.items())},
        "graspable_channels": graspable_n,
        "false_recalls": 100 * lookalike_hits / graspable_n if graspable_n else 0.0,
        "off_target_recalls": 100 * off_target / graspable_n if graspable_n else 0.0,
        "channel_purity": {
            f"channel_{c}": {n: int(purity[c, i]) for i, n in enumerate(names) if purity[c, i]}
            for c in range(C)
        },
        "certainty_per_channel": {
            f"channel_{c}": _binary_scores(
                cert_all[channel_all == c] > r.threshold, label_all[channel_all == c]
            )
            for c in range(C)
        },
    }
    return metrics, records


def evaluate(
    recaller: Recaller,
    data: str | Path,
    cfg: EvalConfig | None = None,
    splits=("training", "validation"),
    progress: bool = True,
    arrays=None,
) -> tuple[dict, dict]:
    """All measures for each split -> (results dict for eval.json, figure records)."""
    cfg = cfg or EvalConfig()
    arrays, info = arrays if arrays is not None else load_arrays(data)
    if (
        info["config"].get("crop_px") != recaller.crop_px
        or abs(float(info["config"].get("crop_size_m", 0)) - recaller.crop_size_m) > 1e-9
    ):
        raise ValueError(
            f"{data} crops {info['config'].get('crop_size_m')} m to "
            f"{info['config'].get('crop_px')} px but the model expects {recaller.crop_size_m} m "
            f"to {recaller.crop_px} px; synthesise data with the model's crop settings"
        )
    out = {"config": asdict(cfg), "data": str(data), "splits": {}}
    figs = {}
    for split in splits:
        m, rec = evaluate_split(recaller, arrays, info, split, cfg, progress)
        if m is not None:
            out["splits"][split] = m
            figs[split] = rec
    out["threshold"] = recaller.threshold
    out["goals"] = goal_check(out["splits"].get("validation"))
    return out, figs


def goal_check(m: dict | None) -> dict:
    """Each issue-5 goal on one split's metrics: value, goal, met."""
    if m is None:
        return {}
    val = {
        "position_px": m["position_px"]["mean"],
        "position_mm": m["position_mm"]["mean"],
        "hand_depth_mm": m["hand_depth_mm"]["mean"],
        "certainty_accuracy": m["certainty_accuracy"],
        "certainty_precision": m["certainty_precision"],
        "coverage": m["coverage"],
        "false_recalls": m["false_recalls"],
    }
    higher = {"certainty_accuracy", "certainty_precision", "coverage"}
    res = {}
    for k, goal in GOALS.items():
        v = val[k]
        met = v is not None and (v >= goal if k in higher else v <= goal)
        res[k] = {"value": v, "goal": goal, "met": bool(met)}
    return res


def _ms(d: dict, digits: int = 2) -> str:
    if d["mean"] is None:
        return "-"
    return f"{d['mean']:.{digits}f} ± {d['std']:.{digits}f}"


def markdown_table(results: dict, title: str = "multigrasp eval") -> str:
    """Fig. 9 side by side with the paper, then the measures beyond it."""
    lines = [f"# {title}", "", f"data: `{results['data']}`, threshold {results['threshold']:.2f}"]
    lines += ["", "| measure | split | paper | this model |", "|---|---|---|---|"]
    for split, m in results["splits"].items():
        p = PAPER_FIG9[split]
        rows = [
            (
                "position error (px)",
                f"{p['position_px'][0]} ± {p['position_px'][1]}",
                _ms(m["position_px"]),
            ),
            ("position error (mm)", "-", _ms(m["position_mm"], 1)),
            (
                "hand depth error (mm)",
                f"{p['hand_depth_mm'][0]} ± {p['hand_depth_mm'][1]}",
                _ms(m["hand_depth_mm"], 1),
            ),
            ("hand region IoU", "-", _ms(m["hand_iou"])),
            (
                "certainty abs. error",
                f"{p['certainty_abs_error'][0]} ± {p['certainty_abs_error'][1]}",
                _ms(m["certainty_abs_error"]),
            ),
            (
                "certainty accuracy (%)",
                f"{p['certainty_accuracy']}",
                f"{m['certainty_accuracy']:.1f}",
            ),
            (
                "certainty precision (%)",
                f"{p['certainty_precision']}",
                f"{m['certainty_precision']:.1f}",
            ),
            (
                "certainty recall / F (%)",
                "-",
                f"{m['certainty_recall']:.1f} / {m['certainty_f']:.1f}",
            ),
            (
                "best-F threshold",
                "-",
                f"{m['certainty_best_threshold']:.2f} (F {m['certainty_best_f']:.1f})",
            ),
            (
                "certainty AUC / accuracy of always graspable (%)",
                "-",
                ("-" if m["certainty_auc"] is None else f"{m['certainty_auc']:.3f}")
                + f" / {m['certainty_positive_rate']:.1f}",
            ),
            ("oracle position error (px)", "-", _ms(m["oracle_px"])),
            (
                "mode coverage (%)",
                "-",
                f"{m['coverage']:.1f} (any channel, ignoring "
                f"certainty: {m['coverage_any_channel']:.1f})",
            ),
            ("false recalls on look-alikes (%)", "-", f"{m['false_recalls']:.1f}"),
            ("graspable but on no afforded place (%)", "-", f"{m['off_target_recalls']:.1f}"),
        ]
        lines += [f"| {a} | {split} | {b} | {c} |" for a, b, c in rows]
    lines += ["", "## Channel purity (object images whose channel peak is on each kind)", ""]
    for split, m in results["splits"].items():
        for ch, counts in m["channel_purity"].items():
            total = sum(counts.values())
            share = ", ".join(
                f"{k} {100 * v / total:.0f} %"
                for k, v in sorted(counts.items(), key=lambda kv: -kv[1])
            )
            lines.append(f"- {split} {ch}: {share}")
    if results.get("goals"):
        lines += [
            "",
            "## Goals (validation split)",
            "",
            "| goal | value | target | met |",
            "|---|---|---|---|",
        ]
        for k, g in results["goals"].items():
            v = "-" if g["value"] is None else f"{g['value']:.2f}"
            lines.append(f"| {k} | {v} | {g['goal']} | {'yes' if g['met'] else 'no'} |")
    return "\n".join(lines) + "\n"
