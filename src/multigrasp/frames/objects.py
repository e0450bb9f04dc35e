"""Finding the objects of a frame: what stands on the support, region by region, each
whole with its thin parts, split where several objects make one region."""

from __future__ import annotations

import cv2
import numpy as np

from multigrasp.camera import Intrinsics, mask_box
from multigrasp.frames.depth import FrameError
from multigrasp.frames.masks import MIN_OBJECT_PX, dilated, holes, opened, region_stats
from multigrasp.frames.split import split_region
from multigrasp.frames.support import fit_table, height_map, standing_mask

MAX_HOLE_HEIGHT_M = 0.03  # enclosed "table" patches up to this height join the object
FLAT_M = 0.045  # a region this low is split by geometry, not by the segmenter (measured on
# the labelled real frames: the utensils whole; the clutter benchmark the same)
WINDOW_MARGIN_PX = 16  # how far past its cleaned core an object's thin parts first are sought
WINDOW_EDGE_PX = 6  # the morphology reaches 4 px: a region this far inside a window is exact
# A part seen apart from its body across the sensor's holes (a handle beyond the shadow
# its body casts): a region this small beside a larger one, this near it in the image,
# the pixels between them nearly all invalid, its facing edge this near the body's in
# depth, is the larger one's (measured on the labelled real frames: a mug's handle is
# 5 % of its body, 8.6 px, 100 % and 30 mm from it; the other pairs across holes, in
# totes, are 18-26 % of their neighbour or 297 mm behind it)
PART_SHARE = 0.15
PART_GAP_PX = 12
PART_HOLES = 0.9
PART_DEPTH_MM = 40.0


