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


def test_the_exported_mjcf_closes_on_a_cylinder_as_exported():
    """multigrasp hand --mjcf, a can added beside it: the wrist actuators place the palm
    where wrist_controls says (any rotation), and the joint actuators close the fingers
    onto the can, which stops them."""
    import xml.etree.ElementTree as ET

    import mujoco
    from scipy.spatial.transform import Rotation

    root = ET.fromstring(description.mjcf())
    can = ET.SubElement(root.find("worldbody"), "body", name="can")
    ET.SubElement(can, "geom", name="can", type="cylinder", size="0.035 0.08")
    m = mujoco.MjModel.from_xml_string(ET.tostring(root, encoding="unicode"))
    d = mujoco.MjData(m)
    assert m.nu == 26  # 6 wrist and 20 joint actuators

    def settle(position, R, steps=250):
        for name, v in description.wrist_controls(position, R).items():
            d.ctrl[m.actuator(name).id] = v
        for _ in range(steps):
            mujoco.mj_step(m, d)
        palm = d.body("palm")
        turn = Rotation.from_matrix(palm.xmat.reshape(3, 3).T @ R).magnitude()
        return np.linalg.norm(palm.xpos - position), np.degrees(turn)

    rng = np.random.default_rng(0)
    for _ in range(3):  # far from the can, any rotation
        R = Rotation.random(random_state=rng).as_matrix()
        gap, turn = settle(np.array([0.4, 0.3, 0.2]), R, 500)
        assert gap < 1e-3 and turn < 1.0
    # palm facing the can's axis (+z of the hand to -x of the world), fingers along +y
    R = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    mujoco.mj_resetData(m, d)
    gap, turn = settle(np.array([0.055, -0.03, 0.0]), R)
    assert gap < 1e-3 and turn < 1.0
    flex = [j for j in description.joints() if "abd" not in j.name]
    for j in flex:
        d.ctrl[m.actuator(j.name).id] = j.limits[1]
    for _ in range(1000):
        mujoco.mj_step(m, d)
    geom = m.geom("can").id
    on = [c for c in d.contact[: d.ncon] if geom in (c.geom1, c.geom2)]
    links = {m.geom(c.geom1 if c.geom2 == geom else c.geom2).name for c in on}
    digits = {n.split("_")[0] for n in links} - {"palm"}
    assert len(digits) >= 3, links
    stopped = [j for j in flex if d.qpos[m.jnt_qposadr[m.joint(j.name).id]] < 0.8 * j.limits[1]]
    assert len(stopped) >= 3  # the can holds them back
    assert min(c.dist for c in on) > -0.01  # soft contact, no finger through the can
