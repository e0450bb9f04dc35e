"""Loose items beside a training view's object (synth.items): their solids, where they
lie, and that the hand never reaches into one."""

from collections import Counter

import numpy as np
import pytest

from multigrasp.hand import closure, kinematics
from multigrasp.synth import items as items_mod
from multigrasp.synth.config import SynthConfig
from multigrasp.synth.items import Item, Part, add_items
from multigrasp.synth.labels import Neighbour, neighbour_places
from multigrasp.synth.observe import object_of, observe
from multigrasp.synth.render import Scene
from multigrasp.synth.scene import add_neighbours, render_view, split_pool
from multigrasp.synth.tables import Footprint


def _shift(at) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = at
    return T


@pytest.mark.parametrize(
    "part",
    [
        Part("box", np.array([0.05, 0.02, 0.01]), _shift([0.1, 0.0, 0.01])),
        Part("capsule", np.array([0.06, 0.01]), _shift([0.0, 0.1, 0.01])),
        Part("cylinder", np.array([0.03, 0.08]), _shift([0.0, 0.0, 0.08])),
        Part("ellipsoid", np.array([0.03, 0.03, 0.012]), _shift([0.0, 0.0, 0.012])),
    ],
    ids=lambda p: p.shape,
)
def test_a_parts_signed_distance_agrees_with_its_mesh(part):
    mesh = part.mesh()
    assert mesh.is_watertight
    rng = np.random.default_rng(0)
    lo, hi = mesh.bounds
    pts = rng.uniform(lo - 0.02, hi + 0.02, (3000, 3))
    d = part.sdf(pts)
    inside = mesh.contains(pts)  # trimesh's ray test, not the sdf
    sure = np.abs(d) > 0.002  # the mesh's facets stand a little inside the true solid
    assert np.array_equal(d[sure] < 0, inside[sure])
    # the distance itself, where it is known by hand: 1 cm above the top
    top = np.array([[*part.T[:2, 3], mesh.bounds[1, 2] + 0.01]])
    assert part.sdf(top)[0] == pytest.approx(0.01, abs=1e-3)


def test_an_item_is_the_union_of_its_parts():
    a = Part("box", np.array([0.02, 0.02, 0.02]), _shift([0, 0, 0.02]))
    b = Part("box", np.array([0.02, 0.02, 0.02]), _shift([0.1, 0, 0.02]))
    item = Item([a, b], a.mesh())
    p = np.array([[0.0, 0, 0.02], [0.1, 0, 0.02], [0.05, 0, 0.02]])
    assert item.sdf(p) == pytest.approx([-0.02, -0.02, 0.03])


def test_items_lie_on_the_table_beside_the_object_clear_of_it_and_each_other():
    cfg = SynthConfig(objects=40, neighbours=1.0, items=1.0)
    kinds, gaps = Counter(), []
    for j in range(0, 40, 3):
        obj, rng, split = object_of(cfg, j)
        scene = Scene([obj.mesh], [1])
        nbs = add_neighbours(cfg, obj, scene, split, rng)
        found = add_items(cfg, obj, scene, split_pool(cfg, split), nbs, rng)
        assert 1 <= len(found) <= items_mod.COUNT[1]
        assert len(scene.meshes) == 1 + len(nbs) + len(found)
        meshes = [obj.mesh] + [n.mesh for n in nbs + found]
        for a in range(len(meshes)):
            for b in range(len(meshes)):
                if a != b and meshes[a].is_watertight:
                    v = meshes[b].vertices[:: max(1, len(meshes[b].vertices) // 800)]
                    assert not meshes[a].contains(v).any(), (j, a, b)
        own = Footprint([obj.mesh])
        for it in found:
            assert it.mesh.bounds[0, 2] == pytest.approx(0.0, abs=1e-6)  # on the table
            gaps.append(own.distance(Footprint([it.mesh]), np.zeros(2), 1.0))
            if isinstance(it, Neighbour):
                kinds["lying"] += 1
                assert (it.obj.type_name in cfg.val_types) == bool(split)
                assert abs(it.T_wo[2, 2]) < 1e-9  # its axis horizontal
            else:
                kinds["loose"] += 1
                # the sdf says the mesh's own vertices lie on its surface
                assert np.abs(it.sdf(it.mesh.vertices)).max() < 0.003
    assert kinds["lying"] >= 3 and kinds["loose"] >= 10
    # beside the object, at least touching distance from it; most well inside the crop
    # (0.32 m), the others pushed out by a neighbour in the way
    assert min(gaps) > items_mod.TOUCH_M - 0.0021  # footprints sampled 2 mm apart
    assert np.median(gaps) <= items_mod.GAP_M[1]


def test_no_items_drawn_when_off():
    cfg = SynthConfig(objects=4)
    assert cfg.items == 0.0
    obj, rng, split = object_of(cfg, 0)
    state = rng.bit_generator.state
    assert add_items(cfg, obj, Scene([obj.mesh], [1]), split_pool(cfg, split), [], rng) == []
    assert rng.bit_generator.state == state  # older datasets' bytes stay the same


def test_loose_items_have_no_lookalike_places():
    part = Part("box", np.array([0.02, 0.02, 0.02]), _shift([0.1, 0, 0.02]))
    assert neighbour_places([Item([part], part.mesh())], np.eye(4)) == []


def test_observations_never_put_the_hand_into_an_item(monkeypatch):
    from multigrasp.synth import observe as observe_mod

    cfg = SynthConfig(
        objects=10,
        items=1.0,
        neighbours=0.0,
        types=("cylinder_mug", "straight_cup"),
        val_types=(),
        physics="off",
    )
    tried, real = [], observe_mod.synthesise
    monkeypatch.setattr(
        observe_mod, "synthesise", lambda *a, **k: tried.append(real(*a, **k)) or tried[-1]
    )
    stats, kept = {"rejections": Counter()}, 0
    for j in range(3):
        obj, rng, split = object_of(cfg, j)
        scene = Scene([obj.mesh], [1])
        found = add_items(cfg, obj, scene, split_pool(cfg, split), [], rng)
        for k in range(3):
            view = render_view(cfg, obj, scene, k, 0.0, rng, None, found)
            if view is None:
                continue
            for _ in range(3):
                tried.clear()
                if observe(cfg, obj, view, rng, stats) is None:
                    continue
                kept += 1
                ends, radii, _ = kinematics.capsules(tried[-1].closure.pose)
                for it in found:
                    assert closure.clearance(it.sdf, ends, radii, table=False).min() >= 0
    assert kept >= 10
    assert sum(v for k, v in stats["rejections"].items() if k.endswith(":neighbour")) > 0


@pytest.mark.parametrize("name", ["clutter", "neighbours", "items", "wall"])
def test_a_share_outside_0_to_1_is_refused(name):
    from multigrasp.errors import MultigraspError

    with pytest.raises(MultigraspError, match=f"{name} is a probability in \\[0, 1\\], not 1.5"):
        SynthConfig(**{name: 1.5})
