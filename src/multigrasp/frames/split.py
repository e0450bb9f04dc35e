"""Splitting one region into the objects it holds: where they stand apart (depth jumps,
seen from above) and where they touch (the circles their bodies make seen from above)."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from multigrasp.camera import Intrinsics, unproject
from multigrasp.conventions import MM_PER_M
from multigrasp.frames.masks import MIN_OBJECT_PX, label4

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


def _top_view(plane):
    """Two unit axes (e1, e2) of the table plane."""
    n = np.asarray(plane[0], float)
    e1 = np.cross(n, [1.0, 0.0, 0.0])
    if np.linalg.norm(e1) < 0.1:
        e1 = np.cross(n, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(n, e1)


def split_region(mask: np.ndarray, depth_mm: np.ndarray, K: Intrinsics, plane) -> list:
    """The objects of one region by geometry: cut where they stand apart
    (``split_apart``), then each piece where objects touch (``split_touching``)."""
    return [
        t
        for a in split_apart(mask, depth_mm, K, plane)
        for t in split_touching(a, depth_mm, K, plane)
    ]


def split_apart(mask: np.ndarray, depth_mm: np.ndarray, K: Intrinsics, plane) -> list:
    """The objects of one connected region that stand apart on the table: [mask] when
    it is one. The region is cut where neighbouring pixels jump in depth
    (``APART_JUMP_PX``), and the pieces are joined again where they come within about
    1 cm of each other seen from above (cells of ``APART_CELL_M``), where one does not
    stand on the table or lies in the circle of another (``_piece_of``); the groups
    with ``MIN_OBJECT_PX`` pixels are the objects."""

    x, y, w, h = cv2.boundingRect(mask.view(np.uint8))
    m = mask[y : y + h, x : x + w]
    z = depth_mm[y : y + h, x : x + w].astype(np.float32) / MM_PER_M
    px = ((np.arange(x, x + w) - K.cx) / K.fx).astype(np.float32)
    py = ((np.arange(y, y + h) - K.cy) / K.fy).astype(np.float32)
    P = np.stack([z * px[None, :], z * py[:, None], z], -1)
    n, piece = _depth_pieces(m, P, np.maximum(APART_JUMP_MIN_M, APART_JUMP_PX * z / K.fx))
    if n == 1:
        return [mask]
    e1, e2 = _top_view(plane)
    pts = P[m]
    xy = np.stack([pts @ e1, pts @ e2], 1)
    n, merged = _join_by_cells(piece, xy, n)
    if n == 1:
        return [mask]
    height = pts @ np.asarray(plane[0], np.float32) - plane[1]
    owner = _owners(merged[piece], n, xy, height)
    if owner is None:
        return [mask]
    vs, us = np.nonzero(m)
    parts = []
    for g in np.unique(owner):
        sel = owner == g
        if sel.sum() >= MIN_OBJECT_PX:
            part = np.zeros_like(mask)
            part[vs[sel] + y, us[sel] + x] = True
            parts.append(part)
    return parts if len(parts) >= 2 else [mask]


def _depth_pieces(m: np.ndarray, P: np.ndarray, tol: np.ndarray):
    """-> (n, piece of each pixel of ``m``): the pieces of ``m`` whose neighbouring
    pixels' points ``P`` lie closer than ``tol``."""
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
    return _components(rows, cols, int(m.sum()))


def _join_by_cells(piece: np.ndarray, xy: np.ndarray, n: int):
    """-> (groups, group of each piece): pieces whose points seen from above (``xy``)
    share a cell of APART_CELL_M, or lie in cells side by side (so within 2.2 cells),
    are one: the sensor's noise at edges makes hundreds of tiny pieces, which bridge
    the rim of a cup between inside and outside."""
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
    return _components(rows, cols, n)


def _owners(piece: np.ndarray, n: int, xy: np.ndarray, height: np.ndarray):
    """The object each pixel belongs to, or None when the pieces make one object.

    What stands on the table is an object; a piece that does not (a handle, a spout cut
    off in front of its body) and a piece inside another's circle seen from above (a
    cup's inside, cut from its outside at the rim) belong to that one (``_piece_of``).
    A tiny piece's pixels go to the group nearest above."""
    sizes = np.bincount(piece, minlength=n)
    big = np.nonzero(sizes >= APART_PIECE_PX)[0]
    if len(big) < 2:
        return None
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

    while True:
        groups: dict[int, list] = {}
        for i in range(len(big)):
            groups.setdefault(root(i), []).append(i)
        if len(groups) < 2:
            return None
        members = {g: np.concatenate([seen[i] for i in ids]) for g, ids in groups.items()}
        join = _piece_of(members, xy, height, rng)
        if join is None:
            break
        group[join[1]] = join[0]
    of_piece = np.full(n, -1)
    of_piece[big] = [root(i) for i in range(len(big))]
    owner = of_piece[piece]
    tiny = owner < 0
    if tiny.any():
        near = np.concatenate(seen)
        labels = np.concatenate([np.full(len(t), root(i)) for i, t in enumerate(seen)])
        owner[tiny] = labels[cKDTree(xy[near]).query(xy[tiny])[1]]
    return owner


def _components(rows: list, cols: list, n: int):
    """Connected components of the graph on ``n`` nodes with edges ``rows[i] - cols[i]``
    (lists of index arrays) -> (count, label of each node)."""

    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(n, n))
    return connected_components(graph, directed=False)


def _piece_of(members: dict, xy: np.ndarray, height: np.ndarray, rng):
    """(whole, piece): two groups of ``split_apart`` that are one object, or None.
    ``members``: group -> indices of (a sample of) its points in ``xy``, ``height``."""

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
