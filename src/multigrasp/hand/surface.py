"""Points on the surface the camera sees: a grasp point from a heatmap peak and the
depth under it, kept on the object where the peak looks through a hole, and how far a
point lies behind that surface."""

from __future__ import annotations

import numpy as np

from multigrasp.camera import Crop, Intrinsics, project, unproject
from multigrasp.conventions import MM_PER_M


def nearest_valid(depth_mm: np.ndarray, v: int, u: int, among=None) -> tuple[int, int] | None:
    """The valid pixel (v, u) of ``depth_mm`` nearest (v, u), of those in the bool mask
    ``among`` where it has any; None where no pixel is valid."""
    valid = depth_mm > 0
    if among is not None and (valid & among).any():
        valid &= among
    vs, us = np.nonzero(valid)
    if len(vs) == 0:
        return None
    k = int(np.argmin(np.square(vs - v) + np.square(us - u)))
    return int(vs[k]), int(us[k])


def depth_at(depth_mm: np.ndarray, uv) -> float:
    """The crop's depth (mm) at an integer-truncated pixel, or at the nearest valid one
    where it is a hole (recall's rule for a method's 3-D point)."""
    v, u = int(uv[1]), int(uv[0])
    h, w = depth_mm.shape
    if 0 <= v < h and 0 <= u < w and depth_mm[v, u] > 0:
        return float(depth_mm[v, u])
    at = nearest_valid(depth_mm, v, u)
    return float("nan") if at is None else float(depth_mm[at])


def grasp_point(depth_mm: np.ndarray, uv, crop: Crop, K: Intrinsics) -> np.ndarray:
    """A method's 3-D point (camera frame, m): the crop pixel ``uv`` unprojected at the
    crop's depth there (``depth_at``). Recall, the pose labels and evaluation all use it."""
    return unproject(crop.to_frame(np.asarray(uv, float)), depth_at(depth_mm, uv) / MM_PER_M, K)


HOLE_MM = 20.0  # the object's surface this much in front of the depth at a peak ...
HOLE_RADIUS_PX = 6  # ... within this many crop pixels (3 cm at 0.32 m) where the peak
# shows the support (through a handle's opening, past the object's edge), ...
EDGE_RADIUS_PX = 2  # ... within this many elsewhere (a peak on a depth edge) takes its place
SUPPORT_TOL_M = 0.012  # a point this close to the support plane is the support seen


def surface_point(depth_mm: np.ndarray, uv, crop: Crop, K: Intrinsics, on_object=None, plane=None):
    """A recalled method's 3-D point on the object as seen (camera frame, m):
    ``grasp_point``, unless the object's surface lies ``HOLE_MM`` or more in front of it
    near the peak: within ``HOLE_RADIUS_PX`` where that point is on the support
    (``plane``: the table or board seen through a handle's opening or past the object's
    edge), within ``EDGE_RADIUS_PX`` elsewhere (a peak on a depth edge, the far side
    seen past the near rim). The point is then the nearest pixel of that surface, at
    its own place and depth. ``on_object``: (S, S) bool, the crop pixels of the object
    found (None: every pixel). A peak on a hole of the sensor moves first to the
    nearest valid pixel of the object: a point at a borrowed depth would lie where the
    camera sees nothing."""
    v, u = int(uv[1]), int(uv[0])
    h, w = depth_mm.shape
    if 0 <= v < h and 0 <= u < w and not depth_mm[v, u] > 0:
        at = nearest_valid(depth_mm, v, u, on_object)
        if at is not None:
            (v, u), uv = at, (float(at[1]), float(at[0]))
    p = grasp_point(depth_mm, uv, crop, K)
    if not np.all(np.isfinite(p)):
        return p
    at_support = plane is not None and abs(float(np.asarray(plane[0]) @ p) - plane[1]) <= (
        SUPPORT_TOL_M
    )
    r = HOLE_RADIUS_PX if at_support else EDGE_RADIUS_PX
    v0, v1, u0, u1 = max(v - r, 0), min(v + r + 1, h), max(u - r, 0), min(u + r + 1, w)
    vs, us = np.mgrid[v0:v1, u0:u1]
    win = depth_mm[v0:v1, u0:u1]
    d2 = np.square(vs - v) + np.square(us - u)
    front = (win > 0) & (win <= MM_PER_M * p[2] - HOLE_MM) & (d2 <= r * r)
    if on_object is not None:
        front &= on_object[v0:v1, u0:u1]
    if plane is not None and front.any():  # the support seen nearer is not the object
        fv, fu = np.nonzero(front)
        q = unproject(
            crop.to_frame(np.stack([fu + u0, fv + v0], 1).astype(float)), win[front] / MM_PER_M, K
        )
        front[fv, fu] = np.abs(q @ np.asarray(plane[0], float) - plane[1]) > SUPPORT_TOL_M
    if not front.any():
        return p
    k = int(np.argmin(np.where(front, d2, np.iinfo(d2.dtype).max)))
    pv, pu = vs.flat[k], us.flat[k]
    return unproject(crop.to_frame(np.array([pu, pv], float)), depth_mm[pv, pu] / MM_PER_M, K)


def behind_mm(
    point_m, depth_mm: np.ndarray, crop: Crop, K: Intrinsics, hole_px: int = 0
) -> float | None:
    """How far (mm) a 3-D point lies deeper than the surface the image ``depth_mm`` (a
    crop, or a frame with the identity ``crop``) shows on its camera ray: negative in
    front; None off the image, or at a hole (where the nearest valid depth within
    ``hole_px`` pixels stands in, the nearest to the camera)."""
    p = np.asarray(point_m, float)
    if p[2] <= 0:
        return None
    u, v = (int(np.floor(x + 0.5)) for x in crop.from_frame(project(p[None], K)[0]))
    h, w = depth_mm.shape
    if not (0 <= u < w and 0 <= v < h):
        return None
    z = depth_mm[v, u]
    if z <= 0 and hole_px > 0:
        r = hole_px
        win = depth_mm[max(v - r, 0) : v + r + 1, max(u - r, 0) : u + r + 1]
        z = win[win > 0].min() if (win > 0).any() else 0.0
    return None if z <= 0 else float(MM_PER_M * p[2] - z)
