"""Real frames from other cameras, labelled by eye: is every object found, and does each
recalled grasp lie on the object as seen?

A labels file (``labels.json``, the format in docs/evaluation.md) lists per frame its
depth file, intrinsics and depth scale, and per object its body box, its handle box
(null when it has none or the handle is hidden) and the kinds a hand could grasp.
Recall runs on every object of each frame (``Recaller.recall_objects``); each labelled
object is matched to the reported object with the most mask pixels in its body box,
and then scored:

- found whole: the match's mask box covers ``WHOLE_COVER`` of the labelled box (body
  and handle) with a box IoU of ``WHOLE_IOU`` at least; merged: another labelled object
  has the same match;
- the handle recalled: a graspable method of the match inside the handle box; the body
  recalled: one inside the body box; off the object: a graspable method of the match
  outside both boxes and outside those of the labelled objects merged with it (a
  method on one of them is the merge's fault, counted as merged); an invented handle:
  that, on an object whose handle is hidden or absent (boxes widened by
  ``BOX_SLACK_PX``, the labels' precision);
- in 3-D, for every graspable method of the frame: its point no more than
  ``SURFACE_MM`` behind the front-most surface seen within ``SURFACE_PX`` of the pixel
  it projects to (the method's pixel, unless recall moved the point onto the surface);
  its wrist and pre-grasp not inside or behind the seen surface along their camera
  rays (``BEHIND_MM``); its executable hand not through the support plane
  (``THROUGH_TABLE_MM``).

Objects labelled ``whole: false`` (a pile boxed as one, a transparent or mesh object
the sensor barely sees) are not expected to come out as one object: they count only for
the graspable methods that land in their boxes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from multigrasp.camera import Crop, Intrinsics, project
from multigrasp.conventions import MM_PER_M
from multigrasp.errors import MultigraspError
from multigrasp.files import read_json
from multigrasp.frames.depth import FrameError, load_depth
from multigrasp.hand.configuration import BEHIND_MM, THROUGH_TABLE_MM, below_support_mm
from multigrasp.hand.surface import behind_mm

WHOLE_COVER = 0.8  # share of the labelled box the found object's box must cover ...
WHOLE_IOU = 0.5  # ... with at least this box IoU, to count as found whole
BOX_SLACK_PX = 8  # the labels' boxes are good to about this many pixels
SURFACE_MM = 20.0  # a grasp point farther than this behind the front-most surface ...
SURFACE_PX = 4  # ... seen within this many pixels of its own pixel is seen through it
KINDS = ("rim", "side", "handle", "knob", "top_handle", "tab")


class LabelsError(MultigraspError):
    """A labels file that cannot be used; the message says what is wrong."""


@dataclass
class LabelledObject:
    name: str
    kinds: list[str]
    body: tuple[float, float, float, float]  # (u0, v0, u1, v1) frame pixels
    handle: tuple[float, float, float, float] | None  # None: no handle, or hidden
    whole: bool = True  # False: a pile or a barely seen object, not expected whole

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """The box around body and handle."""
        if self.handle is None:
            return self.body
        b, h = self.body, self.handle
        return (min(b[0], h[0]), min(b[1], h[1]), max(b[2], h[2]), max(b[3], h[3]))


@dataclass
class LabelledFrame:
    depth: Path
    intrinsics: Path
    scale: float  # depth file units per metre
    scene: str
    objects: list[LabelledObject]


def _box(v, where: str) -> tuple[float, float, float, float]:
    try:
        u0, v0, u1, v1 = (float(x) for x in v)
    except (TypeError, ValueError):
        raise LabelsError(f"{where}: a box must be four numbers [u0, v0, u1, v1]") from None
    if not (np.isfinite([u0, v0, u1, v1]).all() and u0 < u1 and v0 < v1):
        raise LabelsError(f"{where}: box {v} needs finite corners with u0 < u1 and v0 < v1")
    return u0, v0, u1, v1


def read_labels(path: str | Path) -> list[LabelledFrame]:
    """The frames of a labels file (paths made absolute, beside the file), checked."""
    path = Path(path)
    if not path.exists():
        raise LabelsError(f"{path}: no such labels file")
    data = read_json(path, LabelsError)
    frames = data.get("frames") if isinstance(data, dict) else None
    if not isinstance(frames, list) or not frames:
        raise LabelsError(f"{path}: expected {{'frames': [...]}} with at least one frame")
    out = []
    for i, f in enumerate(frames):
        where = f"{path}: frame {i}"
        try:
            objects = [
                LabelledObject(
                    str(o["name"]),
                    [str(k) for k in o["kinds"]],
                    _box(o["body"], f"{where} ({o['name']}) body"),
                    None if o.get("handle") is None else _box(o["handle"], f"{where} handle"),
                    bool(o.get("whole", True)),
                )
                for o in f["objects"]
            ]
            frame = LabelledFrame(
                path.parent / f["file"],
                path.parent / f["intrinsics"],
                float(f.get("depth_scale_per_m", MM_PER_M)),
                str(f.get("scene", "")),
                objects,
            )
        except (KeyError, TypeError) as e:
            raise LabelsError(f"{where}: missing or malformed field {e}") from None
        bad = sorted({k for o in objects for k in o.kinds} - set(KINDS))
        if bad:
            raise LabelsError(f"{where}: unknown grasp kinds {bad}; known: {list(KINDS)}")
        out.append(frame)
    return out


def box_overlap(a, b) -> tuple[float, float]:
    """(IoU of boxes a and b, share of b that a covers); boxes (u0, v0, u1, v1)."""
    iw = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    ih = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = iw * ih
    area_a = (a[2] - a[0]) * (a[3] - a[1])
    area_b = (b[2] - b[0]) * (b[3] - b[1])
    return inter / (area_a + area_b - inter), inter / area_b


def _inside(uv, box, slack: float = BOX_SLACK_PX) -> bool:
    return bool(
        box[0] - slack <= uv[0] <= box[2] + slack and box[1] - slack <= uv[1] <= box[3] + slack
    )


def _pixel_count(mask: np.ndarray, box) -> int:
    u0, v0, u1, v1 = (round(x) for x in box)
    return int(mask[max(v0, 0) : max(v1, 0), max(u0, 0) : max(u1, 0)].sum())


def behind_front_mm(point_m, uv, depth_mm: np.ndarray, K: Intrinsics) -> float | None:
    """How far (mm) a 3-D point lies behind the front-most surface seen within
    ``SURFACE_PX`` of frame pixel ``uv`` (negative in front of it; None when nothing
    valid is seen there): a point taken through a handle's opening lies far behind."""
    h, w = depth_mm.shape
    u, v = (round(float(x)) for x in uv)
    r = SURFACE_PX
    v0, v1, u0, u1 = max(v - r, 0), min(v + r + 1, h), max(u - r, 0), min(u + r + 1, w)
    if v0 >= v1 or u0 >= u1:  # a pixel off the frame: nothing seen near it
        return None
    vs, us = np.mgrid[v0:v1, u0:u1]
    win = depth_mm[v0:v1, u0:u1]
    near = (np.square(vs - v) + np.square(us - u) <= r * r) & (win > 0)
    if not near.any():
        return None
    return float(MM_PER_M * np.asarray(point_m, float)[2] - win[near].min())


