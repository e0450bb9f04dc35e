"""Ray casting and the sensor model against geometry computed by hand."""

import numpy as np
import pytest
import trimesh

from multigrasp.camera import PRESETS, look_at, pixel_rays, project, transform
from multigrasp.conventions import HAND_BACKGROUND_MM
from multigrasp.synth.render import (
    SURFACE_OBJECT,
    SURFACE_TABLE,
    Scene,
    ray_capsules,
    render_depth,
    render_hand,
)
from multigrasp.synth.sensor import SensorConfig

K = PRESETS["kinect_v2"]
FULL = (0, 0, K.width, K.height)
CLEAN = SensorConfig.noise_free()


def _top_down(height):
    # camera straight above the origin looking down; image "up" is world +y
    return look_at([0.0, 0.0, height], [0.0, 0.0, 0.0], up=(0.0, 1.0, 0.0))


def test_table_plane_at_known_depth():
    scene = Scene(
        [trimesh.creation.box([0.01, 0.01, 0.01]).apply_translation([5, 5, 0])], [SURFACE_OBJECT]
    )
    r = render_depth(scene, K, _top_down(1.2), FULL, CLEAN, np.random.default_rng(0))
    table = r.label == SURFACE_TABLE
    assert table.mean() > 0.99
    # a plane parallel to the image at distance 1.2 m has z-depth 1200 mm at every pixel
    assert np.abs(r.depth_mm[table] - 1200.0).max() < 0.5


def test_sphere_depth_matches_analytic():
    R, d = 0.1, 1.0
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=R).apply_translation([0, 0, 0.3])
    T = _top_down(0.3 + d)
    r = render_depth(Scene([sphere], [SURFACE_OBJECT]), K, T, FULL, CLEAN, np.random.default_rng(0))
    vs, us = np.nonzero(r.label == SURFACE_OBJECT)
    rays = pixel_rays(K, us.astype(float), vs.astype(float))
    # analytic first hit of a ray from the camera centre with a sphere at distance d
    b = rays[:, 2] * d
    t = b - np.sqrt(np.maximum(b * b - (d * d - R * R), 0))
    z_true = t * rays[:, 2] * 1000.0
    interior = (b * b - (d * d - R * R)) > (0.3 * R) ** 2  # away from the grazing rim
    assert np.abs(r.depth_mm[vs, us][interior] - z_true[interior]).max() < 0.5
    # the silhouette radius in pixels is f * R / sqrt(d^2 - R^2)
    centre = project(transform(np.linalg.inv(T), np.array([[0, 0, 0.3]])), K)[0]
    radius_px = np.sqrt(((np.stack([us, vs], 1) - centre) ** 2).sum(1)).max()
    assert radius_px == pytest.approx(K.fx * R / np.sqrt(d * d - R * R), abs=1.5)


def test_axial_noise_follows_nguyen_model():
    scene = Scene(
        [trimesh.creation.box([0.01, 0.01, 0.01]).apply_translation([5, 5, 0])], [SURFACE_OBJECT]
    )
    sensor = SensorConfig(True, False, False, False, False, False)
    r = render_depth(scene, K, _top_down(1.0), FULL, sensor, np.random.default_rng(1))
    valid = r.depth_mm > 0
    # sigma_z(1 m, 0 deg) = 1.2 mm + 1.9 mm * 0.6^2 = 1.884 mm
    assert np.std(r.depth_mm[valid] - 1000.0) == pytest.approx(1.884, rel=0.05)


def test_sensor_invalidates_edges_shadows_and_grazing():
    box = trimesh.creation.box([0.1, 0.1, 0.15]).apply_translation([0, 0, 0.075])
    T = look_at([0.0, -0.8, 0.6], [0.0, 0.0, 0.05])
    scene = Scene([box], [SURFACE_OBJECT])
    rng = np.random.default_rng(0)
    noisy = render_depth(scene, K, T, FULL, SensorConfig(), rng)
    clean = render_depth(scene, K, T, FULL, CLEAN, rng)
    seen = clean.clean_mm < 1000 * CLEAN.max_range_m  # inside the working range
    assert (clean.depth_mm[seen] > 0).all()  # noise-free: everything seen is valid
    invalid = seen & (noisy.depth_mm == 0)
    assert invalid.any()
    # invalid pixels cluster at the box's silhouette, not in flat regions
    near_box = np.zeros_like(invalid)
    vs, us = np.nonzero(clean.label == SURFACE_OBJECT)
    near_box[max(vs.min() - 10, 0) : vs.max() + 10, max(us.min() - 10, 0) : us.max() + 10] = True
    flat = ~near_box & (clean.clean_mm < 1200.0)  # table near the box, not at grazing range
    assert invalid[near_box].mean() > 5 * invalid[flat].mean()


def test_ray_capsule_hits_sphere_and_cylinder():
    d = np.array([[0.0, 0.0, 1.0], [0.02, 0.0, 1.0], [0.2, 0.0, 1.0]])
    # a capsule lying along x at z = 1 m, radius 0.03: the axis ray hits at z = 0.97
    ends = np.array([[[-0.05, 0.0, 1.0], [0.05, 0.0, 1.0]]])
    z = ray_capsules(d, ends, np.array([0.03]))
    assert z[0] == pytest.approx(0.97)
    assert np.isinf(z[2])
    # ray through x/z = 0.02 hits the cylinder near z = 1 - 0.03 (within its slant)
    assert 0.96 < z[1] < 0.975


def test_hand_hides_behind_nearer_surfaces():
    ends = np.array([[[-0.02, 0.0, 0.8], [0.02, 0.0, 0.8]]])
    scene_far = np.full((K.height, K.width), 2000.0, np.float32)
    hand, mask = render_hand(ends, np.array([0.01]), K, scene_far, FULL)
    assert mask.sum() > 50
    assert hand[mask].min() == pytest.approx(790.0, abs=1.0)
    assert np.all(hand[~mask] == HAND_BACKGROUND_MM)
    scene_near = np.full_like(scene_far, 500.0)
    _, hidden = render_hand(ends, np.array([0.01]), K, scene_near, FULL)
    assert hidden.sum() == 0


def test_a_view_whose_object_the_sensor_does_not_see_in_depth_is_skipped(monkeypatch):
    """An object nearer than the sensor's minimum range is labelled in view but has no
    depth: synthesis skips the view instead of storing a grasp on an empty crop."""
    from dataclasses import replace

    from multigrasp.synth import config as synth_config
    from multigrasp.synth.catalogue import make_object
    from multigrasp.synth.config import SynthConfig
    from multigrasp.synth.scene import render_view

    cfg = SynthConfig(distance_m=(0.8, 0.9), clutter=0.0, wall=0.0, neighbours=0.0)
    obj = make_object("cylinder_mug", np.random.default_rng(0))

    def views():
        rng = np.random.default_rng(1)
        scene = Scene([obj.mesh], [SURFACE_OBJECT])
        return [render_view(cfg, obj, scene, k, 0.0, rng) for k in range(cfg.views)]

    assert all(v is not None for v in views())
    near_limit = replace(synth_config.SENSOR_PRESETS["kinect_v2"], min_range_m=1.0)
    monkeypatch.setitem(synth_config.SENSOR_PRESETS, "kinect_v2", near_limit)
    assert all(v is None for v in views())
