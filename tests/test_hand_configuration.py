"""Hand configurations: labels in the crop frame decode back to the true wrist pose,
turn with the image, and read out as a moveit_msgs/Grasp."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from multigrasp.camera import Crop, Intrinsics, unproject
from multigrasp.data.dataset import GraspDataset
from multigrasp.hand.configuration import HandConfiguration, decode, joint_limits
from multigrasp.hand.grasp_pose import rotation_angle_deg
from multigrasp.hand.kinematics import JOINT_NAMES
from multigrasp.hand.pose_labels import (
    SYMMETRIC_KINDS,
    canonical_azimuth,
    crop_rotation,
    gravity_frame,
    in_plane,
    label_frame,
    rotation_from_6d,
)
from multigrasp.hand.surface import depth_at
from multigrasp.models.normalise import InputNorm
from multigrasp.models.pose import rotation_6d_to_matrix
from multigrasp.training.data import TrainItems

K = Intrinsics(365.0, 365.0, 256.0, 212.0, 512, 424)


def test_crop_frame_looks_along_the_ray_through_the_crop_centre():
    crop = Crop(400.0, 50.0, 1.5, 1.5, 64)
    Rc = crop_rotation(crop, K)
    np.testing.assert_allclose(Rc.T @ Rc, np.eye(3), atol=1e-12)
    assert np.linalg.det(Rc) == pytest.approx(1.0)
    centre = unproject(crop.to_frame(np.array([31.5, 31.5])), 1.0, K)
    np.testing.assert_allclose(Rc[:, 2], centre / np.linalg.norm(centre), atol=1e-12)
    assert Rc[0, 1] == pytest.approx(0.0)  # x stays in the plane of the camera x and the ray
    # at the image centre the crop frame is the camera frame
    np.testing.assert_allclose(crop_rotation(Crop(256 - 31.5, 212 - 31.5, 1, 1, 64), K), np.eye(3))


def test_6d_rotation_round_trip_in_numpy_and_torch():
    import torch

    R = Rotation.random(5, random_state=1).as_matrix()
    d6 = np.concatenate([R[:, :, 0], R[:, :, 1]], 1) * 3.0  # any positive scale
    np.testing.assert_allclose(rotation_from_6d(d6), R, atol=1e-12)
    got = rotation_6d_to_matrix(torch.tensor(d6)).numpy()
    np.testing.assert_allclose(got, R, atol=1e-12)


def test_depth_at_takes_the_nearest_valid_pixel_of_a_hole():
    d = np.zeros((8, 8))
    d[6, 7] = 900.0
    d[1, 1] = 500.0
    assert depth_at(d, (1.9, 1.2)) == 500.0
    assert depth_at(d, (6.0, 5.0)) == 900.0  # (u=6, v=5) is nearer (7, 6) than (1, 1)
    assert np.isnan(depth_at(np.zeros((4, 4)), (1, 1)))


def test_canonical_azimuth_points_the_fingers_away_and_keeps_the_centre_distance():
    up = np.array([0.0, -0.6, -0.8])  # a camera looking down at the table
    centre = np.array([0.05, 0.1, 0.8])
    R = Rotation.from_rotvec([0.3, 1.2, -0.4]).as_matrix()
    t = centre + np.array([0.02, -0.05, 0.01])
    R2, t2 = canonical_azimuth(R, t, centre, up)
    f = R2[:, 1] - (R2[:, 1] @ up) * up
    view = centre - (centre @ up) * up
    assert f @ view / np.linalg.norm(f) / np.linalg.norm(view) == pytest.approx(1.0)
    assert np.linalg.norm(t2 - centre) == pytest.approx(np.linalg.norm(t - centre))
    assert (t2 - centre) @ up == pytest.approx((t - centre) @ up)  # a turn about the vertical
    np.testing.assert_allclose(R2 @ R.T @ up, up, atol=1e-12)
    # two-fold: a half turn or none, whichever points the fingers more nearly away
    R3, _ = canonical_azimuth(R, t, centre, up, fold=2)
    turn = R3 @ R.T
    assert rotation_angle_deg(turn, np.eye(3)) in (pytest.approx(0.0), pytest.approx(180.0))
    f3 = R3[:, 1] - (R3[:, 1] @ up) * up
    assert f3 @ view >= 0


def _label_decodes(items, arrays, s, M=None):
    b = items.pose_targets(s, np.eye(2) if M is None else M)
    v = int(arrays["view"][s])
    crop = Crop(*arrays["crop"][v], size=arrays["object_depth_mm"].shape[-1])
    Ki = Intrinsics.from_row(arrays["intrinsics"][v])
    uv = arrays["grasp_uv"][s]
    anchor = unproject(crop.to_frame(uv), depth_at(arrays["object_depth_mm"][v], uv) / 1e3, Ki)
    d6 = np.concatenate([b["pose_rotation"][:, 0], b["pose_rotation"][:, 1]])
    up = arrays["camera_pose"][v][:3, :3].T.astype(np.float64) @ [0.0, 0.0, 1.0]
    F = label_frame(items.pose_frame, crop, Ki, up)
    return decode(d6, b["pose_offset_m"], b["joints"], b["hand_scale"], anchor, F)


def test_the_gravity_frame_stands_on_the_table_and_looks_away():
    Rc = crop_rotation(Crop(300.0, 200.0, 1.5, 1.5, 64), K)
    up = np.array([0.0, -np.cos(0.6), -np.sin(0.6)])  # a table seen from 34 degrees up
    G = gravity_frame(Rc, up)
    np.testing.assert_allclose(G.T @ G, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(G[:, 2], up, atol=1e-12)
    assert abs(G[:, 0] @ up) < 1e-12 and G[:, 0] @ Rc[:, 2] > 0.5  # away, horizontal
    # looking straight down, the crop's image-up made horizontal takes the ray's place
    G = gravity_frame(np.eye(3), np.array([0.0, 0.0, -1.0]))
    np.testing.assert_allclose(G[:, 0], [0.0, -1.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("frame", ["crop", "gravity"])
def test_labels_decode_to_the_true_wrist_pose(tiny_dataset, frame):
    ds = GraspDataset(tiny_dataset, "training")
    items, a = TrainItems(ds, InputNorm(), frame), ds.arrays
    kinds = ds.info["grasp_kinds"]
    checked = 0
    a15 = np.deg2rad(15.0)
    turned = np.array([[np.cos(a15), -np.sin(a15)], [np.sin(a15), np.cos(a15)]])
    for s in ds.indices[:60]:
        if kinds[a["grasp_kind"][s]] in SYMMETRIC_KINDS:
            continue  # turned to the canonical azimuth: tested above
        # gravity labels do not turn with the image: a turned image is a rolled camera
        M = turned if frame == "gravity" else None
        cfg = _label_decodes(items, a, int(s), M)
        T = a["wrist_pose"][s].astype(np.float64)
        np.testing.assert_allclose(cfg.position_m, T[:3, 3], atol=1e-5)
        assert rotation_angle_deg(cfg.rotation, T[:3, :3]) < 0.05  # float32 storage
        np.testing.assert_allclose(cfg.joints, np.clip(a["joints"][s], *joint_limits()), atol=1e-6)
        checked += 1
    assert checked >= 10


def test_in_plane_turns_one_angle_or_many():
    angles = np.array([[0.0, 0.3], [-1.2, np.pi]])
    many = in_plane(angles)
    assert many.shape == (2, 2, 3, 3)
    for idx in np.ndindex(2, 2):
        a = angles[idx]
        want = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
        np.testing.assert_allclose(many[idx], want, atol=1e-15)
        np.testing.assert_array_equal(in_plane(a), many[idx])


def test_augmentation_turns_the_labels_with_the_image(tiny_dataset):
    ds = GraspDataset(tiny_dataset, "training")
    items = TrainItems(ds, InputNorm())
    s = int(ds.indices[0])
    a = np.deg2rad(15.0)
    M = 1.05 * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    base, turned = items.pose_targets(s, np.eye(2)), items.pose_targets(s, M)
    np.testing.assert_allclose(
        turned["pose_rotation"], in_plane(a) @ base["pose_rotation"], atol=1e-6
    )
    np.testing.assert_allclose(
        turned["pose_offset_m"], 1.05 * in_plane(a) @ base["pose_offset_m"], atol=1e-6
    )
    # a point right of the crop centre (+u) moves toward +v under a positive image turn,
    # as a point at +x moves to +y under in_plane's turn about z
    np.testing.assert_allclose(in_plane(a) @ [1.0, 0, 0], [np.cos(a), np.sin(a), 0], atol=1e-12)


def test_moveit_grasp_fields():
    R = Rotation.from_rotvec([0.2, -0.1, 0.5]).as_matrix()
    lo, hi = joint_limits()
    cfg = HandConfiguration(R, np.array([0.1, 0.0, 0.7]), (lo + hi) / 2, 1.02)
    g = cfg.moveit_grasp("object0_channel1", 0.9, np.array([0.0, -0.7, -0.7]))
    q = g["grasp_pose"]["pose"]["orientation"]
    back = Rotation.from_quat([q["x"], q["y"], q["z"], q["w"]]).as_matrix()
    np.testing.assert_allclose(back, R, atol=1e-9)
    assert g["grasp_posture"]["joint_names"] == list(JOINT_NAMES)
    assert g["grasp_quality"] == 0.9
    v = g["pre_grasp_approach"]["direction"]["vector"]
    np.testing.assert_allclose([v["x"], v["y"], v["z"]], R[:, 2])
    np.testing.assert_allclose(cfg.pregrasp_position(), cfg.position_m - 0.1 * R[:, 2])
    opened = g["pre_grasp_posture"]["points"][0]["positions"]
    flex = [i for i, n in enumerate(JOINT_NAMES) if "abd" not in n]
    assert all(opened[i] <= cfg.joints[i] + 1e-12 for i in flex)


ROS = Path(__file__).resolve().parents[2] / "shared" / "ros" / "moveit_msgs" / "msg"


def _ros_message(store, msgtype: str, value):
    """A rosbags message of ``msgtype`` from a dict that must hold exactly its fields."""
    import dataclasses

    cls = store.types[msgtype]
    fields = [f for f in dataclasses.fields(cls) if f.name != "__msgtype__"]
    assert set(value) == {f.name for f in fields}, (
        msgtype,
        sorted(set(value) ^ {f.name for f in fields}),
    )
    kw = {}
    for f in fields:
        t, v = f.type, value[f.name]
        if t.startswith("list[") and "__msg__" in t:
            kw[f.name] = [_ros_message(store, t[5:-1].replace("__", "/"), x) for x in v]
        elif "__msg__" in t:
            kw[f.name] = _ros_message(store, t.replace("__", "/"), v)
        elif t.startswith("np.ndarray"):
            kw[f.name] = np.asarray(v, dtype=np.float64)
        else:
            kw[f.name] = v
    return cls(**kw)


@pytest.mark.skipif(not ROS.exists(), reason="../shared/ros absent")
def test_every_moveit_grasp_record_is_a_complete_ros_message():
    """Built into the real moveit_msgs/Grasp type (registered from its definition) and
    serialised: every field present, none extra, each of its type."""
    rosbags = pytest.importorskip("rosbags.typesys")
    store = rosbags.get_typestore(rosbags.Stores.ROS2_HUMBLE)
    for name in ("GripperTranslation", "Grasp"):
        text = (ROS / f"{name}.msg").read_text()
        store.register(rosbags.get_types_from_msg(text, f"moveit_msgs/msg/{name}"))
    R = Rotation.from_rotvec([0.2, -0.1, 0.5]).as_matrix()
    lo, hi = joint_limits()
    cfg = HandConfiguration(R, np.array([0.1, 0.0, 0.7]), (lo + hi) / 2, 1.02)
    for normal in (np.array([0.0, -0.7, -0.7]), None):
        record = json.loads(
            json.dumps(cfg.moveit_grasp("object0_channel1", 0.9, normal, ("object0",)))
        )
        msg = _ros_message(store, "moveit_msgs/msg/Grasp", record)
        raw = store.serialize_cdr(msg, "moveit_msgs/msg/Grasp")
        back = store.deserialize_cdr(raw, "moveit_msgs/msg/Grasp")
        assert back.id == "object0_channel1" and back.allowed_touch_objects == ["object0"]
        np.testing.assert_allclose(back.grasp_posture.points[0].positions, cfg.joints)
        assert back.grasp_pose.header.frame_id == "camera_optical"
