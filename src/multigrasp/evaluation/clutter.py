"""Recall in clutter: synthetic tables of 2-6 objects, touching or a few cm apart, one
partly hiding another, seen like a user's camera sees a table (whole frames, sensor
model). Every object is recalled at once (``Recaller.recall_objects``) and measured
beside the same object alone on the table, seen by the same camera:

- segmentation: each object's best instance IoU among the masks found (found when
  >= 0.8), and the masks that cover no object or several;
- coverage: the share of an object's afforded kinds that a graspable method hits (the
  evaluation's rule, in the crop of the mask that matches the object), in the clutter
  and alone. A kind whose place a neighbour leaves no room to grasp
  (``synth.labels.blocked_kinds``, the rule that makes it a look-alike in the training
  data) is not afforded in the clutter: coverage counts the kinds the neighbours leave
  free, in the clutter and alone, and ``coverage_every_kind`` every kind as before;
- methods on a neighbour: the share of graspable methods whose frame pixel lies on
  another object than the one its mask matches;
- where coverage goes: over the objects segmented whole, the coverage of those that
  their neighbours partly hide (fewer than ``IN_VIEW_SHARE`` of the pixels seen alone
  are seen in the clutter) and of the others.

Objects of which fewer than ``MIN_SEEN_PX`` pixels are seen (hidden behind others) are
left out.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from multigrasp.camera import project, transform
from multigrasp.conventions import CERTAINTY_TOL_PX, HIT_TOL_PX
from multigrasp.evaluation.evaluate import training_setting
from multigrasp.evaluation.metrics import view_measures
from multigrasp.frames.depth import FrameError
from multigrasp.synth.labels import Neighbour, blocked_kinds, camera_azimuth
from multigrasp.synth.objects import GRASP_KINDS
from multigrasp.synth.scene import CLUTTER_OBJECTS, clutter_table, render_placed

MIN_SEEN_PX = 150  # the smallest object region recall accepts (frames.MIN_OBJECT_PX)
FOUND_IOU = 0.8
MATCH_IOU = 0.5  # a mask stands for the object it overlaps this much
IN_VIEW_SHARE = 0.8  # an object seen less than this share of itself alone is partly hidden


def _recall_all(recaller, depth, K) -> list:
    """Every object recall finds ([] when it finds none)."""
    try:
        return recaller.recall_objects(depth, K)
    except FrameError:
        return []


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def _free_kinds(objects, poses, i: int, T_cw) -> list[bool]:
    """For each afforded kind of object ``i``: whether its neighbours leave room to grasp
    its place (synthesis's rule, in object ``i``'s frame)."""
    inv = np.linalg.inv(poses[i])
    others = [Neighbour(o, inv @ poses[j]) for j, o in enumerate(objects) if j != i]
    blocked = blocked_kinds(objects[i], others, camera_azimuth(T_cw, poses[i]))
    return [k not in blocked for k in objects[i].regions]


def _places(obj, T_wo, T_cw, K) -> np.ndarray:
    """The frame pixels (A, 2) of ``obj``'s afforded places, in its regions' order."""
    toward = camera_azimuth(T_cw, T_wo)
    points = np.array([obj.afforded_point(k, toward) for k in obj.regions])
    return project(transform(T_cw, transform(T_wo, points)), K)


def _measured(r, obj, uv, threshold: float, tol_px: float, cert_tol: float) -> list[tuple]:
    """Per afforded kind of ``obj`` (its regions' order; frame pixels ``uv``): whether
    the result ``r`` covers it (the evaluation's rule, in ``r``'s crop), the nearest
    channel's distance (crop px) and certainty; not covered when ``r`` is None (the
    object was not found)."""
    if r is None:
        return [(False, np.inf, 0.0)] * len(obj.regions)
    kinds = [GRASP_KINDS.index(k) for k in obj.regions]
    arrays = {
        "afforded_kind": np.array([kinds]),
        "afforded_uv": r.crop.from_frame(uv)[None],
        "lookalike_kind": np.zeros((1, 0), int),
        "lookalike_uv": np.zeros((1, 0, 2)),
    }
    ms = sorted(r.methods, key=lambda m: m.channel)
    peaks = np.array([m.uv_crop for m in ms])
    cert = np.array([m.certainty for m in ms])
    out = view_measures(peaks, cert, arrays, 0, threshold, tol_px, cert_tol)
    # view_measures goes by kind index; an object's regions need not be in that order
    by_kind = {a: (c, d, q) for c, (a, d, q) in zip(out["covered"], out["nearest"])}
    return [by_kind[a] for a in kinds]


def _count_lost(lost: dict, obj, here, alone, free, uv, inst, own: int, threshold, tol_px):
    """Tally the free kinds of ``obj`` (found whole) that it covers alone but not in the
    clutter (``here``, ``alone``: ``_measured``): by kind, by cause (the nearest channel
    is more than ``tol_px`` off the place, or on it with its certainty under
    ``threshold``), and those whose place's pixel shows another object."""
    for kind, (c, d, q), (c_alone, _, _), f, p in zip(obj.regions, here, alone, free, uv):
        if not f or c or not c_alone:
            continue
        lost["kinds"][kind] += 1
        moved = "moved off its place" if d > tol_px else "on its place"
        lost["causes"][f"{moved}, {'certain' if q > threshold else 'uncertain'}"] += 1
        u, v = np.rint(p).astype(int)
        inside = 0 <= v < inst.shape[0] and 0 <= u < inst.shape[1]
        lost["place_on_neighbour"] += bool(inside and inst[v, u] not in (0, own))


