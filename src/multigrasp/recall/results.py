"""What recall returns: one GraspMethod per heatmap channel, a frame's RecallResult,
and the rule that reports each graspable method once and with a hand."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from multigrasp.camera import Crop, Intrinsics, crop_points, mask_box
from multigrasp.conventions import MM_PER_M
from multigrasp.hand.configuration import HandConfiguration
from multigrasp.hand.grasp_pose import MIN_HAND_POINTS, GraspPose

DUPLICATE_MM = 15.0  # graspable methods whose 3-D points are this close ...
SAME_KIND_DEG = 45.0  # ... and whose hands approach within this angle are one grasp (a
# handle grasp from the side is never one with a rim grasp from above at the same place)
DUPLICATE_OVERLAP = 0.25  # without approaches (no pose network), hands sharing this part
# of the smaller hand stand for the same kind


@dataclass
class GraspMethod:
    """One recalled grasping method (one heatmap channel)."""

    channel: int
    uv_crop: np.ndarray  # (2,) heatmap peak, crop pixels
    uv_frame: np.ndarray  # (2,) the same in frame pixels
    point_m: np.ndarray | None  # (3,) camera frame, when intrinsics are known
    heatmap: np.ndarray  # (S, S) in [0, 1]
    certainty: float
    graspable: bool
    hand_mask: np.ndarray | None = None  # (S, S) bool, graspable (or --all-channels) only
    hand_depth_mm: np.ndarray | None = None  # (S, S), NaN outside the hand
    hand_points_m: np.ndarray | None = None  # (N, 3) camera frame
    grasp_pose: GraspPose | None = None  # approach, wrist pose, width (graspable, with K)
    configuration: HandConfiguration | None = None  # the pose network's (graspable, with K)
    pose_output: tuple | None = field(default=None, repr=False)  # its raw output, crop frame
    channels: list[int] = field(default_factory=list)  # every channel that recalled it
    reason: str | None = None  # why a method above the threshold is not graspable

    def not_graspable(self, reason: str) -> None:
        """Take the method out of the graspable ones, its grasp with it, saying why."""
        self.graspable, self.grasp_pose, self.configuration = False, None, None
        self.reason = reason

    def to_dict(self) -> dict:
        """Numbers only (no images), for recall.json."""
        d = {
            "channel": self.channel,
            "uv_crop": self.uv_crop.tolist(),
            "uv_frame": self.uv_frame.tolist(),
            "point_m": None if self.point_m is None else self.point_m.tolist(),
            "certainty": self.certainty,
            "graspable": self.graspable,
            "channels": self.channels or [self.channel],
            "heatmap_peak": float(self.heatmap.max()),
        }
        if self.reason is not None:
            d["reason"] = self.reason
        if self.hand_mask is not None:
            d["hand_pixels"] = int(self.hand_mask.sum())
            d["hand_depth_mm_mean"] = (
                float(np.nanmean(self.hand_depth_mm)) if self.hand_mask.any() else None
            )
        if self.grasp_pose is not None:
            d["grasp_pose"] = self.grasp_pose.to_dict()
        if self.configuration is not None:
            d["configuration"] = self.configuration.to_dict()
        return d

    def hand_depth_frame(self, crop: Crop, shape: tuple[int, int]) -> np.ndarray:
        """The hand depth (mm, 0 = none) painted into a frame of ``shape``."""
        out = np.zeros(shape, np.float32)
        if self.hand_mask is None:
            return out
        vs, us = np.nonzero(self.hand_mask)
        uv = crop.to_frame(np.stack([us, vs], 1).astype(float))
        for du in np.linspace(-0.5, 0.5, 3):
            for dv in np.linspace(-0.5, 0.5, 3):
                fu = np.rint(uv[:, 0] + du * crop.su).astype(int)
                fv = np.rint(uv[:, 1] + dv * crop.sv).astype(int)
                ok = (fu >= 0) & (fu < shape[1]) & (fv >= 0) & (fv < shape[0])
                out[fv[ok], fu[ok]] = self.hand_depth_mm[vs[ok], us[ok]]
        return out


@dataclass
class FrameCrop:
    """The object found in a frame and the network's view of it."""

    crop: Crop  # crop <-> frame pixel mapping
    depth_mm: np.ndarray  # (S, S) object image, mm (0 = invalid)
    mask: np.ndarray | None  # frame mask of the object found (None: the frame was a crop)
    intrinsics: Intrinsics | None
    warnings: list[str] = field(default_factory=list)  # what the user should know
    table_normal: np.ndarray | None = None  # unit, camera frame, toward the camera
    table_offset_m: float | None = None  # the support plane: n . p = offset (m)
    others: np.ndarray | None = None  # frame mask of the other objects found beside it
    # seconds of the parts of cropping (per frame): "crop.table" fitting or checking the
    # table, "crop.objects" finding and splitting the objects (the segmenter's share)
    timings: dict[str, float] = field(default_factory=dict)
    frame_depth_mm: np.ndarray | None = field(default=None, repr=False)  # the whole frame


