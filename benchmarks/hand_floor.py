"""The floor under psi's hand depth error: how far apart the observed hands of one place
lie in a dataset.

    python benchmarks/hand_floor.py DATA [--tol-px 3] [--model DIR [--true-heatmap]]
        [--out FILE]

psi sees a crop and a heatmap and draws one hand; the observations of that place were
drawn with other approaches, rolls, scales and placements that the image does not show.
Observations of one object image with the same kind and grasp centres within
``--tol-px`` are "of one place". Each one's hand is scored, by ``multigrasp eval``'s
measure (the mean absolute depth error over its hand pixels), against the hand of
another observation of the place (k = 1) and against the pixelwise mean of two others
(k = 2), each extended over the crop by its nearest hand pixel, as psi's depth image
covers the crop. A hand drawn at random about the place's mean scores, against the
mean of k others, e(k)^2 = A + B / k (for squared errors exactly, with A = B; for the
mean absolute error about so): the line through e(1) and e(2), measured on the places of
three, gives at k -> infinity what a network that drew each place's mean hand would
score, sqrt(2 e(2)^2 - e(1)^2). ``--model DIR`` also scores that model's psi per kind
on the same observations, as ``multigrasp eval`` does (fed phi's channel chosen by Eq. 2,
or with ``--true-heatmap`` the observed grasp's heatmap; the first ``--max-views``
object images). Both are also given less each hand's own
median depth offset: how far the hand's shape is off, apart from its depth.
"""

from __future__ import annotations

import argparse
import itertools
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from scipy.ndimage import distance_transform_edt

from multigrasp.conventions import BINARY_THRESHOLD, heatmap_from_disk
from multigrasp.data.dataset import load_arrays
from multigrasp.files import atomic_write_json
from multigrasp.losses import select_channel
from multigrasp.recall.recaller import Recaller
from multigrasp.synth.objects import GRASP_KINDS


