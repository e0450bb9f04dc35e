"""Approach, wrist pose and width from a hand image, against synthetic grasps' true hands."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from multigrasp.data.dataset import load_arrays
from multigrasp.evaluation.metrics import grasp_pose_errors
from multigrasp.hand.grasp_pose import estimate_grasp_pose, rotation_angle_deg
from multigrasp.hand.kinematics import HandPose, capsules


def test_rotation_angle_matches_scipy():
    a, b = (
        Rotation.from_euler("xyz", [10, -40, 75], degrees=True),
        Rotation.from_rotvec([0.3, 0.2, -0.1]),
    )
    want = np.degrees((a.inv() * b).magnitude())
    assert rotation_angle_deg(a.as_matrix(), b.as_matrix()) == pytest.approx(want, abs=1e-6)


def test_joint_vector_round_trip_and_aperture():
    from multigrasp.hand.kinematics import JOINT_NAMES

    vec = np.linspace(0.01, 0.2, 20)  # a different angle per joint: order matters
    R, t = Rotation.from_rotvec([0.3, -1.1, 0.7]).as_matrix(), np.array([0.1, -0.2, 0.9])
    pose = HandPose.from_joint_vector(vec, 1.1, R, t)
    assert list(pose.joints()) == list(JOINT_NAMES)
    np.testing.assert_array_equal(pose.joint_vector(), vec)
    assert pose.thumb_abd == vec[JOINT_NAMES.index("thumb_cmc_abd")]
    assert pose.thumb_angles[1] == vec[JOINT_NAMES.index("thumb_mcp")]
    ends, _, names = capsules(pose)
    tip_gap = np.linalg.norm(ends[names.index("thumb_2"), 1] - ends[names.index("index_2"), 1])
    assert pose.aperture() == pytest.approx(tip_gap)
    np.testing.assert_allclose(pose.tip("middle"), ends[names.index("middle_2"), 1], atol=1e-12)


def test_old_datasets_thumb_order_is_put_right():
    from multigrasp.compat import OLD_THUMB_ORDER
    from multigrasp.hand.kinematics import JOINT_NAMES

    old_names = [*JOINT_NAMES[:16], "thumb_cmc_flex", "thumb_mcp", "thumb_ip", "thumb_cmc_abd"]
    assert [old_names[i] for i in OLD_THUMB_ORDER] == list(JOINT_NAMES)


def test_too_few_hand_points_gives_none():
    assert estimate_grasp_pose(np.zeros((3, 3)), np.ones((50, 3)), np.zeros(3)) is None


def test_rule_on_true_hands_of_synthetic_grasps(tiny_dataset):
    a, _ = load_arrays(tiny_dataset)
    errs = []
    for s in range(len(a["view"])):
        v = int(a["view"][s])
        hand = np.where(a["hand_mask"][s] > 0, a["hand_depth_mm"][s], 0).astype(float)
        e = grasp_pose_errors(a, v, s, hand, a["grasp_uv"][s], a["grasp_xyz"][s])
        if e is not None:
            errs.append(e)
    assert len(errs) > 0.8 * len(a["view"])
    med = {k: np.median([e[k] for e in errs]) for k in errs[0]}
    # measured on 600 training observations of "contact" placements: 20 deg, 27 deg,
    # 34 mm (a sign error gives ~180); on this dataset 37.5 deg, 39.8 deg, 37 mm with
    # "searched" placements, 45.4 deg approach with "searched_knobs": the searched
    # handle, top-handle and knob grasps come at an angle the rule does not see (top
    # handles 47 deg; 18 deg with "holding" placements); with "per_type" 52.9 deg
    # approach, 54.9 deg orientation, 31 mm: each type's placements tilt further from
    # the straight approach the rule assumes
    assert med["approach_deg"] < 60
    assert med["orientation_deg"] < 65
    assert med["wrist_position_mm"] < 60