@dataclass
class RecallResult:
    """Every method of one frame, best first, with the crop and the stage timings (s)."""

    methods: list[GraspMethod]
    crop: Crop
    object_depth_mm: np.ndarray  # (S, S) the network's view, mm (0 = invalid)
    object_mask: np.ndarray | None  # frame mask of the object found
    intrinsics: Intrinsics | None
    timings: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)  # e.g. objects that may be merged
    object_id: int | None = None  # recall_objects: rank from the image centre, per frame
    table_normal: np.ndarray | None = None  # unit, camera frame, toward the camera
    others: np.ndarray | None = field(default=None, repr=False)  # the other objects' mask
    table_offset_m: float | None = None  # the support plane: table_normal . p = offset (m)
    # the whole frame, mm (None: the frame was the crop): hands are cleared against it
    frame_depth_mm: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def of(cls, f: FrameCrop, methods: list[GraspMethod], timings: dict) -> RecallResult:
        """The result of the networks' ``methods`` on the cropped frame ``f``."""
        return cls(
            methods,
            f.crop,
            f.depth_mm,
            f.mask,
            f.intrinsics,
            timings,
            f.warnings,
            table_normal=f.table_normal,
            others=f.others,
            table_offset_m=f.table_offset_m,
            frame_depth_mm=f.frame_depth_mm,
        )

    @property
    def table_plane(self) -> tuple[np.ndarray, float] | None:
        """The support plane (unit normal toward the camera, offset m), or None."""
        if self.table_normal is None or self.table_offset_m is None:
            return None
        return self.table_normal, self.table_offset_m

    def object_box(self) -> list[int] | None:
        """The object's mask box in frame pixels (u0, v0, u1, v1), u1 and v1 exclusive."""
        box = None if self.object_mask is None else mask_box(self.object_mask)
        return None if box is None else [int(x) for x in box]

    def object_points(self, only_object: bool = False) -> np.ndarray:
        """The object image as a point cloud (N, 3), camera frame, for figures and PLY;
        ``only_object``: the pixels of the object found (no table), where it was found."""
        if self.intrinsics is None:
            return np.zeros((0, 3))
        keep = self.object_depth_mm > 0
        if only_object and self.object_mask is not None:
            keep &= self.on_object()
        return crop_points(np.where(keep, self.object_depth_mm, 0.0), self.crop, self.intrinsics)

    def on_object(self) -> np.ndarray | None:
        """(S, S) bool: the crop pixels whose nearest frame pixel is on the object found
        (None when the frame was a crop)."""
        if self.object_mask is None:
            return None
        S = self.crop.size
        vs, us = np.mgrid[0:S, 0:S]
        uv = np.rint(self.crop.to_frame(np.stack([us.ravel(), vs.ravel()], 1).astype(float)))
        h, w = self.object_mask.shape
        fu, fv = (
            np.clip(uv[:, 0].astype(int), 0, w - 1),
            np.clip(uv[:, 1].astype(int), 0, h - 1),
        )
        return self.object_mask[fv, fu].reshape(S, S)

    def moveit_grasps(self) -> list[dict]:
        """Each graspable method's configuration shaped like ``moveit_msgs/Grasp``."""
        obj = self.object_id or 0
        return [
            m.configuration.moveit_grasp(
                f"object{obj}_channel{m.channel}", m.certainty, self.table_normal, (f"object{obj}",)
            )
            for m in self.methods
            if m.graspable and m.configuration is not None
        ]

    def to_dict(self) -> dict:
        return {
            "object_id": self.object_id,
            "object_box": self.object_box(),
            "methods": [m.to_dict() for m in self.methods],
            "moveit_grasps": self.moveit_grasps(),
            "table_normal": None if self.table_normal is None else self.table_normal.tolist(),
            "table_offset_m": self.table_offset_m,
            "graspable": [m.channel for m in self.methods if m.graspable],
            "crop": dict(zip(("u0", "v0", "su", "sv"), self.crop.as_array().tolist())),
            "crop_size_px": self.crop.size,
            "intrinsics": None if self.intrinsics is None else self.intrinsics.to_dict(),
            "timings_s": self.timings,
            "warnings": self.warnings,
        }


