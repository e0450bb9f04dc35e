"""The exported URDF and MJCF are the synthesis hand: forward kinematics read back by
MuJoCo and by a URDF parser match ``synth.kinematics.capsules`` at random joint angles."""

import mujoco
import numpy as np
import pytest
import yourdfpy

from multigrasp.hand import description, kinematics


def _random_joints(rng) -> np.ndarray:
    limits = {j.name: j.limits for j in description.joints()}
    return np.array([rng.uniform(*limits[n]) for n in kinematics.JOINT_NAMES])


def _segments(joints, scale):
    """The project's own capsule endpoints per link name, hand frame."""
    ends, radii, names = kinematics.capsules(kinematics.HandPose.from_joint_vector(joints, scale))
    return {n: (e, r) for n, e, r in zip(names, ends, radii)}


def test_joint_names_and_limits_are_the_datasets():
    js = description.joints()
    # the same names (the file's order follows the tree: abduction before MCP flexion)
    assert sorted(j.name for j in js) == sorted(kinematics.JOINT_NAMES)
    for j in js:
        assert j.limits[0] < j.limits[1]
    # every pre-shape of synthesis lies inside the limits
    assert kinematics.THUMB_ABD_LIMITS[0] <= 0.5 and kinematics.THUMB_ABD_LIMITS[1] >= 1.0


@pytest.mark.parametrize("scale", [0.9, 1.1])
def test_mjcf_forward_kinematics_matches_the_synthesis_hand(scale, tmp_path):
    (path,) = description.write_hand_files(None, tmp_path, scale)
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q = _random_joints(rng)
        for name, value in zip(kinematics.JOINT_NAMES, q):
            data.qpos[model.joint(name).qposadr[0]] = value
        mujoco.mj_kinematics(model, data)
        want = _segments(q, scale)
        for link, (ends, radius) in want.items():
            g = model.geom(link)
            half = g.size[1]
            axis = data.geom_xmat[g.id].reshape(3, 3)[:, 2]  # capsule axis = local z
            got = data.geom_xpos[g.id] + np.outer([-1.0, 1.0], axis) * half
            if np.linalg.norm(got[0] - ends[0]) > np.linalg.norm(got[1] - ends[0]):
                got = got[::-1]
            np.testing.assert_allclose(got, ends, atol=1e-6, err_msg=link)
            assert g.size[0] == pytest.approx(radius)


def test_urdf_forward_kinematics_matches_the_synthesis_hand(tmp_path):
    (path,) = description.write_hand_files(tmp_path, None, 1.0)
    robot = yourdfpy.URDF.load(str(path))
    assert set(robot.actuated_joint_names) == set(kinematics.JOINT_NAMES)
    rng = np.random.default_rng(4)
    lengths = {j.child: j.length for j in description.joints()}
    for _ in range(5):
        q = _random_joints(rng)
        robot.update_cfg(dict(zip(kinematics.JOINT_NAMES, q)))
        for link, (ends, _) in _segments(q, 1.0).items():
            if link.startswith("palm"):
                continue
            T = robot.get_transform(link, "palm")
            start = T[:3, 3]
            end = start + T[:3, :3] @ np.array([0.0, lengths[link], 0.0])
            np.testing.assert_allclose([start, end], ends, atol=1e-6, err_msg=link)


def test_bad_scale_is_refused(tmp_path):
    with pytest.raises(ValueError, match="scale"):
        description.write_hand_files(tmp_path, None, 5.0)