def _extended(depth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """A hand's depth at every pixel: its nearest hand pixel's outside the hand."""
    idx = distance_transform_edt(~mask, return_distances=False, return_indices=True)
    return depth[idx[0], idx[1]]


def places(arrays: dict, tol_px: float) -> list[list[int]]:
    """Groups of observations of one object image with one kind, every two of them
    within ``tol_px`` of each other (observations without hand pixels left out)."""
    by_view = defaultdict(list)
    for s in np.flatnonzero(arrays["hand_mask"].reshape(len(arrays["view"]), -1).any(1)):
        by_view[(int(arrays["view"][s]), int(arrays["grasp_kind"][s]))].append(int(s))
    uv = arrays["grasp_uv"].astype(np.float64)
    groups = []
    for members in by_view.values():
        for n in range(len(members), 1, -1):  # the largest group first
            for g in itertools.combinations(members, n):
                pairs = itertools.combinations(g, 2)
                if all(np.linalg.norm(uv[a] - uv[b]) <= tol_px for a, b in pairs):
                    groups.append(list(g))
                    members = [m for m in members if m not in g]
                    break
    return groups


def _level(pred: np.ndarray, truth: np.ndarray) -> tuple[float, float, float]:
    """Mean absolute error (mm) of a hand's depths, the same less the hand's own median
    offset (its shape alone), and that offset (negative: drawn nearer than the truth)."""
    d = pred - truth
    offset = float(np.median(d))
    return float(np.abs(d).mean()), float(np.abs(d - offset).mean()), offset


def scores(arrays: dict, groups: list[list[int]]) -> dict:
    """Per kind: the errors (mm) of each hand against one other (k = 1, also less the
    hand's median offset: ``shape``, and that ``offset``), the same within the places of
    three alone (k = 1 of 3), and against the mean of two others (k = 2)."""
    mask = arrays["hand_mask"] > 0
    depth = arrays["hand_depth_mm"].astype(np.float64)
    ext = {s: _extended(depth[s], mask[s]) for g in groups for s in g}
    out = defaultdict(lambda: {1: [], "1of3": [], 2: [], "shape": [], "offset": []})
    for g in groups:
        for s in g:
            truth, t = depth[s], mask[s]
            others = [o for o in g if o != s]
            kind = GRASP_KINDS[int(arrays["grasp_kind"][s])]
            for o in others:
                e, shape, offset = _level(ext[o][t], truth[t])
                out[kind][1].append(e)
                out[kind]["shape"].append(shape)
                out[kind]["offset"].append(offset)
                if len(g) == 3:
                    out[kind]["1of3"].append(out[kind][1][-1])
            for a, b in itertools.combinations(others, 2):
                mean = 0.5 * (ext[a] + ext[b])
                out[kind][2].append(float(np.abs(mean[t] - truth[t]).mean()))
    return out


def psi_per_kind(model, arrays: dict, max_views: int, true_heatmap: bool = False) -> dict:
    """``model``'s psi per kind, as ``multigrasp eval`` scores it: the mean hand depth
    error (mm), the same less each hand's median offset, and the offsets' mean. psi sees
    phi's channel chosen by Eq. 2, or with ``true_heatmap`` the observed grasp's heatmap
    (what phi's channel would be at best)."""
    r = Recaller.load(model, backend="torch")
    views = np.unique(arrays["view"])[:max_views]
    per_kind = defaultdict(list)
    for i in range(0, len(views), 32):
        vb = views[i : i + 32]
        ss = np.flatnonzero(np.isin(arrays["view"], vb))
        js = np.searchsorted(vb, arrays["view"][ss])
        x, ref = r.inputs(arrays["object_depth_mm"][vb])
        with torch.no_grad():
            phi = r.nets["position"](x)
            y = torch.from_numpy(heatmap_from_disk(arrays["heatmap"][ss]))
            k = select_channel(phi[js], y, BINARY_THRESHOLD)
            seen = y[:, None].to(phi.dtype) if true_heatmap else phi[js, k][:, None]
            _, depth = r.hand_shapes(x[js], seen, ref[js])
        for n, s in enumerate(ss):
            t = arrays["hand_mask"][s] > 0
            if t.any():
                truth = arrays["hand_depth_mm"][s][t].astype(np.float64)
                kind = GRASP_KINDS[int(arrays["grasp_kind"][s])]
                per_kind[kind].append(_level(depth[n].numpy()[t].astype(np.float64), truth))
    per_kind["all"] = [x for e in per_kind.values() for x in e]
    return {
        kind: dict(zip(("error_mm", "shape_mm", "mean_offset_mm"), np.mean(e, axis=0).tolist()))
        for kind, e in per_kind.items()
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", nargs="+", help="dataset directories")
    ap.add_argument("--tol-px", type=float, default=3.0)
    ap.add_argument("--model", help="also score this model's psi (a model directory)")
    ap.add_argument("--max-views", type=int, default=400, help="object images for --model")
    ap.add_argument(
        "--true-heatmap",
        action="store_true",
        help="feed --model's psi the observed grasp's heatmap instead of phi's channel",
    )
    ap.add_argument("--out", type=Path, help="write the numbers as JSON here")
    args = ap.parse_args()
    arrays, _ = load_arrays(args.data)
    groups = places(arrays, args.tol_px)
    n_groups = len(groups)
    per_kind = scores(arrays, groups)
    keys = (1, "1of3", 2, "shape", "offset")
    every = {k: [x for e in per_kind.values() for x in e[k]] for k in keys}
    res = {"places": n_groups, "tol_px": args.tol_px, "kinds": {}}
    print(f"{n_groups} places of 2-3 observations (centres within {args.tol_px} px)")
    print(
        "kind: hands scored against one other hand (k = 1; less its median offset) / the "
        "mean of two (k = 2), mm"
    )
    for kind, e in [*sorted(per_kind.items()), ("all", every)]:
        row = {f"k{k}_mean_mm": float(np.mean(e[k])) if e[k] else None for k in (1, "1of3", 2)}
        row.update({f"k{k}_n": len(e[k]) for k in (1, "1of3", 2)})
        row["k1_shape_mm"] = float(np.mean(e["shape"]))
        row["k1_abs_offset_mm"] = float(np.mean(np.abs(e["offset"])))
        res["kinds"][kind] = row
        k2 = "-" if row["k2_mean_mm"] is None else f"{row['k2_mean_mm']:.1f} ({row['k2_n']})"
        k1 = f"{row['k1_mean_mm']:.1f} ({row['k1_n']}; {row['k1_shape_mm']:.1f})"
        print(f"  {kind}: {k1} / {k2}")
    every_row = res["kinds"]["all"]
    e13, e2 = (every_row[f"k{k}_mean_mm"] for k in ("1of3", 2))
    floor = float(np.sqrt(max(2 * e2**2 - e13**2, 0.0)))
    res["ratio_k2_k1_of_3"] = e2 / e13
    res["mean_hand_estimate_mm"] = floor
    print(
        f"within the places of three: e(2) / e(1) = {e2:.1f} / {e13:.1f} = {e2 / e13:.3f} "
        f"(0.866 where A = B); each place's mean hand would score about "
        f"sqrt(2 e(2)^2 - e(1)^2) = {floor:.1f} mm"
    )
    if args.model:
        res["psi_mm"] = psi_per_kind(args.model, arrays, args.max_views, args.true_heatmap)
        res["psi_fed"] = "the true heatmap" if args.true_heatmap else "phi's channel"
        print(f"psi, fed {res['psi_fed']}: error / less its median offset / mean offset, mm")
        for kind, v in sorted(res["psi_mm"].items()):
            e, shape, offset = v["error_mm"], v["shape_mm"], v["mean_offset_mm"]
            print(f"  {kind}: {e:.1f} / {shape:.1f} / {offset:+.1f}")
    if args.out:
        atomic_write_json(args.out, res)


if __name__ == "__main__":
    main()
