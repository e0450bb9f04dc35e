"""Real depth frames: reading files, fitting the table, finding the object.

Depth files: 16-bit PNG in millimetres (``scale`` = units per metre, 1000 for the
Kinect / RealSense convention, 5000 for TUM-style files), float ``.npy`` in metres or
millimetres (detected from the values, or given), float TIFF. ``.npy`` files are read
with ``allow_pickle=False``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, UnidentifiedImageError

from multigrasp.camera import Intrinsics, unproject
from multigrasp.conventions import MM_PER_M
from multigrasp.errors import MultigraspError

TABLE_TOL_MM = 8.0  # a point this close to the fitted plane belongs to the table
MIN_OBJECT_PX = 150  # smallest object region (pixels) recall accepts
MAX_HEIGHT_M = 0.5  # what stands higher above the table is not an object on it
MAX_HOLE_HEIGHT_M = 0.03  # enclosed "table" patches up to this height join the object
MAX_FRAME_PIXELS = 4096 * 4096  # larger frames are refused (raise it with max_pixels)
PLAUSIBLE_DEPTH_M = (0.1, 10.0)  # the median valid depth of a frame must lie in this range


class FrameError(MultigraspError):
    """A frame that cannot be used; the message says why and what to do."""


def check_size(shape, name: str, max_pixels: int) -> None:
    n = int(np.prod(shape)) if len(shape) else 0
    if n > max_pixels:
        raise FrameError(
            f"{name}: a frame of {'x'.join(map(str, shape[::-1]))} pixels is larger than the "
            f"limit of {max_pixels:,}; raise it with --max-pixels if that is really a depth frame"
        )


def check_box(box, width: int, height: int) -> tuple[float, float, float, float]:
    """An object box (u0, v0, u1, v1) in frame pixels, checked: four finite numbers with
    u0 < u1 and v0 < v1, inside the frame."""
    try:
        u0, v0, u1, v1 = (float(x) for x in box)
    except (TypeError, ValueError):
        raise FrameError(f"box {box!r} must be four numbers u0, v0, u1, v1") from None
    if not all(np.isfinite([u0, v0, u1, v1])):
        raise FrameError(f"box {box} has a non-finite corner")
    if not (0 <= u0 < u1 <= width and 0 <= v0 < v1 <= height):
        raise FrameError(
            f"box {box} is not inside the {width}x{height} frame with u0 < u1 and v0 < v1"
        )
    return u0, v0, u1, v1


def check_pixel(pixel, width: int, height: int) -> tuple[float, float]:
    """An object pixel (u, v), checked: two finite numbers inside the frame."""
    try:
        u, v = (float(x) for x in pixel)
    except (TypeError, ValueError):
        raise FrameError(f"pixel {pixel!r} must be two numbers u, v") from None
    if not (np.isfinite([u, v]).all() and 0 <= u < width and 0 <= v < height):
        raise FrameError(f"pixel {pixel} is not inside the {width}x{height} frame")
    return u, v


def load_depth(
    path: str | Path,
    scale: float | None = None,
    unit: str | None = None,
    max_pixels: int = MAX_FRAME_PIXELS,
):
    """Read a depth file -> float32 millimetres, 0 = invalid.

    ``scale``: units per metre of an integer PNG (default 1000, i.e. millimetres).
    ``unit``: "m" or "mm" for float files (default: metres if the median is below 20).
    Frames over ``max_pixels`` are refused before they are decoded.
    """
    path = Path(path)
    if not path.exists():
        raise FrameError(f"{path}: no such file")
    if not path.is_file():
        raise FrameError(f"{path}: not a regular file (a folder, device or pipe)")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            with path.open("rb") as f:  # the header's shape first: a huge one is refused
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    check_size(np.lib.format.read_array_header_1_0(f)[0], str(path), max_pixels)
                elif version == (2, 0):
                    check_size(np.lib.format.read_array_header_2_0(f)[0], str(path), max_pixels)
            d = np.array(np.load(path, mmap_mode="r", allow_pickle=False))
        except FrameError:
            raise
        except (ValueError, EOFError, OSError, OverflowError, MemoryError) as e:
            raise FrameError(f"{path}: not a plain numeric .npy array ({e})") from e
        return to_millimetres(d, unit=unit, scale=scale, name=str(path))
    try:
        with warnings.catch_warnings():
            # PIL's own bomb warning: the size is checked here, against max_pixels
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                check_size(im.size[::-1], str(path), max_pixels)
                mode = im.mode
                d = np.asarray(im)
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError, ValueError) as e:
        if isinstance(e, FrameError):
            raise
        raise FrameError(f"{path}: not a readable image ({e})") from e
    if mode in ("RGB", "RGBA", "P", "L", "LA"):
        raise FrameError(
            f"{path}: a {mode} image, not depth; give a 16-bit PNG in millimetres "
            "or a float .npy/.tif"
        )
    return to_millimetres(d, unit=unit, scale=scale, name=str(path))


def to_millimetres(
    d: np.ndarray, unit: str | None = None, scale: float | None = None, name: str = "frame"
) -> np.ndarray:
    """An in-memory depth array -> float32 mm with 0 = invalid (NaN, inf, <= 0 are invalid)."""
    d = as_array(d, name)
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise FrameError(
            f"{name}: depth scale {scale} must be a positive number of units per metre "
            "(1000 for millimetre PNGs)"
        )
    if d.ndim == 3 and d.shape[-1] == 1:
        d = d[..., 0]
    if d.ndim != 2:
        raise FrameError(f"{name}: depth must be a 2-D image, got shape {d.shape}")
    if d.size == 0:
        raise FrameError(f"{name}: empty frame")
    if d.dtype.kind in "ui":
        if d.dtype.itemsize < 2:
            raise FrameError(f"{name}: 8-bit data cannot hold depth; give 16-bit millimetres")
        mm = d.astype(np.float32)
        if scale is not None and scale != MM_PER_M:
            with np.errstate(over="ignore"):  # an absurd scale overflows: refused below
                mm *= np.float32(MM_PER_M / scale)
    elif d.dtype.kind == "f":
        mm = d.astype(np.float32)  # a copy: the caller's array is left as it was
        if unit is None:
            # a strided sample decides as well as every pixel (metres < 20 << millimetres)
            few = mm[::4, ::4]
            few = few[np.isfinite(few) & (few > 0)]
            if not len(few):
                few = mm[np.isfinite(mm) & (mm > 0)]
            unit = "m" if len(few) and np.median(few) < 20 else "mm"
        if unit not in ("m", "mm"):
            raise FrameError(f"unit must be 'm' or 'mm', not {unit!r}")
        if unit == "m":
            with np.errstate(over="ignore"):
                mm *= np.float32(MM_PER_M)
    else:
        raise FrameError(f"{name}: depth of dtype {d.dtype} is not supported (use uint16 or float)")
    ok = mm > 0  # NaN is not
    ok &= mm < np.inf
    np.copyto(mm, np.float32(0.0), where=~ok)
    if not ok.any():
        raise FrameError(f"{name}: every pixel is invalid (0 or NaN)")
    check_plausible(mm, name)
    return mm


def as_array(d, name: str = "frame") -> np.ndarray:
    """``np.asarray(d)``, or a FrameError where ``d`` is no array (ragged lists)."""
    try:
        return np.asarray(d)
    except (ValueError, TypeError) as e:
        raise FrameError(f"{name}: not an array of depths ({e})") from None


def check_plausible(mm: np.ndarray, name: str = "frame") -> None:
    """Refuse a frame (mm, 0 = invalid) whose median valid depth is no depth camera's:
    the sign of a wrong unit or depth scale."""
    few = mm[::4, ::4]
    few = few[few > 0]
    if not len(few):
        few = mm[mm > 0]
    med = float(np.median(few)) / MM_PER_M
    lo, hi = PLAUSIBLE_DEPTH_M
    if not lo <= med <= hi:
        raise FrameError(
            f"{name}: the median depth would be {med:.4g} m, outside {lo}-{hi} m; "
            "check the unit (--depth-scale: PNG units per metre, 1000 for millimetres)"
        )


def guess_intrinsics(shape: tuple[int, int]) -> Intrinsics | None:
    """A preset for a known frame size (512x424 = Kinect v2, 640x480 = RealSense-like)."""
    from multigrasp.camera import PRESETS

    for K in PRESETS.values():
        if (K.height, K.width) == tuple(shape):
            return K
    return None


TABLE_POINTS = 6000  # the frame's points the table is fitted to (a strided subsample)
SUPPORT_PLANES = 4  # planes sought, one after another, for the one objects stand on
SUPPORT_MIN_SHARE = 0.05  # of the frame's points: a smaller plane is not a support
SUPPORT_CONTACT = 0.25  # share of an object's outline on its support (seen in the image)
SAME_SURFACE_DEG = 5.0  # planes this parallel and within 16 mm are one noisy surface
SUPPORT_STEP = 4  # the support is chosen on every second row and column
RANSAC_FINALISTS = 10  # hypotheses scored on the whole 2,000-point subsample
KEEP_PLANE_SHARE = 0.9  # a previous plane is kept while it holds this share of its inliers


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
    along = _height(depth_mm, K, plane, step)
    c = plane[1]
    tol = TABLE_TOL_MM / MM_PER_M
    near = valid & (np.abs(along - c) < tol)
    n, labels, stats, _ = _regions(opened(_standing(valid, along, c), 1))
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
        elsewhere |= np.abs(_height(depth_mm, K, other, step) - other[1]) < tol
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


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))  # 4-connectivity, as scipy's
_SQUARE5 = np.ones((5, 5), np.uint8)


def opened(mask: np.ndarray, iterations: int = 2) -> np.ndarray:
    """Binary opening with the 3 x 3 cross, ``iterations`` erosions then dilations, the
    outside of the frame empty (scipy.ndimage.binary_opening's result, by OpenCV)."""
    out = cv2.morphologyEx(
        mask.astype(np.uint8),
        cv2.MORPH_OPEN,
        _CROSS,
        iterations=iterations,
        borderType=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    return out.astype(bool)


def dilated(mask: np.ndarray, iterations: int = 2) -> np.ndarray:
    """Binary dilation with the 3 x 3 cross (scipy.ndimage.binary_dilation's result)."""
    out = cv2.dilate(
        mask.astype(np.uint8),
        _CROSS,
        iterations=iterations,
        borderType=cv2.BORDER_CONSTANT,
        borderValue=0,
    )
    return out.astype(bool)


def label4(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """4-connected regions of a mask: labels (H, W) int32, 0 = background, and their
    count (the regions scipy.ndimage.label finds)."""
    n, labels = cv2.connectedComponents(mask.astype(np.uint8), connectivity=4, ltype=cv2.CV_32S)
    return labels, n - 1


def _regions(mask: np.ndarray):
    """4-connected regions with their statistics: (count, labels (H, W), stats (count + 1,
    5) left, top, width, height, area, centroids (count + 1, 2) as (u, v)); row 0 is the
    background."""
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(
        mask.astype(np.uint8), connectivity=4, ltype=cv2.CV_32S
    )
    return n - 1, labels, stats, centroids


def _enclosed(mask: np.ndarray) -> np.ndarray:
    """The holes of ``mask``: pixels outside it that cannot reach the frame's edge."""
    h, w = mask.shape
    pad = np.zeros((h + 2, w + 2), np.uint8)
    pad[1:-1, 1:-1] = mask
    flood = np.zeros((h + 4, w + 4), np.uint8)
    cv2.floodFill(pad, flood, (0, 0), 2)
    return pad[1:-1, 1:-1] == 0


# Objects apart on the table but one region in the image (one in front of the other):
# neighbouring pixels whose points are farther apart than APART_JUMP_PX pixel spacings
# (at least APART_JUMP_MIN_M) lie on different surfaces; the pieces this cuts are one
# object again where their points seen from above come within about 1 cm (a cup's
# inside and outside, a handle in front of its body), else they are objects apart
APART_JUMP_PX = 4.0
APART_JUMP_MIN_M = 0.008
APART_CELL_M = 0.0075
APART_POINTS = 600  # of each piece, for the distances and circles seen from above
APART_PIECE_PX = 40  # smaller pieces (the sensor's noise at edges) join the nearest
APART_INSIDE = 0.8  # a piece with this share of its points in another's circle is its part

# Touching objects (one connected region) are told apart by the circles their points
# make seen from above: a wall, a rim, an opening's far side (see split_touching)
CIRCLE_TOL_M = 0.004  # a point this close to a circle lies on it
CIRCLE_R_M = (0.025, 0.15)  # radii of the objects' bodies
CIRCLE_HYPOTHESES = 200
CIRCLE_SAMPLE = 600  # points the hypotheses are scored on
CIRCLE_TRIES = 8  # circles looked for in one region, bodies or not
CIRCLE_POINTS = 2000  # at most this many of a region's points are searched for circles
CIRCLE_MIN_POINTS = 80
CIRCLE_MIN_ARC = 2.0  # rad of the circle its points must cover (a handle's loop is less)
CIRCLE_MIN_SHARE = 0.2  # of the first circle's points: a weaker one is a part, not a body
CIRCLE_FAINT_SHARE, CIRCLE_FAINT_ARC = 0.3, 3.0  # ... and one under 0.3 needs 3 rad of arc
CIRCLE_FOOT_M = 0.025  # a body's circle has points this low: it stands on the table
CIRCLE_RIM_ARC = 3.5  # rad: a circle seen this whole without a foot is a rim whose body
# others hide (a lid or knob lies inside the disc of its body, a loop is seen edge-on)
CIRCLE_OVERLAP_M = 0.01  # bodies do not pass into each other by more than this
REST_M = 0.015  # a region's points this far outside every body's disc may be another object
REST_FOOT_M = 0.015  # ... when they reach this low (a spout low on a watering can: 2-3 cm)
REST_WIDTH_M = 0.008  # ... and are this wide seen from above (std across; a handle is a line)
WINDOW_MARGIN_PX = 16  # how far past its cleaned core an object's thin parts first are sought
WINDOW_EDGE_PX = 6  # the morphology reaches 4 px: a region this far inside a window is exact


def _height(depth_mm: np.ndarray, K: Intrinsics, plane, step: int = 1) -> np.ndarray:
    """n . p of every pixel's point, in metres (c on the table, c + h at height h); of
    every ``step``-th row and column."""
    # n . unproject(u, v, z) - c, separably: z (n0 (u - cx) / fx + n1 (v - cy) / fy + n2)
    h, w = depth_mm.shape
    n, _ = plane
    cols = (n[0] * (np.arange(0, w, step) - K.cx) / K.fx / MM_PER_M).astype(np.float32)
    rows = ((n[1] * (np.arange(0, h, step) - K.cy) / K.fy + n[2]) / MM_PER_M).astype(np.float32)
    return depth_mm[::step, ::step] * (rows[:, None] + cols[None, :])


def _standing(valid: np.ndarray, along: np.ndarray | None, c: float) -> np.ndarray:
    """The pixels between just above the table and ``MAX_HEIGHT_M`` over it (every valid
    one without a table)."""
    if along is None:
        return valid.copy()
    lo, hi = c + TABLE_TOL_MM / MM_PER_M * 1.5, c + MAX_HEIGHT_M
    return valid & (cv2.inRange(along, lo, hi) > 0)


def _above(valid: np.ndarray, along: np.ndarray | None, c: float) -> np.ndarray:
    """The pixels of objects on the table: standing, and the floors they enclose."""
    above = _standing(valid, along, c)
    if along is None:
        return above
    # the floor inside a bowl or cup lies within the table's tolerance: a patch of
    # "table" that objects enclose in the image is theirs (else it cuts their rim);
    # enclosed once the sensor's few invalid pixels along the rim are bridged
    above |= valid & _enclosed(dilated(above)) & (along < c + MAX_HOLE_HEIGHT_M)
    return above


def find_objects(
    depth_mm: np.ndarray,
    K: Intrinsics | None,
    box=None,
    pixel=None,
    plane="fit",
    split=True,
    segmenter=None,
):
    """Masks of the objects standing on the table, nearest the image centre first.

    With ``box`` (u0, v0, u1, v1) or ``pixel`` (u, v), only the region there is kept.
    Without intrinsics or a table, the object is the valid region of the box, or the
    connected depth region around the pixel / the image centre. ``plane``: the table
    (n, c) if known already, None for none, "fit" to fit it here.

    Objects are sought in the window of the frame where the cleaned above-table mask has
    pixels (the sensor's isolated noise pixels, which the cleaning removes, would make it
    the whole frame), grown until every object lies ``WINDOW_EDGE_PX`` inside it: the
    masks are those the same steps give on the whole frame (tested), at the cost of the
    object's surroundings rather than of the frame. With ``split``, a region that holds
    several objects is cut between them: where they stand apart (``split_apart``), then
    where they touch (``split_touching``); or, given a ``segmenter``
    (``multigrasp.segmenter.Segmenter``), where it sees the objects.
    """
    h, w = depth_mm.shape
    if isinstance(plane, str):
        plane = fit_table(depth_mm, K) if K is not None else None
    along = None if plane is None else _height(depth_mm, K, plane)
    c = None if plane is None else plane[1]
    valid = depth_mm > 0
    if box is not None:
        u0, v0, u1, v1 = (round(x) for x in box)
        if not (0 <= u0 < u1 <= w and 0 <= v0 < v1 <= h):
            raise FrameError(f"box {box} is not inside the {w}x{h} frame")
        inside = np.zeros_like(valid)
        inside[v0:v1, u0:u1] = True
        region = _above(valid, along, c) & inside
        if plane is None and region.sum() < MIN_OBJECT_PX:
            region = valid & inside  # no table found: the box is the object
        if region.sum() < MIN_OBJECT_PX:
            return []  # only table in the box: nothing to grasp there
        return [region]
    core = opened(_standing(valid, along, c))
    x, y, bw, bh = cv2.boundingRect(core.view(np.uint8))
    if bw * bh == 0:
        return []
    margin = WINDOW_MARGIN_PX
    while True:
        win = np.s_[max(0, y - margin) : y + bh + margin, max(0, x - margin) : x + bw + margin]
        inner = (win[1].start > 0, win[0].start > 0, win[1].stop < w, win[0].stop < h)
        found, exact = _objects_in(valid[win], None if along is None else along[win], c, inner)
        if exact or not any(inner):
            break
        margin *= 2
    regions = []
    for m in found:
        full = np.zeros_like(valid)
        full[win] = m
        regions.append(full)
    if split and along is not None and segmenter is not None:
        regions = segmenter.split(depth_mm, K, plane, regions, MIN_OBJECT_PX, along, core)
    elif split and along is not None:
        apart = [a for r in regions for a in split_apart(r, depth_mm, K, plane)]
        regions = [t for a in apart for t in split_touching(a, depth_mm, K, plane)]
    if not regions:
        return []
    centres = []
    for part in regions:
        vs, us = np.nonzero(part[win])
        centres.append((us.mean() + win[1].start, vs.mean() + win[0].start))
    masks = regions
    target = np.array(pixel if pixel is not None else (w / 2, h / 2), dtype=float)
    order = np.argsort(np.linalg.norm(np.array(centres) - target, axis=1), kind="stable")
    masks = [masks[i] for i in order]
    if pixel is not None:
        u, v = int(pixel[0]), int(pixel[1])
        hit = [m for m in masks if m[v, u]]
        masks = hit or masks[:1]
    return masks


def _objects_in(valid: np.ndarray, along: np.ndarray | None, c: float | None, inner):
    """The objects of one window of the frame -> (their masks, exact): exact when none
    comes within ``WINDOW_EDGE_PX`` of the window's ``inner`` edges (left, top,
    right, bottom: True where the window's edge is not the frame's)."""
    above = _above(valid, along, c)
    # find objects on a cleaned mask (noise and thin table edges removed) ...
    n, labels, stats, _ = _regions(opened(above))
    if n == 0:
        return [], True
    # ... then each object whole from the uncleaned mask (its thin parts, handles and
    # spouts, and the pieces the cleaning cut apart: a rim seen edge-on), bridging the
    # few invalid pixels that sensors leave along depth edges. A cleaned region is
    # connected and inside the dilated mask, so it lies in one of its regions.
    nf, full, full_stats, _ = _regions(dilated(above))
    big = np.zeros(nf + 1, bool)
    for i in range(1, n + 1):
        if stats[i, cv2.CC_STAT_AREA] >= MIN_OBJECT_PX:
            x, y, bw, _ = stats[i, :4]
            first = x + int(np.argmax(labels[y, x : x + bw] == i))  # a pixel of region i
            big[full[y, first]] = True
    h, w = above.shape
    el, et, er, eb = (WINDOW_EDGE_PX * bool(i) for i in inner)
    found, exact = [], True
    for f in np.nonzero(big)[0]:
        fx, fy, fw, fh = full_stats[f, :4]
        exact &= bool(fx >= el and fy >= et and fx + fw <= w - er and fy + fh <= h - eb)
        win = np.s_[fy : fy + fh, fx : fx + fw]
        m = np.zeros_like(above)
        m[win] = (full[win] == f) & above[win]
        found.append(m)
    return found, exact


def _top_view(plane):
    """Two unit axes (e1, e2) of the table plane."""
    n = np.asarray(plane[0], float)
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.1:
        e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def split_apart(mask: np.ndarray, depth_mm: np.ndarray, K: Intrinsics, plane) -> list:
    """The objects of one connected region that stand apart on the table: [mask] when
    it is one. The region is cut where neighbouring pixels jump in depth
    (``APART_JUMP_PX``), and the pieces are joined again where they come within about
    1 cm of each other seen from above (cells of ``APART_CELL_M``), where one does not
    stand on the table or lies in the circle of another (``_piece_of``); the groups
    with ``MIN_OBJECT_PX`` pixels are the objects."""
    from scipy.spatial import cKDTree

    x, y, w, h = cv2.boundingRect(mask.view(np.uint8))
    m = mask[y : y + h, x : x + w]
    z = depth_mm[y : y + h, x : x + w].astype(np.float32) / MM_PER_M
    px = ((np.arange(x, x + w) - K.cx) / K.fx).astype(np.float32)
    py = ((np.arange(y, y + h) - K.cy) / K.fy).astype(np.float32)
    P = np.stack([z * px[None, :], z * py[:, None], z], -1)
    tol = np.maximum(APART_JUMP_MIN_M, APART_JUMP_PX * z / K.fx)
    index = np.full(m.shape, -1, np.int64)
    index[m] = np.arange(int(m.sum()))
    rows, cols = [], []
    for a, b in (
        (np.s_[:, :-1], np.s_[:, 1:]),
        (np.s_[:-1, :], np.s_[1:, :]),
    ):
        near = np.linalg.norm(P[b] - P[a], axis=-1) < tol[a]
        ok = m[a] & m[b] & near
        rows.append(index[a][ok])
        cols.append(index[b][ok])
    n, piece = _components(rows, cols, int(m.sum()))
    if n == 1:
        return [mask]
    e1, e2 = _top_view(plane)
    pts = P[m]
    xy = np.stack([pts @ e1, pts @ e2], 1)
    # pieces whose points seen from above share a cell of APART_CELL_M, or lie in cells
    # side by side (so within 2.2 cells), are one: the sensor's noise at edges makes
    # hundreds of tiny pieces, which bridge the rim of a cup between inside and outside
    cell = np.floor(xy / APART_CELL_M).astype(np.int64)
    cell -= cell.min(0) - 1  # from 1, so that no neighbour wraps round
    span = int(cell[:, 1].max()) + 2
    cells = (int(cell[:, 0].max()) + 2) * span
    own, at = np.divmod(
        np.unique(piece.astype(np.int64) * cells + cell[:, 0] * span + cell[:, 1]), cells
    )
    order = np.argsort(at, kind="stable")
    at_sorted, own_sorted = at[order], own[order]
    rows, cols = [own], [own]
    for du, dv in ((0, 0), (1, 0), (-1, 0), (0, 1), (0, -1)):
        q = at + du * span + dv
        lo = np.searchsorted(at_sorted, q, "left")
        hi = np.searchsorted(at_sorted, q, "right")
        for k in range(int((hi - lo).max(initial=0))):  # every piece in that cell
            sel = lo + k < hi
            rows.append(own[sel])
            cols.append(own_sorted[lo[sel] + k])
    n_g, merged = _components(rows, cols, n)
    if n_g == 1:
        return [mask]
    piece = merged[piece]
    n = n_g
    sizes = np.bincount(piece, minlength=n)
    big = np.nonzero(sizes >= APART_PIECE_PX)[0]
    if len(big) < 2:
        return [mask]
    rng = np.random.default_rng(0)
    every = [np.nonzero(piece == i)[0] for i in big]
    seen = [  # a sample of each big piece's points, for circles and the tiny pieces
        idx if len(idx) <= APART_POINTS else rng.choice(idx, APART_POINTS, False) for idx in every
    ]
    group = np.arange(len(big))

    def root(i):
        while group[i] != i:
            group[i] = group[group[i]]
            i = group[i]
        return i

    # what stands on the table is an object; a piece that does not (a handle, a spout
    # cut off in front of its body) and a piece inside another's circle seen from above
    # (a cup's inside, cut from its outside at the rim) belong to that one
    height = pts @ np.asarray(plane[0], np.float32) - plane[1]
    while True:
        groups: dict[int, list] = {}
        for i in range(len(big)):
            groups.setdefault(root(i), []).append(i)
        if len(groups) < 2:
            return [mask]
        members = {g: np.concatenate([seen[i] for i in ids]) for g, ids in groups.items()}
        join = _piece_of(members, xy, height, rng)
        if join is None:
            break
        group[join[1]] = join[0]
    # every pixel to its big piece's group; a tiny piece's to the group nearest above
    of_piece = np.full(n, -1)
    of_piece[big] = [root(i) for i in range(len(big))]
    owner = of_piece[piece]
    tiny = owner < 0
    if tiny.any():
        near = np.concatenate(seen)
        labels = np.concatenate([np.full(len(t), root(i)) for i, t in enumerate(seen)])
        owner[tiny] = labels[cKDTree(xy[near]).query(xy[tiny])[1]]
    vs, us = np.nonzero(m)
    parts = []
    for g in np.unique(owner):
        sel = owner == g
        if sel.sum() >= MIN_OBJECT_PX:
            part = np.zeros_like(mask)
            part[vs[sel] + y, us[sel] + x] = True
            parts.append(part)
    return parts if len(parts) >= 2 else [mask]


def _components(rows: list, cols: list, n: int):
    """Connected components of the graph on ``n`` nodes with edges ``rows[i] - cols[i]``
    (lists of index arrays) -> (count, label of each node)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(n, n))
    return connected_components(graph, directed=False)


def _piece_of(members: dict, xy: np.ndarray, height: np.ndarray, rng):
    """(whole, piece): two groups of ``split_apart`` that are one object, or None.
    ``members``: group -> indices of (a sample of) its points in ``xy``, ``height``."""
    from scipy.spatial import cKDTree

    ids = sorted(members, key=lambda g: -len(members[g]))
    for g in ids[::-1]:  # the smallest first: one that does not stand joins the nearest
        if height[members[g]].min() > CIRCLE_FOOT_M:
            tree = cKDTree(xy[members[g]])
            gap = {h: tree.query(xy[members[h]])[0].min() for h in ids if h != g}
            return min(gap, key=gap.get), g
    for g in ids:
        fit = _best_circle(xy, members[g], rng)
        if fit is None:
            continue
        ctr, r, _ = fit
        for h in ids:
            if h != g:
                d = np.linalg.norm(xy[members[h]] - ctr, axis=1)
                if np.mean(d < r + 2 * CIRCLE_TOL_M) >= APART_INSIDE:
                    return g, h
    return None


def split_touching(mask: np.ndarray, depth_mm: np.ndarray, K: Intrinsics, plane) -> list:
    """The objects of one connected region, seen from above: [mask] when it is one.

    Seen from above (the points projected on the table plane), the visible points of a
    cup, bowl, can or teapot lie on circles: its wall, its rim, the inside of its far
    wall. Circles are found one after another by RANSAC (radius ``CIRCLE_R_M``); one
    counts as an object's body when it has ``CIRCLE_MIN_POINTS`` points covering
    ``CIRCLE_MIN_ARC`` of it, at least ``CIRCLE_MIN_SHARE`` of the first circle's, some
    of them near the table, and does not pass into a body already found (then it is a
    part of that one: a lid, a handle's loop). With two bodies or more, every pixel goes
    to the body whose disc it lies deepest in (or nearest outside: handles, spouts).
    """
    n, c = np.asarray(plane[0], float), float(plane[1])
    e1, e2 = _top_view(plane)
    vs, us = np.nonzero(mask)
    p = unproject(np.stack([us, vs], 1), depth_mm[vs, us] / MM_PER_M, K)
    xy = np.stack([p @ e1, p @ e2], 1).astype(np.float32)
    step = max(1, len(xy) // CIRCLE_POINTS)  # the circles from a subsample, every pixel after
    height = p @ n - c
    bodies = _bodies(xy[::step], height[::step], np.random.default_rng(0))
    if not bodies:
        return [mask]
    # signed distance to each body's circle: negative inside its disc
    dist = np.stack([np.linalg.norm(xy - ctr, axis=1) - r for ctr, r, _ in bodies], 1)
    owner = dist.argmin(1)
    # what lies well outside every disc and stands on the table is another object that
    # makes no circle (a box); handles and spouts do not reach down to the table
    rest = np.zeros_like(mask)
    rest[vs, us] = dist.min(1) > REST_M
    rest_labels, n_rest = label4(rest)
    for k in range(1, n_rest + 1):
        sel = rest_labels[vs, us] == k
        if sel.sum() < MIN_OBJECT_PX or height[sel].min() > REST_FOOT_M:
            continue
        spread = np.sqrt(np.linalg.eigvalsh(np.cov(xy[sel].T))[0])  # across its footprint
        if spread >= REST_WIDTH_M:  # a handle's loop seen from above is a line
            owner[sel] = len(bodies) + k
    parts = []
    for j in np.unique(owner):
        m = np.zeros_like(mask)
        m[vs[owner == j], us[owner == j]] = True
        if m.sum() >= MIN_OBJECT_PX:
            parts.append(m)
    return parts if len(parts) >= 2 else [mask]


def _bodies(xy: np.ndarray, height: np.ndarray, rng) -> list:
    """Circles (centre (2,), radius, points) of object bodies among top-view points."""
    out, rims, free = [], [], np.ones(len(xy), bool)
    for _ in range(CIRCLE_TRIES):
        idx = np.nonzero(free)[0]
        if len(idx) < max(CIRCLE_MIN_POINTS, CIRCLE_MIN_SHARE * out[0][2] if out else 0):
            break  # too few points left for another body
        fit = _best_circle(xy, idx, rng)
        if fit is None:
            break
        ctr, r, on = fit
        if not len(on):
            break
        free[on] = False
        free &= np.linalg.norm(xy - ctr, axis=1) > r + CIRCLE_TOL_M  # its disc is taken
        a = np.sort(np.arctan2(xy[on, 1] - ctr[1], xy[on, 0] - ctr[0]))
        arc = 2 * np.pi - np.diff(np.r_[a, a[0] + 2 * np.pi]).max()
        share = len(on) / out[0][2] if out else 1.0
        weak = share < CIRCLE_MIN_SHARE or (share < CIRCLE_FAINT_SHARE and arc < CIRCLE_FAINT_ARC)
        if len(on) < CIRCLE_MIN_POINTS or arc < CIRCLE_MIN_ARC or weak:
            continue
        if height[on].min() > CIRCLE_FOOT_M:  # does not stand on the table: a handle's
            if arc >= CIRCLE_RIM_ARC:  # loop or a lid, or a rim whose body is hidden
                rims.append((ctr, r, len(on)))
            continue
        if any(np.linalg.norm(ctr - c) < r + rc - CIRCLE_OVERLAP_M for c, rc, _ in out):
            continue  # inside a body already found: a part of it
        out.append((ctr, r, len(on)))
    for ctr, r, k in rims:  # the rims that lie in no body's disc are bodies too
        if all(np.linalg.norm(ctr - c) >= r + rc - CIRCLE_OVERLAP_M for c, rc, _ in out):
            out.append((ctr, r, k))
    return out


def _best_circle(xy: np.ndarray, idx: np.ndarray, rng):
    """RANSAC: the circle through 3 of the points ``idx`` that most of them lie on ->
    (centre, radius, indices of the points on it), or None."""
    tri = xy[idx[rng.integers(0, len(idx), (CIRCLE_HYPOTHESES, 3))]]  # (H, 3, 2)
    a, b, cc = tri[:, 0], tri[:, 1], tri[:, 2]
    d = 2 * (
        a[:, 0] * (b[:, 1] - cc[:, 1])
        + b[:, 0] * (cc[:, 1] - a[:, 1])
        + cc[:, 0] * (a[:, 1] - b[:, 1])
    )
    ok = np.abs(d) > 1e-12
    sa, sb, sc = (np.sum(v * v, 1) for v in (a, b, cc))
    with np.errstate(divide="ignore", invalid="ignore"):
        ux = (sa * (b[:, 1] - cc[:, 1]) + sb * (cc[:, 1] - a[:, 1]) + sc * (a[:, 1] - b[:, 1])) / d
        uy = (sa * (cc[:, 0] - b[:, 0]) + sb * (a[:, 0] - cc[:, 0]) + sc * (b[:, 0] - a[:, 0])) / d
    ctr = np.stack([ux, uy], 1)
    r = np.linalg.norm(a - ctr, axis=1)
    ok &= (r >= CIRCLE_R_M[0]) & (r <= CIRCLE_R_M[1])
    if not ok.any():
        return None
    ctr, r = ctr[ok].astype(np.float32), r[ok].astype(np.float32)
    sub = xy[idx[rng.choice(len(idx), min(CIRCLE_SAMPLE, len(idx)), replace=False)]]
    # on a circle: (r - tol)^2 < squared distance to its centre < (r + tol)^2
    d2 = np.square(sub[None, :, 0] - ctr[:, None, 0]) + np.square(sub[None, :, 1] - ctr[:, None, 1])
    lo, hi = np.square(r - CIRCLE_TOL_M)[:, None], np.square(r + CIRCLE_TOL_M)[:, None]
    k = int(np.argmax(np.count_nonzero((d2 > lo) & (d2 < hi), axis=1)))
    on = idx[np.abs(np.linalg.norm(xy[idx] - ctr[k], axis=1) - r[k]) < CIRCLE_TOL_M]
    return ctr[k], float(r[k]), on
