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

The scorers are in ``metrics``, the Markdown in ``report``.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from multigrasp.conventions import (
    BINARY_THRESHOLD,
    CERTAINTY_TOL_PX,
    MM_PER_M,
    heatmap_from_disk,
)
from multigrasp.data.dataset import SPLITS, load_arrays
from multigrasp.errors import MultigraspError
from multigrasp.evaluation import configuration as conf
from multigrasp.evaluation.config import EvalConfig
from multigrasp.evaluation.metrics import (
    grasp_pose_errors,
    hand_scores,
    view_measures,
)
from multigrasp.evaluation.report import goal_check
from multigrasp.evaluation.tally import Tally
from multigrasp.hand.configuration import HandConfiguration
from multigrasp.heatmaps import peaks as heatmap_peaks
from multigrasp.losses import select_channel
from multigrasp.recall.recaller import Recaller


def training_setting(meta: dict, key: str, default):
    """A setting the model was trained with (model.json ``training``), else ``default``."""
    return type(default)(meta.get("training", {}).get(key, default))


def _split_views(arrays, split: str, max_views: int | None) -> np.ndarray:
    views = np.nonzero(arrays["split"] == SPLITS[split])[0]
    if max_views is not None and len(views) > max_views:
        views = views[np.linspace(0, len(views) - 1, max_views).round().astype(int)]
    return views


def _by_view(arrays, views: np.ndarray) -> dict[int, list[int]]:
    """Object image -> its observations (sample indices)."""
    out: dict[int, list[int]] = {}
    for s in np.nonzero(np.isin(arrays["view"], views))[0]:
        out.setdefault(int(arrays["view"][s]), []).append(int(s))
    return out


def evaluate_split(r: Recaller, arrays, info, split: str, cfg: EvalConfig, progress=True):
    """Every measure of one split -> (metrics dict, per-view records for figures)."""
    types = [t["name"] for t in info["object_types"]]
    cert_tol = cfg.certainty_tol_px
    if cert_tol is None:
        cert_tol = training_setting(r.meta, "certainty_tol_px", CERTAINTY_TOL_PX)
    binary = training_setting(r.meta, "binary_threshold", BINARY_THRESHOLD)
    # a model trained on the paper's per-family channel labels is also scored on them
    chosen = r.meta.get("certainty_channels")
    family = [t["family"] for t in info["object_types"]] if chosen else []
    mm_per_px = MM_PER_M * r.crop_size_m / r.crop_px
    views = _split_views(arrays, split, cfg.max_views)
    if len(views) == 0:
        return None, []
    by_view = _by_view(arrays, views)
    tally, records = None, []
    bar = tqdm(total=len(views), desc=f"eval {split}", unit="image", disable=not progress)
    for i in range(0, len(views), cfg.batch):
        vb = views[i : i + cfg.batch]
        x, ref = r.inputs(arrays["object_depth_mm"][vb])
        with torch.no_grad():
            phi = r.nets["position"](x)
        C = phi.shape[1]
        tally = tally or Tally(C, info["grasp_kinds"])
        peaks = heatmap_peaks(phi).cpu().numpy().astype(np.float64)
        cert = r.certainties(x, phi).cpu().numpy()
        # observations of these views: Eq. 2 channel against each observed heatmap
        srows = [(j, s) for j, v in enumerate(vb) for s in by_view.get(int(v), [])]
        obs = _observations(r, arrays, info, vb, srows, x, ref, phi, peaks, binary, cfg, tally)
        for j, v in enumerate(vb):
            v = int(v)
            vm = view_measures(
                peaks[j], cert[j], arrays, v, r.threshold, cfg.tol_px, cert_tol, len(tally.kinds)
            )
            per_type = None
            if chosen:
                fam = family[arrays["object_type"][v]]
                per_type = np.isin(np.arange(C), chosen[fam]["channels"])
            tally.add_view(vm, cert[j], types[arrays["object_type"][v]], per_type)
            vtype = types[arrays["object_type"][v]]
            seen = {rec["type"] for rec in records}
            if len(records) < cfg.figure_views and by_view.get(v) and vtype not in seen:
                n = next(n for n, (_, sn) in enumerate(srows) if sn == by_view[v][0])
                records.append(_record(arrays, v, vtype, phi[j], cert[j], obs, n))
        bar.update(len(vb))
    bar.close()
    metrics = tally.metrics(len(views), r.threshold, cfg.tol_px, mm_per_px)
    return {**metrics, "certainty_tol_px": cert_tol}, records


