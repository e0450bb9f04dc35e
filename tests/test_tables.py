"""synth.tables: mixed tables of lying, flat, stacked and boxy items."""

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from multigrasp.synth import tables
from multigrasp.synth.catalogue import DEFAULT_VAL_TYPES, FIXED_TYPES
from multigrasp.synth.scene import render_meshes

TYPES = [t for t in FIXED_TYPES if t not in DEFAULT_VAL_TYPES]


def _xy(mesh, seed):
    return trimesh.sample.sample_surface(mesh, 4000, seed=seed)[0][:, :2]


def test_items_rest_on_the_table_or_on_one_another_and_keep_their_gap():
    """Footprints sampled afresh (not the points the table was laid out with): every
    item is on the table (lowest point at z = 0) or stands on the top of the item it
    shares a footprint with, and no two footprints on the table overlap."""
    kinds_seen = set()
    for seed in range(8):
        meshes, (dist, elev, _) = tables.mixed_table(np.random.default_rng(seed), TYPES)
        assert 1 <= len(meshes) <= 2 * tables.ITEMS[1]  # a stack is two meshes
        assert tables.VIEW_DISTANCE_M[0] <= dist <= tables.VIEW_DISTANCE_M[1]
        assert tables.VIEW_ELEVATION_DEG[0] <= elev <= tables.VIEW_ELEVATION_DEG[1]
        lows = np.array([m.bounds[0][2] for m in meshes])
        on_table = np.abs(lows) < 1e-9
        for j in np.nonzero(~on_table)[0]:  # a stacked vessel: on its base's top
            base = j - 1
            assert on_table[base] and abs(lows[j] - meshes[base].bounds[1][2]) < 1e-9
            kinds_seen.add("stacked")
        pts = [_xy(m, seed) for m in meshes]
        standing = np.nonzero(on_table)[0]
        for a in standing:
            for b in standing[standing > a]:
                gap = cKDTree(pts[a]).query(pts[b])[0].min()
                assert gap > tables.TOUCH_M - 0.002  # footprints sampled 2 mm apart
        flat = [m for m in meshes if m.bounds[1][2] < 0.03]
        kinds_seen |= {"flat"} if flat else set()
    assert kinds_seen == {"stacked", "flat"}


def test_about_half_the_items_touch_a_neighbour():
    near = total = 0
    for seed in range(8):
        meshes, _ = tables.mixed_table(np.random.default_rng(100 + seed), TYPES)
        pts = [_xy(m, seed) for m in meshes]
        for i in range(1, len(meshes)):
            gap = min(cKDTree(pts[j]).query(pts[i])[0].min() for j in range(len(meshes)) if j != i)
            near += gap < 0.006
            total += 1
    assert 0.3 < near / total < 0.9


def test_each_item_is_an_instance_of_its_own_in_the_frame():
    rng = np.random.default_rng(4)
    meshes, view = tables.mixed_table(rng, TYPES)
    target = np.r_[np.mean([m.bounds.mean(axis=0)[:2] for m in meshes], axis=0), 0.05]
    items = dict(enumerate(meshes))
    depth, K, _, inst = render_meshes(items, target, rng, "kinect_v2", False, *view)
    assert depth.shape == inst.shape == (K.height, K.width)
    seen = set(np.unique(inst)) - {0}
    assert len(seen) >= len(meshes) - 1  # one may hide behind another
    assert seen <= set(range(1, len(meshes) + 1))
    assert (depth[inst > 0] > 0).all()
