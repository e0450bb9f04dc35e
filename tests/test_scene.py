"""The 3-D scene of a recall: a glTF file any viewer opens, one node per layer."""

import numpy as np
import pytest
import trimesh

from multigrasp.hand.kinematics import capsules
from multigrasp.recall.recaller import Recaller
from multigrasp.recall.scene import hand_mesh, write_scene


@pytest.fixture(scope="module")
def result(untrained_model, mug_frame):
    r = Recaller.load(untrained_model, backend="torch")
    r.threshold, r.nets["hand"].cfg.region_threshold = 0.0, 0.0  # every method graspable
    depth, K, _, _ = mug_frame
    return r.recall(depth, K)


def test_scene_glb_holds_object_table_and_one_hand_per_method(result, tmp_path):
    glb, png = write_scene(result, tmp_path)
    assert png.exists() and png.stat().st_size > 1000
    scene = trimesh.load(glb)
    names = set(scene.graph.nodes_geometry)
    graspable = [m for m in result.methods if m.graspable]
    assert {"object", "table"} <= names
    hands = [n for n in names if n.startswith("channel")]
    assert len(hands) == len(graspable)
    colours = {tuple(scene.geometry[n].visual.face_colors[0]) for n in hands}
    assert len(colours) == len(hands)  # each method its own colour


def test_hand_mesh_wraps_the_capsules(result):
    m = next(m for m in result.methods if m.graspable)
    mesh = hand_mesh(m)
    ends, _, _ = capsules(m.configuration.hand_pose())
    # every capsule's axis end lies inside the mesh's bounds, padded by its radius
    lo, hi = mesh.bounds
    assert np.all(ends.reshape(-1, 3) >= lo - 1e-6) and np.all(ends.reshape(-1, 3) <= hi + 1e-6)
    assert mesh.extents.max() < 0.4  # a hand, not a stray vertex far away
    assert mesh.extents.max() >= np.ptp(ends.reshape(-1, 3), axis=0).max()


def test_each_channel_of_the_recall_figure_says_why_it_is_or_is_not_graspable():
    from multigrasp.recall.results import GraspMethod
    from multigrasp.viz import method_status

    def m(graspable, reason=None):
        uv = np.zeros(2)
        out = GraspMethod(0, uv, uv, None, np.zeros((4, 4)), 0.9, graspable)
        out.reason = reason
        return out

    assert method_status(m(True)) == "graspable"
    assert method_status(m(False)) == "below the threshold"
    folded = m(False, "the same grasp as channel 0 (points 4 mm apart, approaches 0 degrees apart)")
    assert method_status(folded) == "the same grasp as channel 0"
    assert method_status(m(False, "the hand network drew no hand for it")) == "no hand drawn"
    assert method_status(m(False, "it lies on another object found in the frame")).startswith(
        "it lies"
    )


def test_hands_are_ray_cast_as_their_silhouette_and_shaded_towards_the_light():
    # a 5 cm ball 0.7 m in front of the camera, seen along the camera's z: a disc of
    # radius 5 cm, lit most where its surface faces the eye
    from types import SimpleNamespace

    from multigrasp.recall.scene import method_colour, shaded_hands

    ball = trimesh.creation.icosphere(subdivisions=4, radius=0.05)
    ball.apply_translation([0.0, 0.0, 0.7])
    method = SimpleNamespace(channel=0, certainty=1.0)
    img = shaded_hands([(method, ball)], (0, 1), (-0.1, 0.1, -0.1, 0.1), size_px=200)
    assert img.shape == (200, 200, 4)
    px_per_m = 199 / 0.2
    area = img[..., 3].sum() / px_per_m**2
    assert area == pytest.approx(np.pi * 0.05**2, rel=0.03)
    lit = img[..., :3].sum(-1)
    hue = img[100, 100, :3] / img[100, 100, :3].max()
    want = np.array(method_colour(0)[:3]) / max(method_colour(0)[:3])
    assert np.allclose(hue, want, atol=0.02)  # the method's colour, only darker or lighter
    rim = lit[img[..., 3] > 0].min()
    assert lit[100, 100] > rim * 1.5  # faces the eye: brighter than the grazing rim
    assert img[0, 0, 3] == 0 and img[100, 190, 3] == 0  # nothing outside the ball
