"""Labels of one view: afforded and look-alike positions in the crop (the heatmaps of
those positions are made by ``multigrasp.heatmaps``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from multigrasp.camera import Crop, Intrinsics, project, transform
from multigrasp.synth.objects import GRASP_KINDS, LOOKALIKE_KINDS, WIDE_RIM_M, SynthObject

MAX_AFFORDED = len(GRASP_KINDS)  # one nominal position per grasp kind at most
MAX_LOOKALIKES = 8
LOOKALIKE_MIN_DIST_M = 0.01  # a look-alike must be this far from every afforded position
LOOKALIKE_MIN_DIST_PX = 2.0  # ... and this far in crop pixels
# A place on a part (handle, knob, arch, a wide rim's edge) with a neighbour's surface
# this close leaves no room for the fingers: it is no longer afforded
BLOCK_M = 0.03
ON_PART = ("handle", "knob", "top_handle", "tab")


@dataclass
class Neighbour:
    """Another object standing beside the one whose grasps are labelled."""

    obj: SynthObject
    T_wo: np.ndarray  # world-from-neighbour (4, 4)
    mesh: object = field(default=None, repr=False)  # its trimesh in the world frame

    def sdf(self, p_world: np.ndarray) -> np.ndarray:
        """Signed distance (m) of world points to the neighbour's surface."""
        return self.obj.sdf(transform(np.linalg.inv(self.T_wo), p_world))


def camera_azimuth(T_cw: np.ndarray, T_wo: np.ndarray | None = None) -> float:
    """The azimuth (rad) of the camera seen from an object's axis, in the object's frame
    (world-from-object ``T_wo``; the world's when None)."""
    eye = -T_cw[:3, :3].T @ T_cw[:3, 3]
    if T_wo is not None:
        eye = transform(np.linalg.inv(T_wo), eye)
    return float(np.arctan2(eye[1], eye[0]))


def blocked_kinds(obj: SynthObject, neighbours, toward: float) -> tuple[str, ...]:
    """The afforded kinds whose place a neighbour leaves no room to grasp (``BLOCK_M``)."""
    out = []
    for kind, region in obj.regions.items():
        on_part = kind in ON_PART or (kind == "rim" and region.size > WIDE_RIM_M)
        if not on_part or not neighbours:
            continue
        p = obj.afforded_point(kind, toward)[None]
        if min(float(n.sdf(p)[0]) for n in neighbours) < BLOCK_M:
            out.append(kind)
    return tuple(out)


