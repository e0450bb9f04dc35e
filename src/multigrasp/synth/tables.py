"""Mixed tables: what real tables hold besides upright vessels, for the segmenter.

``clutter_table`` (``synth.scene``) stands 2-6 vessels upright beside each other. Real
frames also show vessels lying on their side, flat utensils (pens, spoons, scissors),
boxes and bottles that a mug leans against, and things standing on other things (a can
on an upturned bowl, a cup on a book). ``mixed_table`` draws such a table: every item
is a mesh in the world frame, and each new one is slid toward one already placed until
their footprints are ``gap`` apart (touching at ``TOUCH_M``), so every item is an
instance of its own that may touch others.
"""

from __future__ import annotations

import functools

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, cKDTree

from multigrasp.synth.catalogue import make_object

TOUCH_M = 0.002  # between touching footprints
GAP_M = (0.01, 0.06)  # between the footprints of items that do not touch
TOUCH_SHARE = 0.5
ITEMS = (2, 7)  # items a table, both ends included
CELL_M = 0.002  # spacing of the cells that stand for a footprint
SLIDE_TRIES = 8
# what each new item is, with its chance: an upright vessel, a vessel lying on its
# side, a flat utensil, a box or bottle, a vessel standing on a box or an upturned bowl
KINDS = {"upright": 0.35, "lying": 0.2, "flat": 0.15, "box": 0.15, "stacked": 0.15}
VIEW_DISTANCE_M = (0.6, 1.4)
VIEW_ELEVATION_DEG = (30.0, 85.0)  # up to nearly top-down, as over a tote