@dataclass
class _Tally:
    """What the scenes add up: per object (``ious``, ``by_count``), per afforded kind
    (``cov``, ``cov_alone``, ``free``, ``whole``, ``in_view``) and per method."""

    ious: list = field(default_factory=list)
    by_count: dict = field(default_factory=dict)
    cov: list = field(default_factory=list)
    cov_alone: list = field(default_factory=list)
    free: list = field(default_factory=list)
    whole: list = field(default_factory=list)
    in_view: list = field(default_factory=list)
    graspable: int = 0
    on_neighbour: int = 0
    stray_masks: int = 0
    lost: dict = field(
        default_factory=lambda: {"kinds": Counter(), "causes": Counter(), "place_on_neighbour": 0}
    )


def evaluate_clutter(
    recaller, scenes: int = 40, seed: int = 0, types=None, tol_px: float = HIT_TOL_PX, progress=True
) -> dict:
    """The measures above over ``scenes`` random tables (same seed, same tables)."""

    cert_tol = training_setting(recaller.meta, "certainty_tol_px", CERTAINTY_TOL_PX)
    rule = (recaller.threshold, tol_px, cert_tol)
    rng = np.random.default_rng([seed, 31337])
    t = _Tally()
    for _ in tqdm(range(scenes), desc="clutter", disable=not progress):
        objects, poses, view = clutter_table(rng, types)
        render_seed = int(rng.integers(1 << 30))
        scene = (objects, poses, render_seed, view)
        depth, K, T_wc, _, inst = render_placed(
            objects, poses, np.random.default_rng(render_seed), "kinect_v2", True, *view
        )
        T_cw = np.linalg.inv(T_wc)
        results = _recall_all(recaller, depth, K)
        masks = [r.object_mask for r in results]
        truth = [inst == i + 1 for i in range(len(objects))]
        iou = np.array([[_iou(m, tr) for tr in truth] for m in masks]).reshape(len(masks), -1)
        t.stray_masks += int((iou.max(1, initial=0.0) < MATCH_IOU).sum()) if masks else 0
        for i in range(len(objects)):
            if truth[i].sum() >= MIN_SEEN_PX:
                _score_object(t, recaller, scene, i, results, iou[:, i], inst, K, T_cw, rule)
    return _summary(t, scenes, seed)


def _score_object(t: _Tally, recaller, scene, i, results, iou, inst, K, T_cw, rule) -> None:
    """Object ``i`` of a scene in the clutter (its best mask, by ``iou``) and alone on
    the same table, seen by the same camera, added to ``t``."""
    objects, poses, render_seed, view = scene
    obj = objects[i]
    best = float(iou.max()) if len(iou) else 0.0
    t.ious.append(best)
    t.by_count.setdefault(len(objects), []).append(best >= FOUND_IOU)
    r = results[int(iou.argmax())] if best >= MATCH_IOU else None
    uv = _places(obj, poses[i], T_cw, K)
    here = _measured(r, obj, uv, *rule)
    free_i = _free_kinds(objects, poses, i, T_cw)
    t.free += free_i
    t.whole += [best >= FOUND_IOU] * len(obj.regions)
    for meth in r.methods if r is not None else ():
        if meth.graspable:
            t.graspable += 1
            u, v = np.rint(meth.uv_frame).astype(int)
            inside = 0 <= v < inst.shape[0] and 0 <= u < inst.shape[1]
            t.on_neighbour += bool(inside and inst[v, u] not in (0, i + 1))
    alone, _, _, _, inst_a = render_placed(
        objects, poses, np.random.default_rng(render_seed), "kinect_v2", True, *view, shown=[i]
    )
    ra = _recall_all(recaller, alone, K)
    match = [_iou(x.object_mask, inst_a == i + 1) for x in ra]
    best_alone = int(np.argmax(match)) if match else -1
    found_alone = best_alone >= 0 and match[best_alone] >= MATCH_IOU
    there = _measured(ra[best_alone] if found_alone else None, obj, uv, *rule)
    t.cov += [c for c, _, _ in here]
    t.cov_alone += [c for c, _, _ in there]
    if best >= FOUND_IOU:
        _count_lost(t.lost, obj, here, there, free_i, uv, inst, i + 1, *rule[:2])
    seen = (inst == i + 1).sum() >= IN_VIEW_SHARE * (inst_a == i + 1).sum()
    t.in_view += [bool(seen)] * len(obj.regions)


