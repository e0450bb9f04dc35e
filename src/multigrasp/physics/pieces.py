"""Object parts cut into the convex pieces MuJoCo collides: a solid of revolution as
horizontal slabs of its (r, z) profile, each swept over an azimuth sector (the convex
hull of the piece's corners); its footprint, its cavity, and the pieces as mesh files."""

from __future__ import annotations

import hashlib
import itertools

import numpy as np

OVERLAP_M = 0.004  # pieces overlap by this (more than a squeezed finger sinks in)
# slabs of a profile are merged while their faces stay this near the profile: a straight
# wall is one slab, not one per vertex height of its outer and inner lines (a palm on
# such a wall touched 30 pieces, and the contacts cost most of the step)
SLAB_TOL_M = 0.0005


def _line_r(edge: np.ndarray, z: float) -> float:
    """r at height z on the line through a profile edge ((r, z), (r, z))."""
    (r0, z0), (r1, z1) = edge
    return float(r0 + (z - z0) * (r1 - r0) / (z1 - z0))


def _crossing(edges: np.ndarray, z: float) -> list[np.ndarray]:
    """The non-horizontal edges that cross height z, ordered by r there."""
    out = [e for e in edges if min(e[0, 1], e[1, 1]) < z < max(e[0, 1], e[1, 1])]
    return sorted(out, key=lambda e: _line_r(e, z))


def _intervals(edges: np.ndarray, z: float) -> list[tuple[float, float]]:
    """The solid's r-intervals at height z (the axis closes an odd crossing)."""
    rs = [_line_r(e, z) for e in _crossing(edges, z)]
    if len(rs) % 2:
        rs = [0.0, *rs]
    return list(zip(rs[0::2], rs[1::2]))


def _inside(intervals, a: float, b: float, tol: float = 5e-4) -> bool:
    return any(lo - tol <= a and b <= hi + tol for lo, hi in intervals)


def _slabs(profile: np.ndarray, tol: float):
    """The profile's non-horizontal edges, and the profile cut at its vertices' heights
    into slabs, consecutive slabs merged while every r-interval stays within ``tol`` of
    a straight line between the merged slab's ends (the pieces' faces are those lines):
    a list of (z0, z1, below, above), ``below`` the (inner, outer) edges of the first
    slab (inner None: the axis), ``above`` those of the last (the intervals between
    are their lines' interpolation)."""
    zs = np.unique(np.round(profile[:, 1], 7))
    edges = np.stack([profile, np.roll(profile, -1, axis=0)], 1)
    edges = edges[np.abs(edges[:, 0, 1] - edges[:, 1, 1]) > 1e-9]
    slabs = []
    for z0, z1 in itertools.pairwise(zs):
        cross = _crossing(edges, 0.5 * (z0 + z1))
        pairs = list(zip(cross[0::2], cross[1::2]))
        if len(cross) % 2:
            pairs = [(None, cross[0]), *zip(cross[1::2], cross[2::2])]
        slabs.append((z0, z1, pairs))

    def ends(pairs, z):
        return np.array([(_r(inner, z), _line_r(outer, z)) for inner, outer in pairs])

    def straight(j, k):  # slabs j..k as one: every interval near the line between ends
        if any(len(slabs[m][2]) != len(slabs[j][2]) for m in range(j, k + 1)):
            return False
        za, zb = slabs[j][0], slabs[k][1]
        a, b = ends(slabs[j][2], za), ends(slabs[k][2], zb)
        for z, _, pairs in slabs[j + 1 : k + 1]:
            line = a + (z - za) / (zb - za) * (b - a)
            if np.abs(ends(pairs, z) - line).max() > tol:
                return False
        return True

    merged, j = [], 0
    while j < len(slabs):
        k = j
        while k + 1 < len(slabs) and straight(j, k + 1):
            k += 1
        merged.append((slabs[j][0], slabs[k][1], slabs[j][2], slabs[k][2]))
        j = k + 1
    return edges, merged


def _r(inner, z: float) -> float:
    return 0.0 if inner is None else max(_line_r(inner, z), 0.0)