def on_table(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """``mesh`` moved so its lowest point touches z = 0, its footprint centred on 0."""
    lo, hi = mesh.bounds
    return mesh.apply_translation([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])


def turned(mesh: trimesh.Trimesh, angle: float, axis) -> trimesh.Trimesh:
    return mesh.apply_transform(trimesh.transformations.rotation_matrix(angle, axis))


def _vessel(types, rng) -> trimesh.Trimesh:
    return make_object(str(rng.choice(types)), rng).mesh.copy()


def _lying(types, rng) -> trimesh.Trimesh:
    """A vessel on its side: its axis horizontal, any turn about the axis."""
    m = turned(_vessel(types, rng), rng.uniform(0, 2 * np.pi), [0, 0, 1])
    return on_table(turned(m, np.pi / 2, [1, 0, 0]))


def _flat(rng) -> trimesh.Trimesh:
    """A pen or marker (a capsule), a knife or scissors (a thin box), or a spoon (a
    handle with a shallow bowl at one end), lying on the table."""
    length = rng.uniform(0.1, 0.25)
    pick = rng.integers(3)
    if pick == 0:
        m = trimesh.creation.capsule(length, rng.uniform(0.005, 0.012), count=[12, 12])
        m = turned(m, np.pi / 2, [0, 1, 0])
    elif pick == 1:
        m = trimesh.creation.box([length, rng.uniform(0.015, 0.06), rng.uniform(0.004, 0.02)])
    else:
        r = rng.uniform(0.02, 0.04)
        handle = trimesh.creation.box([length, rng.uniform(0.01, 0.02), 0.006])
        bowl = trimesh.creation.icosphere(2, r)
        bowl.vertices[:, 2] *= rng.uniform(0.3, 0.6)
        bowl.apply_translation([length / 2 + 0.8 * r, 0, 0])
        m = trimesh.util.concatenate([handle, bowl])
    return on_table(m)


def _box(rng) -> trimesh.Trimesh:
    """A book or carton (a box, standing or lying) or a bottle (a cylinder)."""
    if rng.random() < 0.6:
        sides = rng.uniform([0.04, 0.02, 0.03], [0.25, 0.2, 0.25])
        return on_table(trimesh.creation.box(sides))
    return on_table(
        trimesh.creation.cylinder(rng.uniform(0.025, 0.05), rng.uniform(0.12, 0.28), sections=32)
    )


def _stacked(types, rng) -> list[trimesh.Trimesh]:
    """A base (an upturned bowl or container, or a low box) and a vessel standing on its
    top, off its centre by up to a quarter of its width."""
    if rng.random() < 0.5:
        base = turned(
            make_object(str(rng.choice(["bowl", "round_container"])), rng).mesh.copy(),
            np.pi,
            [1, 0, 0],
        )
    else:
        base = trimesh.creation.box(rng.uniform([0.1, 0.1, 0.02], [0.25, 0.2, 0.08]))
    base = on_table(base)
    top = on_table(_vessel(types, rng))
    lo, hi = base.bounds
    shift = rng.uniform(-0.25, 0.25, 2) * (hi[:2] - lo[:2])
    top.apply_translation([shift[0], shift[1], hi[2]])
    return [base, top]


class Footprint:
    """The convex hull of meshes' outline seen from above, kept convex so that a
    footprint clear of another is clear of its overhangs too: its edge points
    (``CELL_M`` apart), its filled cells (a footprint inside another is at distance 0)
    and its hull's half-planes."""

    def __init__(self, meshes):
        xy = np.concatenate([m.vertices[:, :2] for m in meshes])
        hull = ConvexHull(xy)
        self.ring, self.planes = xy[hull.vertices], hull.equations
        self.lo, self.hi = xy.min(axis=0), xy.max(axis=0)
        self.edges = np.concatenate(
            [
                a
                + np.linspace(0, 1, int(np.linalg.norm(b - a) / CELL_M) + 2, endpoint=False)[
                    :, None
                ]
                * (b - a)
                for a, b in zip(self.ring, np.roll(self.ring, -1, axis=0))
            ]
        )

    @functools.cached_property
    def tree(self) -> cKDTree:
        """The filled cells and the edge points (built once the footprint is placed: the
        one being slid in is only queried against)."""
        u, v = np.meshgrid(*(np.arange(a, b + CELL_M, CELL_M) for a, b in zip(self.lo, self.hi)))
        cells = np.c_[u.ravel(), v.ravel()]
        return cKDTree(np.concatenate([cells[self.inside(cells)], self.edges]))

    def inside(self, pts: np.ndarray, shift=(0.0, 0.0)) -> np.ndarray:
        return ((pts - np.asarray(shift)) @ self.planes[:, :2].T + self.planes[:, 2] <= 1e-9).all(
            axis=1
        )

    def distance(self, other: Footprint, shift: np.ndarray, beyond: float) -> float:
        """Between this footprint and ``other`` moved by ``shift`` (0 where they
        overlap); any value above ``beyond`` where they are further apart."""
        lo, hi = other.lo + shift, other.hi + shift
        apart = np.maximum(0.0, np.maximum(self.lo - hi, lo - self.hi)).max()
        if apart > beyond:
            return float(apart)
        if other.inside(self.ring, shift).any():  # this one inside the other
            return 0.0
        return float(self.tree.query(other.edges + shift)[0].min())


def slide(
    foot: Footprint, placed: list[Footprint], rng, gap: float, toward: Footprint | None = None
) -> np.ndarray | None:
    """Where to move a group (footprint ``foot``) so that its footprint ends ``gap``
    from a placed one (``toward``, or a random one) and at least that from every other:
    slid in along a random direction, the distance found by bisection; None when
    ``SLIDE_TRIES`` directions are all blocked further out."""
    for _ in range(SLIDE_TRIES):
        anchor = toward or placed[int(rng.integers(len(placed)))]
        a = rng.uniform(0, 2 * np.pi)
        start = (anchor.lo + anchor.hi) / 2 - (foot.lo + foot.hi) / 2
        u = np.array([np.cos(a), np.sin(a)])

        def nearest(d: float, start=start, u=u) -> float:
            return min(f.distance(foot, start + d * u, gap) for f in placed)

        lo, hi = 0.0, np.max(anchor.hi - anchor.lo) + np.max(foot.hi - foot.lo) + 2 * gap
        if nearest(hi) < gap:
            continue  # something else stands in the way along this direction
        for _ in range(20):  # nearest(hi) >= gap holds throughout
            mid = (lo + hi) / 2
            lo, hi = (mid, hi) if nearest(mid) < gap else (lo, mid)
        return start + hi * u
    return None


def mixed_table(rng: np.random.Generator, types) -> tuple[list[trimesh.Trimesh], tuple]:
    """A table of ``ITEMS`` items of ``KINDS`` (vessels of ``types``): (meshes in the
    world frame, each an instance; camera (distance, elevation, azimuth))."""
    kinds, p = list(KINDS), np.array(list(KINDS.values()))
    n = int(rng.integers(ITEMS[0], ITEMS[1] + 1))
    meshes: list[trimesh.Trimesh] = []
    placed: list[Footprint] = []
    for i in range(n):
        kind = "upright" if i == 0 else kinds[rng.choice(len(kinds), p=p / p.sum())]
        if kind == "upright":
            group = [on_table(turned(_vessel(types, rng), rng.uniform(0, 2 * np.pi), [0, 0, 1]))]
        elif kind == "lying":
            group = [_lying(types, rng)]
        elif kind == "flat":
            group = [turned(_flat(rng), rng.uniform(0, 2 * np.pi), [0, 0, 1])]
        elif kind == "box":
            group = [turned(_box(rng), rng.uniform(0, 2 * np.pi), [0, 0, 1])]
        else:
            group = _stacked(types, rng)
        foot = Footprint(group)
        if placed:
            gap = TOUCH_M if rng.random() < TOUCH_SHARE else rng.uniform(*GAP_M)
            at = slide(foot, placed, rng, gap)
            if at is None:
                continue
            for m in group:
                m.apply_translation([at[0], at[1], 0.0])
            foot = Footprint(group)
        meshes += group
        placed.append(foot)
    view = (
        rng.uniform(*VIEW_DISTANCE_M),
        rng.uniform(*VIEW_ELEVATION_DEG),
        rng.uniform(0.0, 360.0),
    )
    return meshes, view