def behind_surface_mm(point_m, depth_mm: np.ndarray, K: Intrinsics) -> float | None:
    """How far (mm) a 3-D point lies deeper than the surface seen on its camera ray in
    the frame (``hand.surface.behind_mm`` with the frame as its image; at a hole
    the nearest valid pixel within 2 px)."""
    return behind_mm(point_m, depth_mm, Crop(0.0, 0.0, 1.0, 1.0, depth_mm.shape[0]), K, 2)


def method_checks(m, depth_mm: np.ndarray, K: Intrinsics, plane) -> dict:
    """The 3-D checks of one graspable method against the frame as seen."""
    out = {
        "channel": m.channel,
        "uv_frame": [float(x) for x in m.uv_frame],
        "point_behind_mm": None,
        "wrist_behind_mm": None,
        "pregrasp_behind_mm": None,
        "below_table_mm": None,
    }
    if m.point_m is not None:
        at = project(np.asarray(m.point_m, float)[None], K)[0]
        out["point_behind_mm"] = behind_front_mm(m.point_m, at, depth_mm, K)
    if m.configuration is not None:
        cfg = m.configuration
        out["backed_off_mm"] = MM_PER_M * cfg.backed_off_m
        out["clear"] = cfg.clear  # recall's own verdict (hand.configuration.back_off)
        out["approach"] = [float(x) for x in cfg.approach]
        out["wrist_behind_mm"] = behind_surface_mm(cfg.position_m, depth_mm, K)
        out["pregrasp_behind_mm"] = behind_surface_mm(cfg.pregrasp_position(), depth_mm, K)
        if plane is not None:
            out["below_table_mm"] = below_support_mm(cfg, plane)
    behind = out["point_behind_mm"]  # None with a point: nothing seen near its pixel
    out["point_off"] = m.point_m is not None and (behind is None or behind > SURFACE_MM)
    out["wrist_inside"] = any(
        out[k] is not None and out[k] > BEHIND_MM for k in ("wrist_behind_mm", "pregrasp_behind_mm")
    )
    out["through_table"] = out["below_table_mm"] is not None and (
        out["below_table_mm"] > THROUGH_TABLE_MM
    )
    return out