def _configurations(r, arrays, info, vb, js, jj, ss, x, heats, pk, cfg, tally) -> None:
    """The pose network's configuration of each observation against its true grasp,
    and closure from recall (and, as the reference, from the true configuration)."""

    with torch.no_grad():
        configs = conf.recalled(r.nets["pose"], x[js], heats, arrays, vb[jj], pk)
    kinds, types = info["grasp_kinds"], [t["name"] for t in info["object_types"]]
    objects = conf.Objects(info) if cfg.closure_every and "config" in info else None
    for n, c in enumerate(configs):
        v, s = int(vb[jj[n]]), int(ss[n])
        kind = kinds[int(arrays["grasp_kind"][s])]
        tally.add_config(kind, conf.errors(c, arrays, v, s, kind))
        if objects is None or n % cfg.closure_every:
            continue
        obj = objects(int(arrays["object_index"][v]))
        tname = types[int(arrays["object_type"][v])]
        on_place = float(np.linalg.norm(pk[n] - arrays["grasp_uv"][s])) <= cfg.tol_px
        T = arrays["wrist_pose"][s].astype(np.float64)
        true = HandConfiguration(
            T[:3, :3],
            T[:3, 3],
            arrays["joints"][s].astype(np.float64),
            float(arrays["hand_scale"][s]),
        )
        for who, hc in (("recall", c), ("true", true)):
            outcome = conf.closure(obj, arrays["camera_pose"][v], hc, objects.cfg.force_closure)
            tally.add_closure(f"closure_from_{who}", kind, tname, outcome, on_place)
            if cfg.physics:
                outcome = conf.physics(obj, arrays["camera_pose"][v], hc)
                tally.add_closure(f"physics_{who}_holds", kind, tname, outcome, on_place)


def _observations(r, arrays, info, vb, srows, x, ref, phi, peaks, binary, cfg, tally) -> dict:
    """Position, hand and grasp-pose errors of the observations ``srows`` (image in the
    batch, sample) into ``tally``; returns what the figure records need."""
    if not srows:
        return {}
    js = torch.tensor([j for j, _ in srows], device=r.device)
    ss = np.array([s for _, s in srows])
    y = torch.from_numpy(heatmap_from_disk(arrays["heatmap"][ss])).to(r.device)
    k = select_channel(phi[js], y, binary)
    region, depth = r.hand_shapes(x[js], phi[js, k][:, None], ref[js])
    region, depth = region.cpu().numpy(), depth.cpu().numpy()
    kk, jj = k.cpu().numpy(), js.cpu().numpy()
    guv = arrays["grasp_uv"][ss].astype(np.float64)
    pk = peaks[jj, kk]
    tally.pos_err += list(np.linalg.norm(pk - guv, axis=1))
    tally.oracle_err += list(np.linalg.norm(peaks[jj] - guv[:, None], axis=2).min(1))
    true_mask = arrays["hand_mask"][ss] > 0
    true_depth = arrays["hand_depth_mm"][ss].astype(np.float32)
    hand_scores(region, depth, true_mask, true_depth, tally.hand_err, tally.iou)
    if "pose" in r.nets:
        _configurations(r, arrays, info, vb, js, jj, ss, x, phi[js, k][:, None], pk, cfg, tally)
    for n in range(len(ss)) if cfg.grasp_pose else ():
        if n % cfg.grasp_pose_every:
            continue
        v, s = int(vb[jj[n]]), int(ss[n])
        recalled = np.where(region[n], depth[n], 0.0)
        tally.add_pose_errors("recalled", grasp_pose_errors(arrays, v, s, recalled, pk[n]))
        true = np.where(true_mask[n], true_depth[n], 0.0)
        g = arrays["grasp_xyz"][s]
        tally.add_pose_errors("true", grasp_pose_errors(arrays, v, s, true, pk[n], g))
    return {"selected": kk, "samples": ss, "region": region, "depth": depth}


def _record(arrays, v: int, vtype: str, phi, cert, obs: dict, n: int) -> dict:
    """One object image for the figure: its heatmaps, certainties, one observation's
    selected channel and recalled against true hand."""
    s = obs["samples"][n]
    true_mask = arrays["hand_mask"][s] > 0
    return {
        "view": v,
        "type": vtype,
        "depth_mm": arrays["object_depth_mm"][v],
        "heatmaps": phi.cpu().numpy(),
        "certainty": cert,
        "selected": int(obs["selected"][n]),
        "true_heatmap": heatmap_from_disk(arrays["heatmap"][s]),
        "hand_pred_mm": np.where(obs["region"][n], obs["depth"][n], np.nan),
        "hand_true_mm": np.where(true_mask, arrays["hand_depth_mm"][s].astype(np.float32), np.nan),
    }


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
        raise MultigraspError(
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


def chosen_threshold(results: dict) -> tuple[float, str]:
    """The best-F certainty threshold and the split it was chosen on: the training types
    when they were measured, so the held-out ones stay unseen."""
    split = "training" if "training" in results["splits"] else "validation"
    return results["splits"][split]["certainty_best_threshold"], split