def _summary(t: _Tally, scenes: int, seed: int) -> dict:
    found = np.array(t.ious) >= FOUND_IOU
    free, whole, in_view = (np.array(a, bool) for a in (t.free, t.whole, t.in_view))
    hidden = free & whole & ~in_view
    seen = free & whole & in_view

    def share(hits, sel=None):
        hits = np.array(hits, bool)
        hits = hits if sel is None else hits[sel]
        return 100 * float(hits.mean()) if len(hits) else None

    return {
        "scenes": scenes,
        "seed": seed,
        "objects_seen": len(t.ious),
        "segmented_iou_0.8": 100 * float(found.mean()) if len(found) else None,
        "mean_iou": float(np.mean(t.ious)) if t.ious else None,
        "segmented_by_objects_in_scene": {
            str(k): 100 * float(np.mean(v)) for k, v in sorted(t.by_count.items())
        },
        "masks_on_no_object": t.stray_masks,
        "coverage": share(t.cov, free),
        "coverage_alone": share(t.cov_alone, free),
        "kinds_blocked_by_neighbours": int((~free).sum()),
        "coverage_segmented": share(t.cov, free & whole),  # of the objects found whole
        "coverage_segmented_alone": share(t.cov_alone, free & whole),
        # of those, the ones their neighbours partly hide, and the others
        "kinds_partly_hidden": int(hidden.sum()),
        "coverage_partly_hidden": share(t.cov, hidden),
        "coverage_partly_hidden_alone": share(t.cov_alone, hidden),
        "kinds_in_view": int(seen.sum()),
        "coverage_in_view": share(t.cov, seen),
        "coverage_in_view_alone": share(t.cov_alone, seen),
        # the free kinds of objects found whole that alone are covered, in clutter not
        "lost_in_clutter": {
            "kinds": dict(t.lost["kinds"]),
            "causes": dict(t.lost["causes"]),
            "place_on_neighbour": t.lost["place_on_neighbour"],
        },
        "coverage_every_kind": share(t.cov),
        "coverage_every_kind_alone": share(t.cov_alone),
        "graspable_methods": t.graspable,
        "graspable_on_neighbour": 100 * t.on_neighbour / t.graspable if t.graspable else 0.0,
        "goals": {"segmented_iou_0.8": 95.0, "coverage_drop_points": 3.0, "on_neighbour": 2.0},
    }


def clutter_text(res: dict) -> str:
    """The clutter measures as a few lines of text."""
    res = {k: (float("nan") if v is None else v) for k, v in res.items()}
    by = ", ".join(
        f"{k} objects {v:.0f} %" for k, v in res["segmented_by_objects_in_scene"].items()
    )
    lo, hi = CLUTTER_OBJECTS
    lost = res["lost_in_clutter"]
    causes = ", ".join(f"{v} {k}" for k, v in sorted(lost["causes"].items()))
    kinds = ", ".join(f"{v} {k}" for k, v in sorted(lost["kinds"].items(), key=lambda kv: -kv[1]))
    return "\n".join(
        [
            f"clutter: {res['scenes']} scenes of {lo}-{hi} objects, "
            f"{res['objects_seen']} objects seen",
            f"segmented with IoU >= {FOUND_IOU}: {res['segmented_iou_0.8']:.1f} % "
            f"(goal 95; {by}), mean IoU {res['mean_iou']:.2f}, "
            f"{res['masks_on_no_object']} masks on no single object",
            f"coverage in clutter {res['coverage']:.1f} %, the same objects alone "
            f"{res['coverage_alone']:.1f} % (goal: within 3 points; the kinds the "
            f"neighbours leave free; {res['kinds_blocked_by_neighbours']} blocked, every "
            f"kind {res['coverage_every_kind']:.1f} / {res['coverage_every_kind_alone']:.1f} %); "
            f"of the objects segmented whole {res['coverage_segmented']:.1f} / "
            f"{res['coverage_segmented_alone']:.1f} % ({res['kinds_partly_hidden']} kinds of "
            f"objects partly hidden by a neighbour {res['coverage_partly_hidden']:.1f} / "
            f"{res['coverage_partly_hidden_alone']:.1f} %, the others "
            f"{res['coverage_in_view']:.1f} / {res['coverage_in_view_alone']:.1f} %)",
            f"kinds of objects segmented whole covered alone, not in clutter: "
            f"{sum(lost['kinds'].values())} ({kinds or 'none'}; the nearest channel: "
            f"{causes or 'none'}; {lost['place_on_neighbour']} whose place shows a neighbour)",
            f"graspable methods on a neighbour: {res['graspable_on_neighbour']:.1f} % of "
            f"{res['graspable_methods']} (goal < 2 %)",
        ]
    )
