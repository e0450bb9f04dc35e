"""Solid primitives that carry both a triangle mesh (for ray casting) and an exact
signed distance (for hand collision), in metres, object frame (z up).

Negative distance = inside. The union of parts is the min of their distances.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.ndimage import map_coordinates

if TYPE_CHECKING:
    import trimesh


def _segment_distance_2d(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of points (M, 2) to segments a->b (E, 2): (M, E)."""
    ab = b - a
    ap = p[:, None, :] - a[None]
    t = np.clip((ap * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-18), 0.0, 1.0)
    d = ap - t[..., None] * ab
    return np.sqrt((d * d).sum(-1))


def polygon_sdf(points: np.ndarray, poly: np.ndarray, surface: np.ndarray | None = None):
    """Signed distance of 2-D points (M, 2) to a closed polygon (N, 2).

    ``surface`` (N,) bool marks which edges (i -> i+1) are real surface; the others
    count for inside/outside but not for distance (the axis of a solid of revolution).
    """
    a = poly
    b = np.roll(poly, -1, axis=0)
    if surface is None:
        surface = np.ones(len(poly), dtype=bool)
    d = _segment_distance_2d(points, a[surface], b[surface]).min(axis=1)
    # even-odd crossing test along +x
    px, py = points[:, 0:1], points[:, 1:2]
    ay, by, ax, bx = a[None, :, 1], b[None, :, 1], a[None, :, 0], b[None, :, 0]
    straddle = (ay > py) != (by > py)
    xcross = ax + (py - ay) * (bx - ax) / np.where(by == ay, 1e-18, by - ay)
    inside = (straddle & (px < xcross)).sum(axis=1) % 2 == 1
    return np.where(inside, -d, d)


@dataclass
class Revolved:
    """Solid of revolution about the z axis from a closed (r, z) profile.

    The profile starts and ends on the axis (r = 0); the axis edge is not surface.
    The signed distance is the profile's 2-D distance, tabulated once on a
    GRID_STEP grid around the profile and read bilinearly (exact beyond the grid).
    """

    profile: np.ndarray  # (N, 2) metres, (r, z)
    sections: int = 48
    # the wall of the hollow body this solid stands for (a closed teapot, a can's body),
    # 0: as solid as drawn. The camera and the hand see only the outside; the physics
    # counts the mass of this wall alone
    shell: float = 0.0
    _grid: tuple | None = field(default=None, repr=False)

    GRID_STEP = 0.001  # metres; bilinear error of the distance stays below ~0.2 mm
    GRID_MARGIN = 0.1  # metres around the profile covered by the table

    def mesh(self) -> trimesh.Trimesh:
        import trimesh  # noqa: PLC0415 (0.75 s to import: the type tables and --help need no mesh)

        m = trimesh.creation.revolve(self.profile, sections=self.sections)
        if m.volume < 0:
            m.invert()
        return m

    def exact_sdf_2d(self, q: np.ndarray) -> np.ndarray:
        poly = self.profile
        nxt = np.roll(poly, -1, axis=0)
        surface = ~((np.abs(poly[:, 0]) < 1e-12) & (np.abs(nxt[:, 0]) < 1e-12))
        return polygon_sdf(q, poly, surface)

    def _table(self):
        if self._grid is None:
            lo = np.array([0.0, self.profile[:, 1].min() - self.GRID_MARGIN])
            hi = self.profile.max(axis=0) + self.GRID_MARGIN
            n = np.ceil((hi - lo) / self.GRID_STEP).astype(int) + 1
            rr, zz = np.meshgrid(
                *(lo[i] + self.GRID_STEP * np.arange(n[i]) for i in range(2)), indexing="ij"
            )
            q = np.stack([rr.ravel(), zz.ravel()], 1)
            vals = np.concatenate([self.exact_sdf_2d(c) for c in np.array_split(q, 64)])
            self._grid = (lo, n, vals.reshape(n))
        return self._grid

    def sdf(self, p: np.ndarray) -> np.ndarray:
        q = np.stack([np.hypot(p[:, 0], p[:, 1]), p[:, 2]], axis=-1)
        lo, n, table = self._table()
        idx = (q - lo) / self.GRID_STEP
        inside = np.all((idx >= 0) & (idx <= n - 1), axis=1)
        out = np.empty(len(q))
        out[inside] = map_coordinates(table, idx[inside].T, order=1, mode="nearest")
        if not inside.all():
            out[~inside] = self.exact_sdf_2d(q[~inside])
        return out