def score_frame(results: list, objects: list[LabelledObject]) -> list[dict]:
    """Each labelled object against the recalled ``results`` (one RecallResult per object
    found, with ``object_mask``): found, whole, merged, the kinds recalled, methods off."""
    match = []
    for o in objects:
        counts = [_pixel_count(r.object_mask, o.body) for r in results]
        match.append(int(np.argmax(counts)) if counts and max(counts) > 0 else None)
    out = []
    for i, (o, j) in enumerate(zip(objects, match)):
        rec = {
            "name": o.name,
            "kinds": o.kinds,
            "whole_expected": o.whole,
            "handle_visible": o.handle is not None,
            "object_id": j,
        }
        if j is None:
            rec.update(found=False, whole=False, box_iou=0.0, box_cover=0.0, merged_with=[])
            rec.update(handle_recalled=False, body_recalled=False, off_object=[])
            rec["invented_handle"] = False
            out.append(rec)
            continue
        r = results[j]
        iou, cover = box_overlap(r.object_box(), o.extent)
        good = [m for m in r.methods if m.graspable]
        # a method on another labelled object of the same match lies on an object: the
        # fault is the merge, counted as such, not a method off every object
        merged = [objects[k] for k, jk in enumerate(match) if jk == j and k != i]
        boxes = _boxes(o) + [b for other in merged for b in _boxes(other)]
        off = [m.channel for m in good if not any(_inside(m.uv_frame, b) for b in boxes)]
        rec.update(
            found=True,
            box_iou=float(iou),
            box_cover=float(cover),
            whole=bool(cover >= WHOLE_COVER and iou >= WHOLE_IOU),
            merged_with=[other.name for other in merged],
            body_recalled=any(_inside(m.uv_frame, o.body) for m in good),
            handle_recalled=o.handle is not None
            and any(_inside(m.uv_frame, o.handle) for m in good),
            off_object=off,
            invented_handle=o.handle is None and bool(off),
        )
        out.append(rec)
    return out


def _boxes(o: LabelledObject) -> list:
    return [o.body] if o.handle is None else [o.body, o.handle]


def evaluate_real(recaller, labels: str | Path, progress: bool = True):
    """Recall on every labelled frame -> (results dict, per-frame records for figures).

    ``labels``: a labels file, or a folder holding ``labels.json``."""

    labels = Path(labels)
    if labels.is_dir():
        labels = labels / "labels.json"
    frames = read_labels(labels)
    per_frame, records = [], []
    for f in tqdm(frames, desc="real frames", unit="frame", disable=not progress):
        name = f.depth.relative_to(labels.parent).as_posix()
        depth = load_depth(f.depth, scale=f.scale)
        K = Intrinsics.load(f.intrinsics, width=depth.shape[1], height=depth.shape[0])
        try:
            results = recaller.recall_objects(depth, K)
            error = None
        except FrameError as e:
            results, error = [], str(e)
        plane = results[0].table_plane if results else None
        objects = score_frame(results, f.objects)
        labelled = {o["object_id"] for o in objects if o["object_id"] is not None}
        checks = [
            {
                "object_id": r.object_id,
                "labelled": r.object_id in labelled,
                **method_checks(m, depth, K, plane),
            }
            for r in results
            for m in r.methods
            if m.graspable
        ]
        per_frame.append(
            {
                "file": name,
                "scene": f.scene,
                "error": error,
                "objects_found": len(results),
                "objects": objects,
                "methods": checks,
            }
        )
        records.append({"file": name, "depth_mm": depth, "results": results, "labels": f})
    return summarise(per_frame), records


def summarise(per_frame: list[dict]) -> dict:
    """The benchmark's totals over frames (counts, and shares where they mean something)."""
    objs = [o for f in per_frame for o in f["objects"]]
    whole = [o for o in objs if o["whole_expected"]]
    handles = [o for o in objs if o["handle_visible"]]
    methods = [m for f in per_frame for m in f["methods"]]
    on_labelled = [m for m in methods if m["labelled"]]
    n_whole = sum(o["whole"] for o in whole)
    totals = {
        "frames": len(per_frame),
        "frames_failed": sum(f["error"] is not None for f in per_frame),
        "objects_scored": len(whole),
        "found_whole": n_whole,
        "merged": sum(bool(o["merged_with"]) for o in whole),
        "handles_visible": len(handles),
        "handles_recalled": sum(o["handle_recalled"] for o in handles),
        "bodies_recalled": sum(o["body_recalled"] for o in whole),
        "off_object": sum(len(o["off_object"]) for o in objs),
        "invented_handles": sum(o["invented_handle"] for o in objs),
    }
    totals["failing_3d"] = sum(
        m["point_off"] or m["wrist_inside"] or m["through_table"] for m in methods
    )
    for name, ms in (("", methods), ("labelled_", on_labelled)):
        totals[f"{name}graspable_methods"] = len(ms)
        totals[f"{name}point_behind_surface"] = sum(m["point_off"] for m in ms)
        totals[f"{name}wrist_inside_surface"] = sum(m["wrist_inside"] for m in ms)
        totals[f"{name}through_table"] = sum(m["through_table"] for m in ms)
        totals[f"{name}marked_not_clear"] = sum(m.get("clear") is False for m in ms)
    return {
        "format": "multigrasp-eval-real",
        "tolerances": {
            "whole_cover": WHOLE_COVER,
            "whole_iou": WHOLE_IOU,
            "box_slack_px": BOX_SLACK_PX,
            "surface_mm": SURFACE_MM,
            "surface_px": SURFACE_PX,
            "behind_mm": BEHIND_MM,
            "through_table_mm": THROUGH_TABLE_MM,
        },
        "totals": totals,
        "frames": per_frame,
    }