def revolved_pieces(
    profile: np.ndarray, sectors: int, overlap: float = OVERLAP_M, tol: float = SLAB_TOL_M
):
    """Convex pieces (corner points, (k, 3)) of a solid of revolution: the profile cut
    into slabs (``_slabs``), each slab's r-intervals swept over a sector.

    Neighbouring pieces overlap by ``overlap`` where the solid continues (never out of
    it): a finger pressing into the wall near a seam would otherwise find the seam's
    internal face nearer than the wall's and be pushed along it."""
    pieces = []
    edges, slabs = _slabs(profile, tol)
    zmin, zmax = slabs[0][0], slabs[-1][1]
    for z0, z1, below, above in slabs:
        for (in0, out0), (in1, out1) in zip(below, above):

            def interval(z, in0=in0, out0=out0, in1=in1, out1=out1, z0=z0, z1=z1):
                if z <= z0 or z >= z1:  # beyond the slab: its end edges' lines
                    inner, outer = (in0, out0) if z <= z0 else (in1, out1)
                    return _r(inner, z), _line_r(outer, z)
                f = (z - z0) / (z1 - z0)
                a = (1 - f) * _r(in0, z0) + f * _r(in1, z1)
                return a, (1 - f) * _line_r(out0, z0) + f * _line_r(out1, z1)

            lo, hi = z0 - overlap, z1 + overlap
            if lo < zmin or not _inside(_intervals(edges, lo), *interval(lo)):
                lo = z0
            if hi > zmax or not _inside(_intervals(edges, hi), *interval(hi)):
                hi = z1
            (a0, b0), (a1, b1) = interval(lo), interval(hi)
            pad = overlap / max(b0, b1, 0.01)  # radians, each side
            ang = np.linspace(0.0, 2 * np.pi, sectors + 1)
            for t0, t1 in zip(ang[:-1] - pad, ang[1:] + pad):
                # the outer arc sampled (a convex hull follows it); the inner corners
                # pushed out so that their chord only touches the inner surface
                grow = 1.0 / np.cos(0.5 * (t1 - t0))
                pts = [
                    (r * np.cos(t), r * np.sin(t), z)
                    for t in np.linspace(t0, t1, 4)
                    for r, z in ((b0, lo), (b1, hi))
                ] + [
                    (r * grow * np.cos(t), r * grow * np.sin(t), z)
                    for t in (t0, t1)
                    for r, z in ((a0, lo), (a1, hi))
                ]
                pieces.append(np.unique(np.round(np.array(pts), 9), axis=0))
    return pieces


def msh(points: np.ndarray) -> tuple[str, bytes]:
    """A convex piece as MuJoCo's binary mesh file (vertices only; MuJoCo takes their
    hull): its name, from its content, and its bytes. Meshes given as files are kept
    in MuJoCo's asset cache, so the next scene of the same object compiles ~3x faster
    (inline vertices are processed again every time)."""
    pts = np.ascontiguousarray(points, np.float32)
    data = np.array([len(pts), 0, 0, 0], np.int32).tobytes() + pts.tobytes()
    return hashlib.sha1(data).hexdigest() + ".msh", data


def foot(obj, height: float = 0.002) -> np.ndarray:
    """Corner points of the object's footprint: its mesh below ``height``, as a slab.
    The object stands on the table by this one convex geom; its parts touch only the
    hand (hundreds of pieces resting on the table would cost most of the step)."""
    v = obj.mesh.vertices
    base = v[v[:, 2] < height][:, :2]
    if len(base) < 3:
        base = v[v[:, 2] < v[:, 2].min() + height][:, :2]
    return np.vstack([np.c_[base, np.zeros(len(base))], np.c_[base, np.full(len(base), height)]])


def cavity(profile: np.ndarray, wall: float) -> np.ndarray | None:
    """The hollow inside a solid of revolution drawn closed, with a ``wall`` thick shell:
    its (r, z) section eroded by the wall (mirrored about the axis first, which is no
    surface), as a profile from axis to axis; None where nothing is left."""
    from shapely.geometry import Polygon, box

    half = np.array(profile, dtype=np.float64)
    half[[0, -1], 0] = 0.0  # the profile runs from the axis to the axis
    full = Polygon(np.vstack([half, half[::-1] * [-1.0, 1.0]])).buffer(0)
    inner = full.buffer(-wall, join_style="mitre").intersection(box(0.0, -1.0, 1.0, 1.0))
    polys = getattr(inner, "geoms", [inner])
    inner = max(polys, key=lambda g: g.area, default=None)
    if inner is None or inner.is_empty or inner.area < wall**2:
        return None
    return axis_profile(inner)


def axis_profile(section) -> np.ndarray | None:
    """A shapely polygon that rests on the axis (r = 0) as a profile from the axis to
    the axis: its ring started after the edge that runs along the axis (None if no
    edge does)."""
    ring = np.asarray(section.exterior.coords)[:-1]
    on_axis = np.abs(ring[:, 0]) < 1e-9
    k = next((i for i in range(len(ring)) if on_axis[i] and on_axis[i - 1]), None)
    return None if k is None else np.roll(ring, -k, axis=0)
