"""Labels of one view: afforded and look-alike positions in the crop (the heatmaps of
those positions are made by ``multigrasp.heatmaps``)."""

from __future__ import annotations

import numpy as np

from multigrasp.camera import Crop, Intrinsics, project, transform
from multigrasp.synth.objects import GRASP_KINDS, LOOKALIKE_KINDS, SynthObject

MAX_AFFORDED = len(GRASP_KINDS)  # one nominal position per grasp kind at most
MAX_LOOKALIKES = 8
LOOKALIKE_MIN_DIST_M = 0.01  # a look-alike must be this far from every afforded position
LOOKALIKE_MIN_DIST_PX = 2.0  # ... and this far in crop pixels


def to_crop(points_obj: np.ndarray, T_cw: np.ndarray, K: Intrinsics, crop: Crop):
    """Object-frame points (N, 3) -> camera-frame points (N, 3) and crop pixels (N, 2)."""
    p = transform(T_cw, np.asarray(points_obj, dtype=np.float64).reshape(-1, 3))
    return p, crop.from_frame(project(p, K))


def view_lookalikes(obj: SynthObject, view_azimuth: float) -> list[tuple[str, np.ndarray]]:
    """Places that look graspable but are not, for a camera at ``view_azimuth`` (rad).

    Besides the object's own (inside of a handle loop, a side blocked by the
    handle, air above), a cup without a handle loop gets the imaginary handle place
    left and right of its body as seen from the camera; every object gets air
    beside it and the table in front of it.
    """
    out = [(kind, p) for kind, pts in obj.lookalikes.items() for p in pts]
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
) -> dict[str, np.ndarray]:
    """Afforded and look-alike positions of one view, padded to fixed sizes.

    A look-alike in the air or on the table is kept only where the crop's
    ``object_mask`` shows no object, so that it looks like what it is.

    Returns ``afforded_kind`` (A,) int8 (-1 = none), ``afforded_uv`` (A, 2) crop px,
    ``afforded_xyz`` (A, 3) camera frame m, and the same for ``lookalike_*`` (L,).
    """
    kinds = list(obj.regions)
    a_xyz, a_uv = to_crop(np.array([obj.regions[k].point for k in kinds]), T_cw, K, crop)
    looks = view_lookalikes(obj, view_azimuth)
    l_xyz, l_uv = to_crop(np.array([p for _, p in looks]), T_cw, K, crop)
    keep = []
    for i, (kind, _) in enumerate(looks):
        d3 = np.linalg.norm(a_xyz - l_xyz[i], axis=1).min()
        d2 = np.linalg.norm(a_uv - l_uv[i], axis=1).min()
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