def not_on_others(methods: list[GraspMethod], own: np.ndarray, others: np.ndarray) -> None:
    """A graspable method whose frame pixel lies on another object found in the frame
    (``others``), not on this one's mask (``own``), grasps that other object: it is not
    this object's (``reason`` says so)."""
    h, w = others.shape
    for m in methods:
        if not m.graspable or m.uv_frame is None:
            continue
        u, v = (int(x) for x in np.rint(m.uv_frame))
        if 0 <= v < h and 0 <= u < w and others[v, u] and not own[v, u]:
            m.not_graspable("it lies on another object found in the frame")


def not_in_view(methods: list[GraspMethod], shape: tuple[int, int]) -> None:
    """A graspable method whose frame pixel lies outside the frame (``shape``: height,
    width) is not graspable: the crop reached past the image's edge, where the networks
    saw the nearest valid depth repeated, and nothing of the object there was seen."""
    h, w = shape
    for m in methods:
        if not m.graspable or m.uv_frame is None:
            continue
        u, v = m.uv_frame
        if not (-0.5 <= u < w - 0.5 and -0.5 <= v < h - 0.5):
            m.not_graspable("it lies outside the frame, where the camera saw nothing")


def distinct_methods(methods: list[GraspMethod], mm_per_px: float) -> None:
    """Each graspable method once, with a hand: a method whose hand network drew
    (almost) no hand is not graspable, and one that is the grasp of a more certain one
    is folded into it, its channel listed there: their 3-D points within
    ``DUPLICATE_MM`` and their kinds alike, i.e. their hands' approaches within
    ``SAME_KIND_DEG`` (where a method has no configuration: their hands overlapping by
    ``DUPLICATE_OVERLAP``). ``reason`` says which and why. ``mm_per_px``: the crop's
    scale, for methods without 3-D points."""
    kept: list[GraspMethod] = []
    for m in methods:  # most certain first
        m.channels = [m.channel]
        if not m.graspable:
            continue
        if m.hand_mask is None or m.hand_mask.sum() < MIN_HAND_POINTS:
            m.not_graspable("the hand network drew no hand for it")
            continue
        for k in kept:
            why = _same_grasp(m, k, mm_per_px)
            if why is not None:
                m.not_graspable(f"the same grasp as channel {k.channel} ({why})")
                k.channels.append(m.channel)
                break
        else:
            kept.append(m)


def _same_grasp(m: GraspMethod, k: GraspMethod, mm_per_px: float) -> str | None:
    """Why ``m`` is the grasp ``k`` already is (its points and kind), or None."""
    if m.point_m is not None and k.point_m is not None:
        d_mm = MM_PER_M * float(np.linalg.norm(m.point_m - k.point_m))
    else:
        d_mm = mm_per_px * float(np.linalg.norm(m.uv_crop - k.uv_crop))
    if d_mm > DUPLICATE_MM:
        return None
    if m.configuration is not None and k.configuration is not None:
        cos = float(np.clip(m.configuration.approach @ k.configuration.approach, -1.0, 1.0))
        angle = float(np.degrees(np.arccos(cos)))
        if angle > SAME_KIND_DEG:
            return None
        return f"points {d_mm:.0f} mm apart, approaches {angle:.0f} degrees apart"
    inter = np.logical_and(m.hand_mask, k.hand_mask).sum()
    share = inter / max(min(m.hand_mask.sum(), k.hand_mask.sum()), 1)
    if share < DUPLICATE_OVERLAP:
        return None
    return f"points {d_mm:.0f} mm apart, hands sharing {100 * share:.0f} %"