def objects_mask(valid: np.ndarray, along: np.ndarray | None, c: float) -> np.ndarray:
    """The pixels of objects on the table: standing, and the floors they enclose."""
    above = standing_mask(valid, along, c)
    if along is None:
        return above
    # the floor inside a bowl or cup lies within the table's tolerance: a patch of
    # "table" that objects enclose in the image is theirs (else it cuts their rim);
    # enclosed once the sensor's few invalid pixels along the rim are bridged
    above |= valid & holes(dilated(above)) & (along < c + MAX_HOLE_HEIGHT_M)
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
    (``frames.segmenter.Segmenter``), where it sees the objects.
    """
    h, w = depth_mm.shape
    if isinstance(plane, str):
        plane = fit_table(depth_mm, K) if K is not None else None
    along = None if plane is None else height_map(depth_mm, K, plane)
    c = None if plane is None else plane[1]
    valid = depth_mm > 0
    if box is not None:
        u0, v0, u1, v1 = (round(x) for x in box)
        if not (0 <= u0 < u1 <= w and 0 <= v0 < v1 <= h):
            raise FrameError(f"box {box} is not inside the {w}x{h} frame")
        inside = np.zeros_like(valid)
        inside[v0:v1, u0:u1] = True
        region = objects_mask(valid, along, c) & inside
        if plane is None and region.sum() < MIN_OBJECT_PX:
            region = valid & inside  # no table found: the box is the object
        if region.sum() < MIN_OBJECT_PX:
            return []  # only table in the box: nothing to grasp there
        return [region]
    core = opened(standing_mask(valid, along, c))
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
    for m in join_parts(found, depth_mm[win]):
        full = np.zeros_like(valid)
        full[win] = m
        regions.append(full)
    if split and along is not None and segmenter is not None:
        cut = segmenter.split(depth_mm, K, plane, regions, MIN_OBJECT_PX, along, core)
        regions = flat_by_geometry(regions, cut, depth_mm, K, plane, along)
    elif split and along is not None:
        regions = [t for r in regions for t in split_region(r, depth_mm, K, plane)]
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


def join_parts(regions: list, depth_mm: np.ndarray) -> list:
    """``regions`` with each part seen apart from its body across holes joined to it
    (``PART_SHARE``, ``PART_GAP_PX``, ``PART_HOLES``, ``PART_DEPTH_MM``)."""
    if len(regions) < 2:
        return regions
    areas = [int(r.sum()) for r in regions]
    boxes = np.array([mask_box(r) for r in regions])
    order = sorted(range(len(regions)), key=lambda i: -areas[i])
    owner = list(range(len(regions)))
    h, w = depth_mm.shape
    r = PART_GAP_PX + 2
    for small in reversed(order):
        u0, v0, u1, v1 = boxes[small]
        near = [
            big
            for big in order
            if areas[big] * PART_SHARE >= areas[small]
            and boxes[big][0] < u1 + r
            and boxes[big][2] > u0 - r
            and boxes[big][1] < v1 + r
            and boxes[big][3] > v0 - r
        ]
        if not near:
            continue
        win = np.s_[max(0, v0 - r) : min(h, v1 + r), max(0, u0 - r) : min(w, u1 + r)]
        part, d = regions[small][win], depth_mm[win]
        to_part = cv2.distanceTransform((~part).view(np.uint8), cv2.DIST_L2, 5)
        for big in near:
            body = regions[big][win]
            gap = float(to_part[body].min()) if body.any() else np.inf
            if gap > PART_GAP_PX:
                continue
            to_body = cv2.distanceTransform((~body).view(np.uint8), cv2.DIST_L2, 5)
            between = (to_part + to_body <= gap + 2) & ~part & ~body  # near-shortest paths
            z_part = d[part & (to_body <= gap + 3) & (d > 0)]
            z_body = d[body & (to_part <= gap + 3) & (d > 0)]
            if not between.any() or not len(z_part) or not len(z_body):
                continue
            if (d[between] <= 0).mean() >= PART_HOLES and (
                abs(float(np.median(z_part)) - float(np.median(z_body))) <= PART_DEPTH_MM
            ):
                owner[small] = big
                break
    joined: dict[int, np.ndarray] = {}
    for i in order:  # largest first: a part's owner is larger, so it is there already
        root = i
        while owner[root] != root:
            root = owner[root]
        joined[root] = regions[i] if root not in joined else joined[root] | regions[i]
    return [joined[i] for i in range(len(regions)) if i in joined]


def flat_by_geometry(regions: list, cut: list, depth_mm, K: Intrinsics, plane, along) -> list:
    """The segmenter's pieces ``cut`` of ``regions``, except that a region no higher than
    ``FLAT_M`` (the 95th percentile of its heights above the support) which the
    segmenter cut into several pieces is split by geometry instead: the segmenter learnt
    upright vessels, and it cuts flat things lying on the table (utensils) apart."""
    out, used = [], np.zeros(len(cut), bool)
    for r in regions:
        if np.percentile(along[r], 95) - plane[1] >= FLAT_M:
            continue  # most regions: the segmenter's cut stands, nothing to match
        u0, v0, u1, v1 = mask_box(r)  # a piece of r lies inside r's box
        box = np.s_[v0:v1, u0:u1]
        mine = [i for i, p in enumerate(cut) if not used[i] and (p[box] & r[box]).any()]
        if len(mine) > 1:
            used[mine] = True
            out += split_region(r, depth_mm, K, plane)
    return out + [p for i, p in enumerate(cut) if not used[i]]


def _objects_in(valid: np.ndarray, along: np.ndarray | None, c: float | None, inner):
    """The objects of one window of the frame -> (their masks, exact): exact when none
    comes within ``WINDOW_EDGE_PX`` of the window's ``inner`` edges (left, top,
    right, bottom: True where the window's edge is not the frame's)."""
    above = objects_mask(valid, along, c)
    # find objects on a cleaned mask (noise and thin table edges removed) ...
    n, labels, stats, _ = region_stats(opened(above))
    if n == 0:
        return [], True
    # ... then each object whole from the uncleaned mask (its thin parts, handles and
    # spouts, and the pieces the cleaning cut apart: a rim seen edge-on), bridging the
    # few invalid pixels that sensors leave along depth edges. A cleaned region is
    # connected and inside the dilated mask, so it lies in one of its regions.
    nf, full, full_stats, _ = region_stats(dilated(above))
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