def _frames(path: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parallel-transport normal/binormal frames along a polyline (N, 3)."""
    t = np.gradient(path, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    ref = np.array([0.0, 0.0, 1.0]) if abs(t[0, 2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    n = np.cross(t[0], ref)
    n /= np.linalg.norm(n)
    ns = [n]
    for i in range(1, len(path)):
        n = n - t[i] * (n @ t[i])
        n /= np.linalg.norm(n)
        ns.append(n)
    ns = np.array(ns)
    return ns, np.cross(t, ns)


@dataclass
class Tube:
    """A solid tube of (possibly varying) circular section swept along a polyline.

    Distance: the union of tapered segment capsules (exact for constant radius).
    """

    path: np.ndarray  # (N, 3) metres
    radius: np.ndarray  # (N,) metres
    sides: int = 16

    def __post_init__(self):
        self.path = np.asarray(self.path, dtype=np.float64)
        self.radius = np.broadcast_to(np.asarray(self.radius, dtype=np.float64), len(self.path))

    def mesh(self) -> trimesh.Trimesh:
        import trimesh  # noqa: PLC0415 (0.75 s to import: the type tables and --help need no mesh)

        n, b = _frames(self.path)
        ang = np.linspace(0, 2 * np.pi, self.sides, endpoint=False)
        ring = np.cos(ang)[None, :, None] * n[:, None] + np.sin(ang)[None, :, None] * b[:, None]
        verts = self.path[:, None] + self.radius[:, None, None] * ring  # (N, S, 3)
        N, S = len(self.path), self.sides
        idx = np.arange(N * S).reshape(N, S)
        a, bb = idx[:-1], np.roll(idx[:-1], -1, axis=1)
        c, d = idx[1:], np.roll(idx[1:], -1, axis=1)
        faces = np.concatenate([np.stack([a, bb, d], -1), np.stack([a, d, c], -1)]).reshape(-1, 3)
        verts = verts.reshape(-1, 3)
        c0, c1 = len(verts), len(verts) + 1
        verts = np.vstack([verts, self.path[0], self.path[-1]])
        cap0 = np.stack([np.full(S, c0), np.roll(idx[0], -1), idx[0]], -1)
        cap1 = np.stack([np.full(S, c1), idx[-1], np.roll(idx[-1], -1)], -1)
        m = trimesh.Trimesh(verts, np.vstack([faces, cap0, cap1]), process=True)
        if m.volume < 0:
            m.invert()
        return m

    def sdf(self, p: np.ndarray, cutoff: np.ndarray | None = None) -> np.ndarray:
        """Signed distance; points whose bounding-box distance is at least ``cutoff``
        get that lower bound instead of the exact value (enough for a union's min)."""
        if cutoff is None:
            return self._sdf(p)
        blo = self.path.min(0) - self.radius.max()
        bhi = self.path.max(0) + self.radius.max()
        out = np.linalg.norm(np.maximum(np.maximum(blo - p, p - bhi), 0.0), axis=1)
        near = out < cutoff
        out[near] = self._sdf(p[near])
        return out

    def _sdf(self, p: np.ndarray) -> np.ndarray:
        a, b = self.path[:-1], self.path[1:]
        ra, rb = self.radius[:-1], self.radius[1:]
        ab = b - a
        ap = p[:, None, :] - a[None]
        t = np.clip(np.einsum("mek,ek->me", ap, ab) / np.einsum("ek,ek->e", ab, ab), 0.0, 1.0)
        r = ap - t[..., None] * ab
        d = np.sqrt(np.einsum("mek,mek->me", r, r)) - (ra + t * (rb - ra))
        return d.min(axis=1)


def box_sdf(p: np.ndarray, centre, half) -> np.ndarray:
    """Signed distance of points (N, D) to an axis-aligned box of any dimension D."""
    q = np.abs(p - centre) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


@dataclass
class OpenBox:
    """A rectangular container: outer box minus an inner box open at the top."""

    half_x: float
    half_y: float
    height: float
    wall: float
    bottom: float

    def _boxes(self):
        outer_c = np.array([0, 0, self.height / 2])
        outer_h = np.array([self.half_x, self.half_y, self.height / 2])
        inner_h = np.array([self.half_x - self.wall, self.half_y - self.wall, self.height])
        inner_c = np.array([0, 0, self.bottom + self.height])
        return outer_c, outer_h, inner_c, inner_h

    def mesh(self) -> trimesh.Trimesh:
        import trimesh  # noqa: PLC0415 (0.75 s to import: the type tables and --help need no mesh)

        oc, oh, ic, ih = self._boxes()
        outer = trimesh.creation.box(2 * oh, trimesh.transformations.translation_matrix(oc))
        inner = trimesh.creation.box(2 * ih, trimesh.transformations.translation_matrix(ic))
        return outer.difference(inner, engine="manifold")

    def sdf(self, p: np.ndarray) -> np.ndarray:
        oc, oh, ic, ih = self._boxes()
        return np.maximum(box_sdf(p, oc, oh), -box_sdf(p, ic, ih))


@dataclass
class Slab:
    """A solid box, axis-aligned (a flat tab handle)."""

    centre: np.ndarray
    half: np.ndarray  # half extents along x, y, z

    def mesh(self) -> trimesh.Trimesh:
        import trimesh  # noqa: PLC0415 (0.75 s to import: the type tables and --help need no mesh)

        tf = trimesh.transformations.translation_matrix(self.centre)
        return trimesh.creation.box(2 * np.asarray(self.half), tf)

    def sdf(self, p: np.ndarray) -> np.ndarray:
        return box_sdf(p, np.asarray(self.centre), np.asarray(self.half))


Shape = Revolved | Tube | OpenBox | Slab


def union_sdf(shapes: list[Shape], p: np.ndarray) -> np.ndarray:
    """Signed distance of points (M, 3) to the union of shapes."""
    p = np.asarray(p, dtype=np.float64).reshape(-1, 3)
    d = np.full(len(p), np.inf)
    for s in sorted(shapes, key=lambda s: isinstance(s, Tube)):  # tubes last: they can cull
        d = np.minimum(d, s.sdf(p, d) if isinstance(s, Tube) else s.sdf(p))
    return d


def union_mesh(shapes: list[Shape]) -> trimesh.Trimesh:
    """All parts in one mesh (overlapping solids; the first ray hit is still right)."""
    import trimesh  # noqa: PLC0415 (0.75 s to import: the type tables and --help need no mesh)

    return trimesh.util.concatenate([s.mesh() for s in shapes])


# ------------------------------------------------- (r, z) profiles of vessels


def vessel_profile(
    r_bot: float,
    r_top: float,
    height: float,
    wall: float,
    bottom: float,
    bulge: float = 0.0,
    n: int = 10,
) -> np.ndarray:
    """Open-top hollow vessel: outer wall up, rim, inner wall down to the inner bottom."""
    z = np.linspace(0.0, height, n)
    r = r_bot + (r_top - r_bot) * z / height + bulge * np.sin(np.pi * z / height)
    zi = np.linspace(height, bottom, n)
    ri = r_bot + (r_top - r_bot) * zi / height + bulge * np.sin(np.pi * zi / height) - wall
    outer = np.stack([r, z], 1)
    inner = np.stack([ri, zi], 1)
    return np.vstack([[0.0, 0.0], outer, inner, [0.0, bottom]])


def closed_profile(r_bot: float, r_max: float, height: float, dome: float, n: int = 14):
    """Closed body (teapot): a bulged wall up to a shoulder, then a lid dome to the axis."""
    z = np.linspace(0.0, height, n)
    r = r_bot + (r_max - r_bot) * np.sin(np.pi * z / height * 0.75) ** 0.8
    t = np.linspace(0.0, np.pi / 2, 7)[1:]
    dome_r = r[-1] * np.cos(t)
    dome_z = height + dome * np.sin(t)
    return np.vstack([[0.0, 0.0], np.stack([r, z], 1), np.stack([dome_r, dome_z], 1)])


def radius_at(profile: np.ndarray, z: float) -> float:
    """Outer radius of a vessel profile at height z (first monotone half of the profile)."""
    top = int(np.argmax(profile[:, 1]))
    zs, rs = profile[1 : top + 1, 1], profile[1 : top + 1, 0]
    return float(np.interp(z, zs, rs))
