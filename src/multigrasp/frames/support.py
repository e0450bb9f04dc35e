"""The support: the plane the objects of a frame stand on, found among the planes in view
(a table, the floor beyond it, a board or tray on it, a wall), and the height of every
pixel above it."""

from __future__ import annotations

import cv2
import numpy as np

from multigrasp.camera import Intrinsics, unproject
from multigrasp.conventions import MM_PER_M
from multigrasp.frames.masks import MIN_OBJECT_PX, opened, region_stats

TABLE_TOL_MM = 8.0  # a point this close to the fitted plane belongs to the table
MAX_HEIGHT_M = 0.5  # what stands higher above the table is not an object on it
TABLE_POINTS = 6000  # the frame's points the table is fitted to (a strided subsample)
SUPPORT_PLANES = 4  # planes sought, one after another, for the one objects stand on
SUPPORT_MIN_SHARE = 0.05  # of the frame's points: a smaller plane is not a support
SUPPORT_CONTACT = 0.25  # share of an object's outline on its support (seen in the image)
SAME_SURFACE_DEG = 5.0  # planes this parallel and within 16 mm are one noisy surface
SUPPORT_STEP = 4  # the support is chosen on every fourth row and column
RANSAC_FINALISTS = 10  # hypotheses scored on the whole 2,000-point subsample
KEEP_PLANE_SHARE = 0.9  # a previous plane is kept while it holds this share of its inliers

_SQUARE5 = np.ones((5, 5), np.uint8)


def _points(depth_mm: np.ndarray, K: Intrinsics, n: int) -> np.ndarray:
    """About ``n`` valid points of the frame on a regular grid (camera frame, m)."""
    step = max(1, int(np.sqrt(depth_mm.size / n)))
    vs, us = np.nonzero(depth_mm[::step, ::step] > 0)
    us, vs = us * step, vs * step
    return unproject(np.stack([us, vs], 1), depth_mm[vs, us] / MM_PER_M, K)


def _refit(p: np.ndarray, inliers: np.ndarray):
    """The least-squares plane through ``p[inliers]``, its normal toward the camera."""
    q = p[inliers]
    centre = q.mean(0)
    q = q - centre
    n = np.linalg.eigh(q.T @ q)[1][:, 0]
    if n @ centre > 0:  # point the normal toward the camera (origin)
        n = -n
    return n, float(n @ centre)


def fit_table(depth_mm: np.ndarray, K: Intrinsics, rng=None, iterations: int = 300, previous=None):
    """The plane the objects stand on (camera frame, m): (normal n, offset c) with
    n . p = c for points p on the plane and n pointing toward the camera. None if no plane.

    Planes are found by RANSAC (``_ransac``) among ``TABLE_POINTS`` points of the frame,
    each refitted on its inliers by least squares; ``fit_table_share`` says which of
    them is the support.
    With ``previous`` (a plane and its inlier share from an earlier frame), that plane is
    checked first and, while it still holds ``KEEP_PLANE_SHARE`` of its inliers (the
    camera has not moved), refitted on them instead of searched for again.
    """
    fit = fit_table_share(depth_mm, K, rng, iterations, previous)
    return None if fit is None else fit[0]


def fit_table_share(
    depth_mm: np.ndarray, K: Intrinsics, rng=None, iterations: int = 300, previous=None
):
    """``fit_table``'s plane and the share of the frame's points on it (its inliers), or
    None: what ``previous`` takes on the next frame.

    Up to ``SUPPORT_PLANES`` planes are found one after another (each by RANSAC on the
    points the ones before leave); where there are several (the floor beyond a table, a
    board or tray on it, a wall), the support is the one with the most pixels of objects
    standing on it (``supported_px``), the largest plane where none has any."""
    p = _points(depth_mm, K, TABLE_POINTS)
    if len(p) < 50:
        return None
    tol = TABLE_TOL_MM / MM_PER_M
    if previous is not None:
        (n0, c0), share0 = previous
        inl = np.abs(p @ n0 - c0) < tol
        if inl.mean() >= KEEP_PLANE_SHARE * share0:
            return _with_share(_refit(p, inl), p, tol)
    rng = rng or np.random.default_rng(0)
    planes, free = [], np.ones(len(p), bool)
    for k in range(SUPPORT_PLANES):
        inl = _ransac(p[free], rng, iterations, tol)
        if inl is None or inl.sum() < (0.1 if k == 0 else SUPPORT_MIN_SHARE) * len(p):
            break
        plane = _refit(p[free], inl)
        free &= np.abs(p @ plane[0] - plane[1]) >= tol
        if not any(_same_surface(plane, q) for q, _ in planes):
            planes.append(_with_share(plane, p, tol))
        if free.sum() < SUPPORT_MIN_SHARE * len(p):
            break
    if len(planes) < 2:
        return planes[0] if planes else None
    scores = [
        supported_px(depth_mm, K, plane, [q for q, _ in planes if q is not plane])
        for plane, _ in planes
    ]
    best = max(range(len(planes)), key=lambda i: (scores[i], planes[i][1]))
    return planes[best]


def _same_surface(a, b) -> bool:
    """Two planes within ``SAME_SURFACE_DEG`` and two table tolerances of each other: one
    surface, its points split by the sensor's noise (a far table is a few mm thick)."""
    parallel = float(np.asarray(a[0]) @ np.asarray(b[0])) > np.cos(np.radians(SAME_SURFACE_DEG))
    return parallel and abs(a[1] - b[1]) < 2 * TABLE_TOL_MM / MM_PER_M


