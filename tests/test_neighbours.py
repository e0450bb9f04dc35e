"""Scenes with neighbouring objects, and wide rims held at their edge."""

import numpy as np
import pytest
import trimesh

from multigrasp.hand import closure, kinematics
from multigrasp.synth.catalogue import make_object
from multigrasp.synth.config import SynthConfig
from multigrasp.synth.grasp import WIDE_RIM_JITTER, synthesise
from multigrasp.synth.labels import (
    BLOCK_M,
    Neighbour,
    blocked_kinds,
    camera_azimuth,
    neighbour_places,
    view_positions,
)
from multigrasp.synth.objects import LOOKALIKE_KINDS, WIDE_RIM_M
from multigrasp.synth.observe import object_of, observe
from multigrasp.synth.render import Scene
from multigrasp.synth.scene import add_neighbours, placed, render_view


def _inside(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Points inside a watertight mesh, by trimesh's ray test (not the objects' sdf)."""
    return mesh.contains(points)


def test_neighbours_stand_clear_of_the_object_and_of_each_other():
    cfg = SynthConfig(objects=40, neighbours=1.0)
    placed_any = 0
    for j in range(0, 40, 3):
        obj, rng, split = object_of(cfg, j)
        scene = Scene([obj.mesh], [1])
        nbs = add_neighbours(cfg, obj, scene, split, rng)
        placed_any += len(nbs)
        assert len(scene.meshes) == 1 + len(nbs)
        meshes = [obj.mesh] + [n.mesh for n in nbs]
        for a in range(len(meshes)):
            for b in range(len(meshes)):
                if a != b:
                    v = meshes[b].vertices[:: max(1, len(meshes[b].vertices) // 800)]
                    assert not _inside(meshes[a], v).any(), (j, a, b)
        for n in nbs:  # beside the object on the table, of the object's split
            assert n.T_wo[2, 3] == 0.0 and n.mesh.bounds[0, 2] >= -1e-9
            assert np.hypot(*n.T_wo[:2, 3]) < 0.4
            assert (n.obj.type_name in cfg.val_types) == bool(split)
    assert placed_any >= 10


def test_no_neighbours_drawn_when_off():
    cfg = SynthConfig(objects=4, neighbours=0.0)
    obj, rng, split = object_of(cfg, 0)
    state = rng.bit_generator.state
    assert add_neighbours(cfg, obj, Scene([obj.mesh], [1]), split, rng) == []
    assert rng.bit_generator.state == state  # older datasets' bytes stay the same


def _mug_with_neighbour_at_handle():
    obj = make_object("cylinder_mug", np.random.default_rng(3))
    other = make_object("straight_cup", np.random.default_rng(4))
    grip = obj.regions["handle"].point
    # the cup's body 1.5 cm beyond the handle's outermost point
    d = grip[0] + 0.015 + other.radius
    T = placed((d, 0.0), 0.0)
    return obj, Neighbour(other, T, other.mesh.copy().apply_transform(T))


def test_a_neighbour_at_the_handle_blocks_it_and_its_places_are_lookalikes():
    obj, nb = _mug_with_neighbour_at_handle()
    gap = float(nb.sdf(obj.regions["handle"].point[None])[0])
    assert gap == pytest.approx(0.015, abs=0.003) and gap < BLOCK_M
    assert blocked_kinds(obj, [nb], 0.0) == ("handle",)
    assert blocked_kinds(obj, [], 0.0) == ()
    # a neighbour far away blocks nothing
    T = placed((0.0, 0.3), 0.0)
    far = Neighbour(nb.obj, T, nb.obj.mesh.copy().apply_transform(T))
    assert blocked_kinds(obj, [far], 0.0) == ()
    # camera on the -y side, looking at both: the cup's own places are look-alikes
    from multigrasp.camera import PRESETS, look_at, metric_crop, project, transform

    K = PRESETS["kinect_v2"]
    T_wc = look_at(np.array([0.05, -0.7, 0.5]), np.array([0.05, 0.0, 0.05]))
    T_cw = np.linalg.inv(T_wc)
    c = transform(T_cw, np.array([0.05, 0.0, 0.05]))
    crop = metric_crop(project(c, K), c[2], K, 0.32, 64)
    out = view_positions(obj, T_cw, K, crop, camera_azimuth(T_cw), np.zeros((64, 64), bool), [nb])
    kinds = [LOOKALIKE_KINDS[k] for k in out["lookalike_kind"] if k >= 0]
    assert "blocked_by_neighbour" in kinds and "neighbour" in kinds
    assert "handle" not in {int(k) for k in out["afforded_kind"] if k >= 0} - {-1}
    from multigrasp.synth.objects import GRASP_KINDS

    afforded = [GRASP_KINDS[k] for k in out["afforded_kind"] if k >= 0]
    assert afforded == ["rim"]
    # the neighbour's look-alikes are its own places: on or in its bounds
    for _, p in neighbour_places([nb], T_cw):
        lo, hi = nb.mesh.bounds
        assert np.all(p >= lo - 1e-3) and np.all(p <= hi + 1e-3)


def test_observations_never_put_the_hand_into_a_neighbour(monkeypatch):
    from collections import Counter

    from multigrasp.synth import observe as observe_mod
    from multigrasp.synth.scene import add_wall, make_scene

    cfg = SynthConfig(
        objects=10,
        neighbours=1.0,
        types=("cylinder_mug", "straight_cup"),
        val_types=(),
        physics="off",  # the physics check is tested in test_format
    )
    obj, rng, split = object_of(cfg, 0)
    scene = make_scene(cfg, obj, rng)
    az0 = rng.uniform(0, 2 * np.pi)
    add_wall(scene, cfg, rng)
    nbs = add_neighbours(cfg, obj, scene, split, rng)
    assert nbs
    tried = []
    real = observe_mod.synthesise
    monkeypatch.setattr(
        observe_mod, "synthesise", lambda *a, **k: tried.append(real(*a, **k)) or tried[-1]
    )
    stats = {"rejections": Counter()}
    kept = 0
    for k in range(4):
        view = render_view(cfg, obj, scene, k, az0, rng, None, nbs)
        for _ in range(4):
            tried.clear()
            s = observe(cfg, obj, view, rng, stats)
            if s is None:
                continue
            kept += 1
            ends, radii, _ = kinematics.capsules(tried[-1].closure.pose)
            for n in nbs:
                assert closure.clearance(n.sdf, ends, radii, table=False).min() >= 0
            assert tried[-1].kind not in view.blocked
    assert kept >= 8
    assert (
        stats["rejections"]["rim:neighbour"]
        + stats["rejections"]["side:neighbour"]
        + stats["rejections"]["handle:neighbour"]
        > 0
    )


def test_wide_rims_are_gripped_at_the_edge_that_faces_the_camera():
    obj = make_object("serving_bowl", np.random.default_rng(1))
    rim = obj.regions["rim"]
    assert rim.size > WIDE_RIM_M
    toward = 0.7
    edge = obj.afforded_point("rim", toward)
    assert np.hypot(*edge[:2]) == pytest.approx(rim.size)
    assert np.arctan2(edge[1], edge[0]) == pytest.approx(toward)
    rng = np.random.default_rng(0)
    ok = 0
    for _ in range(10):
        g = synthesise(obj, "rim", rng, toward=toward)
        az = np.arctan2(g.centre[1], g.centre[0])
        assert abs(az - toward) <= WIDE_RIM_JITTER + 1e-9
        assert np.hypot(*g.centre[:2]) == pytest.approx(rim.size)
        if g.ok:
            ok += 1
            # fingers inside the opening, toward its centre: the hand's finger axis
            # points from the edge to the axis
            fingers = g.closure.pose.R[:, 1]
            assert fingers[:2] @ -g.centre[:2] > 0.8 * np.linalg.norm(fingers[:2]) * rim.size
            ends, radii, _ = kinematics.capsules(g.closure.pose)
            assert closure.clearance(obj.sdf, ends, radii).min() > -0.0021
    assert ok >= 6
    # a narrow rim's place is the centre of its opening, whatever the camera
    mug = make_object("cylinder_mug", np.random.default_rng(1))
    assert np.allclose(mug.afforded_point("rim", 0.7), mug.regions["rim"].point)


def test_bodies_wider_than_a_hand_get_no_side_wrap():
    wide = [make_object("serving_bowl", np.random.default_rng(s)) for s in range(8)]
    assert all("side" not in o.regions for o in wide if o.radius > 0.062)
    assert any(o.radius > 0.062 for o in wide)