def neighbour_places(neighbours, T_cw: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """Every afforded place of the neighbours (world frame), as look-alikes; loose
    items (``synth.items.Item``) have none."""
    out = []
    for n in (n for n in neighbours if isinstance(n, Neighbour)):
        toward = camera_azimuth(T_cw, n.T_wo)
        for kind in n.obj.regions:
            out.append(("neighbour", transform(n.T_wo, n.obj.afforded_point(kind, toward))))
    return out


def to_crop(points_obj: np.ndarray, T_cw: np.ndarray, K: Intrinsics, crop: Crop):
    """Object-frame points (N, 3) -> camera-frame points (N, 3) and crop pixels (N, 2)."""
    p = transform(T_cw, np.asarray(points_obj, dtype=np.float64).reshape(-1, 3))
    return p, crop.from_frame(project(p, K))


def beside(obj: SynthObject, view_azimuth: float) -> list[tuple[str, np.ndarray]]:
    """Look-alikes beside the object for a camera at ``view_azimuth`` (rad): a cup
    without a handle loop gets the imaginary handle place left and right of its body as
    seen from the camera; every object gets air beside it and the table in front of it."""
    out = []
    H, r = obj.height, obj.radius
    for s in (-1.0, 1.0):
        a = view_azimuth + s * np.pi / 2
        side = np.array([np.cos(a), np.sin(a), 0.0])
        if not obj.handle_side:
            out.append(("imaginary_handle", side * (r + 0.025) + [0, 0, 0.55 * H]))
        out.append(("air", side * (r + 0.07) + [0, 0, 0.8 * H]))
    front = np.array([np.cos(view_azimuth), np.sin(view_azimuth), 0.0])
    out.append(("table", front * (r + 0.05)))
    return out


OFF_OBJECT_KINDS = ("imaginary_handle", "air", "table")  # must be seen beside the object


def view_positions(
    obj: SynthObject,
    T_cw: np.ndarray,
    K: Intrinsics,
    crop: Crop,
    view_azimuth: float,
    object_mask: np.ndarray,
    neighbours=(),
) -> dict[str, np.ndarray]:
    """Afforded and look-alike positions of one view, padded to fixed sizes.

    A look-alike in the air or on the table is kept only where the crop's
    ``object_mask`` shows no object, so that it looks like what it is. With
    ``neighbours`` (``Neighbour``), their afforded places are look-alikes too
    (``neighbour``), and the object's places they block (``blocked_kinds``) are
    look-alikes (``blocked_by_neighbour``) instead of afforded. The camera's azimuth
    (``camera_azimuth``) picks the edge of a wide rim.

    Returns ``afforded_kind`` (A,) int8 (-1 = none), ``afforded_uv`` (A, 2) crop px,
    ``afforded_xyz`` (A, 3) camera frame m, and the same for ``lookalike_*`` (L,).
    """
    toward = camera_azimuth(T_cw)
    blocked = blocked_kinds(obj, neighbours, toward)
    kinds = [k for k in obj.regions if k not in blocked]
    points = np.array([obj.afforded_point(k, toward) for k in kinds]).reshape(-1, 3)
    a_xyz, a_uv = to_crop(points, T_cw, K, crop)
    # the object's own look-alikes first, then the neighbours' (MAX_LOOKALIKES may cut)
    looks = [(kind, p) for kind, pts in obj.lookalikes.items() for p in pts]
    looks += [("blocked_by_neighbour", obj.afforded_point(k, toward)) for k in blocked]
    looks += neighbour_places(neighbours, T_cw) + beside(obj, view_azimuth)
    l_xyz, l_uv = to_crop(np.array([p for _, p in looks]), T_cw, K, crop)
    keep = []
    for i, (kind, _) in enumerate(looks):
        d3 = np.linalg.norm(a_xyz - l_xyz[i], axis=1).min(initial=np.inf)
        d2 = np.linalg.norm(a_uv - l_uv[i], axis=1).min(initial=np.inf)
        if not np.all((l_uv[i] >= 0) & (l_uv[i] <= crop.size - 1)):
            continue
        u, v = np.rint(l_uv[i]).astype(int)
        if kind in OFF_OBJECT_KINDS and object_mask[v, u]:
            continue
        if d3 >= LOOKALIKE_MIN_DIST_M and d2 >= LOOKALIKE_MIN_DIST_PX:
            keep.append(i)
    keep = keep[:MAX_LOOKALIKES]

    def pad(n, width, fill, dtype):
        return np.full((n, width) if width else (n,), fill, dtype)

    out = {
        "afforded_kind": pad(MAX_AFFORDED, 0, -1, np.int8),
        "afforded_uv": pad(MAX_AFFORDED, 2, np.nan, np.float32),
        "afforded_xyz": pad(MAX_AFFORDED, 3, np.nan, np.float32),
        "lookalike_kind": pad(MAX_LOOKALIKES, 0, -1, np.int8),
        "lookalike_uv": pad(MAX_LOOKALIKES, 2, np.nan, np.float32),
        "lookalike_xyz": pad(MAX_LOOKALIKES, 3, np.nan, np.float32),
    }
    n = len(kinds)
    out["afforded_kind"][:n] = [GRASP_KINDS.index(k) for k in kinds]
    out["afforded_uv"][:n] = a_uv
    out["afforded_xyz"][:n] = a_xyz
    m = len(keep)
    out["lookalike_kind"][:m] = [LOOKALIKE_KINDS.index(looks[i][0]) for i in keep]
    out["lookalike_uv"][:m] = l_uv[keep]
    out["lookalike_xyz"][:m] = l_xyz[keep]
    return out