def _ransac(p: np.ndarray, rng, iterations: int, tol: float) -> np.ndarray | None:
    """The inliers (bool over ``p``) of the plane through 3 of the points ``p`` that most
    of them lie on, or None.

    All hypotheses are scored at once on 200 points of a 2,000-point subsample (one
    matrix product), the ``RANSAC_FINALISTS`` best on all 2,000."""
    if len(p) < 3:
        return None
    tri = p[rng.integers(0, len(p), (iterations, 3))]  # (I, 3 points, 3)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    if not ok.any():
        return None
    n, a = n[ok] / norm[ok, None], tri[ok, 0]
    sub = p[rng.choice(len(p), min(2000, len(p)), replace=False)].astype(np.float32)
    off = np.sum(n * a, 1).astype(np.float32)
    # every hypothesis on a tenth of the subsample, the best few on all of it: a third
    # off the fit, the same planes within 0.1 degree and 1.3 mm on 280 rendered tables
    few = _inliers(sub[: len(sub) // 10], n, off, tol)
    top = np.argsort(-few, kind="stable")[:RANSAC_FINALISTS]
    i = int(top[np.argmax(_inliers(sub, n[top], off[top], tol))])
    return np.abs((p - a[i]) @ n[i]) < tol


def supported_px(
    depth_mm: np.ndarray, K: Intrinsics, plane, others=(), step: int = SUPPORT_STEP
) -> int:
    """How many pixels (of every ``step``-th row and column) belong to objects standing
    on ``plane``: regions above it which touch it along ``SUPPORT_CONTACT`` of their
    outline, and which do not lie mostly on one of the ``others`` planes (a table that
    stands on the floor is a support itself, not an object; seen from a wall, the table
    and all it carries are one region in front of it). A plane through the objects
    (the tops of books) touches them only along their own sides."""
    d = depth_mm[::step, ::step]
    valid = d > 0
    along = height_map(depth_mm, K, plane, step)
    c = plane[1]
    tol = TABLE_TOL_MM / MM_PER_M
    near = valid & (np.abs(along - c) < tol)
    n, labels, stats, _ = region_stats(opened(standing_mask(valid, along, c), 1))
    if n == 0:
        return 0
    # the pixels around each region (within 2 px), labelled by the region they border
    ring = cv2.dilate(labels.astype(np.float32), _SQUARE5).astype(np.int64)
    ring[(labels > 0) | ~valid] = 0
    around = np.bincount(ring.ravel(), minlength=n + 1)
    touching = np.bincount(ring[near], minlength=n + 1)
    area = stats[:, cv2.CC_STAT_AREA]
    elsewhere = np.zeros(labels.shape, bool)
    for other in others:
        elsewhere |= np.abs(height_map(depth_mm, K, other, step) - other[1]) < tol
    on_other = np.bincount(labels[elsewhere], minlength=n + 1)
    ok = (touching >= SUPPORT_CONTACT * around) & (around > 0)
    ok &= (on_other <= 0.5 * area) & (area * step * step >= MIN_OBJECT_PX)
    ok[0] = False
    return int(area[ok].sum())


def _inliers(points: np.ndarray, n: np.ndarray, off: np.ndarray, tol: float) -> np.ndarray:
    """How many of ``points`` (P, 3) float32 lie within ``tol`` of each plane n . p = off."""
    d = points @ n.T.astype(np.float32)  # float32 and in place: 2 x faster
    np.subtract(d, off, out=d)
    np.abs(d, out=d)
    return np.count_nonzero(d < tol, axis=0)


def _with_share(plane, p: np.ndarray, tol: float):
    n, c = plane
    return plane, float(np.mean(np.abs(p @ n - c) < tol))


def table_share(depth_mm: np.ndarray, K: Intrinsics, plane) -> float:
    """The share of the frame's points within the table tolerance of ``plane``."""
    p = _points(depth_mm, K, TABLE_POINTS)
    return _with_share(plane, p, TABLE_TOL_MM / MM_PER_M)[1] if len(p) else 0.0


def height_map(depth_mm: np.ndarray, K: Intrinsics, plane, step: int = 1) -> np.ndarray:
    """n . p of every pixel's point, in metres (c on the table, c + h at height h); of
    every ``step``-th row and column."""
    # n . unproject(u, v, z) - c, separably: z (n0 (u - cx) / fx + n1 (v - cy) / fy + n2)
    h, w = depth_mm.shape
    n, _ = plane
    cols = (n[0] * (np.arange(0, w, step) - K.cx) / K.fx / MM_PER_M).astype(np.float32)
    rows = ((n[1] * (np.arange(0, h, step) - K.cy) / K.fy + n[2]) / MM_PER_M).astype(np.float32)
    return depth_mm[::step, ::step] * (rows[:, None] + cols[None, :])


def standing_mask(valid: np.ndarray, along: np.ndarray | None, c: float) -> np.ndarray:
    """The pixels between just above the table and ``MAX_HEIGHT_M`` over it (every valid
    one without a table)."""
    if along is None:
        return valid.copy()
    lo, hi = c + TABLE_TOL_MM / MM_PER_M * 1.5, c + MAX_HEIGHT_M
    return valid & (cv2.inRange(along, lo, hi) > 0)
