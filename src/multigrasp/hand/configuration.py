"""A hand configuration a robot can execute (``HandConfiguration``: wrist pose, 20
joints, scale, pre-grasp, the complete moveit_msgs/Grasp record), the pose network's
output decoded into one, and the hand backed out of the seen surface and the support."""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from multigrasp.camera import Crop, Intrinsics
from multigrasp.conventions import MM_PER_M
from multigrasp.hand.description import joints
from multigrasp.hand.grasp_pose import GraspPose
from multigrasp.hand.kinematics import JOINT_NAMES, HandPose, capsules
from multigrasp.hand.pose_labels import rotation_from_6d
from multigrasp.hand.surface import behind_mm

PREGRASP_M = 0.10  # pre-grasp: the wrist this far back along the approach
PREGRASP_MIN_M = 0.04  # the shortest useful approach (synthesis starts the hand 4 cm off)
RETREAT_M = 0.10  # post-grasp retreat: lift this far along the table normal
OPEN_FRACTION = 0.25  # the pre-grasp posture: flexions at this share of the grasp's
CAMERA_FRAME_ID = "camera_optical"  # OpenCV: x right, y down, z forward


@functools.cache
def joint_limits() -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper limits (20,) in ``JOINT_NAMES`` order (the URDF/MJCF's), read-only
    (built once: recall decodes every method with them)."""

    lim = {j.name: j.limits for j in joints()}
    lo, hi = (np.array([lim[n][k] for n in JOINT_NAMES]) for k in (0, 1))
    lo.flags.writeable = hi.flags.writeable = False
    return lo, hi


def _header() -> dict:
    return {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": CAMERA_FRAME_ID}


def _trajectory(joints) -> dict:
    """A ``trajectory_msgs/JointTrajectory`` of one point: these joint positions."""
    return {
        "header": _header(),
        "joint_names": list(JOINT_NAMES),
        "points": [
            {
                "positions": [float(x) for x in joints],
                "velocities": [],
                "accelerations": [],
                "effort": [],
                "time_from_start": {"sec": 0, "nanosec": 0},
            }
        ],
    }


def _translation(direction, desired: float, least: float) -> dict:
    """A ``moveit_msgs/GripperTranslation`` along ``direction`` in the camera frame."""
    return {
        "direction": {"header": _header(), "vector": _xyz(direction)},
        "desired_distance": float(desired),
        "min_distance": float(least),
    }


def _xyz(v) -> dict:
    return {"x": float(v[0]), "y": float(v[1]), "z": float(v[2])}


@dataclass
class HandConfiguration:
    """An executable grasp: wrist pose in the camera frame, joints, scale, approach."""

    rotation: np.ndarray  # (3, 3) camera-from-hand, columns = hand x (thumb), y, z (palm)
    position_m: np.ndarray  # (3,) palm centre
    joints: np.ndarray  # (20,) rad, JOINT_NAMES order, within the joint limits
    scale: float  # hand size relative to the 0.18 m hand
    backed_off_m: float = 0.0  # how far recall moved it back along its approach (back_off)
    # after back_off: whether its wrist and pre-grasp lie in front of the seen surface and
    # the hand above the support (None: not checked, e.g. no intrinsics)
    clear: bool | None = None

    @property
    def approach(self) -> np.ndarray:
        """The palm normal: the hand moves along it onto the object."""
        return self.rotation[:, 2]

    def pregrasp_position(self, distance: float = PREGRASP_M) -> np.ndarray:
        return self.position_m - distance * self.approach

    def open_joints(self) -> np.ndarray:
        """The pre-grasp posture: abductions as in the grasp, flexions opened."""
        j = self.joints.copy()
        flex = np.array(["abd" not in n for n in JOINT_NAMES])
        j[flex] *= OPEN_FRACTION
        return j

    def hand_pose(self) -> HandPose:
        """The synthesis hand at this configuration (camera frame)."""
        return HandPose.from_joint_vector(self.joints, self.scale, self.rotation, self.position_m)

    def grasp_pose(self) -> GraspPose:
        """Approach, wrist pose and grasp width (thumb tip to index tip)."""
        return GraspPose(self.approach, self.position_m, self.rotation, self.hand_pose().aperture())

    def to_dict(self) -> dict:
        return {
            "wrist_position_m": self.position_m.tolist(),
            "wrist_rotation": self.rotation.tolist(),
            "pregrasp_position_m": self.pregrasp_position().tolist(),
            "joints": {n: float(v) for n, v in zip(JOINT_NAMES, self.joints)},
            "hand_scale": float(self.scale),
            "backed_off_m": float(self.backed_off_m),
            "clear": self.clear,
        }

    def moveit_grasp(
        self, grasp_id: str, quality: float, table_normal=None, touch: tuple[str, ...] = ()
    ) -> dict:
        """A complete ``moveit_msgs/Grasp`` as a dict, every field of the message and of
        the messages inside it (docs/recall.md maps each): a ROS converter takes it as
        it is. ``touch``: the objects the hand may touch (the grasped one)."""
        q = Rotation.from_matrix(self.rotation).as_quat()  # x, y, z, w
        # the retreat after the grasp lifts along the table's normal where one was found,
        # else backs off along the approach; the retreat after placing backs off too
        lift = -self.approach if table_normal is None else np.asarray(table_normal, float)
        return {
            "id": grasp_id,
            "pre_grasp_posture": _trajectory(self.open_joints()),
            "grasp_posture": _trajectory(self.joints),
            "grasp_pose": {
                "header": _header(),
                "pose": {
                    "position": _xyz(self.position_m),
                    "orientation": {"x": q[0], "y": q[1], "z": q[2], "w": q[3]},
                },
            },
            "grasp_quality": float(quality),
            "pre_grasp_approach": _translation(self.approach, PREGRASP_M, PREGRASP_MIN_M),
            "post_grasp_retreat": _translation(lift, RETREAT_M, 0.5 * RETREAT_M),
            "post_place_retreat": _translation(-self.approach, RETREAT_M, 0.5 * RETREAT_M),
            "max_contact_force": 0.0,  # MoveIt: 0 or less, no limit
            "allowed_touch_objects": list(touch),
        }


BEHIND_MM = 5.0  # a wrist deeper than the surface seen on its camera ray by more is inside it
THROUGH_TABLE_MM = 10.0  # a hand capsule below the support plane by more goes through it
BACK_OFF_MAX_M = 0.05  # recall moves a hand back along its approach by at most this ...
BACK_OFF_STEP_M = 0.005  # ... in steps of this


def below_support_mm(cfg: HandConfiguration, plane) -> float:
    """How far (mm) the hand's lowest capsule reaches below the support plane (n . p = c,
    n toward the camera); 0 when it stays above."""
    ends, radii, _ = capsules(cfg.hand_pose())
    low = (ends @ np.asarray(plane[0], float) - float(plane[1])).min(axis=1) - radii
    return float(max(0.0, -MM_PER_M * low.min()))


def back_off(
    cfg: HandConfiguration,
    depth_mm: np.ndarray,
    crop: Crop,
    K: Intrinsics,
    plane=None,
    hole_px: int = 0,
) -> HandConfiguration:
    """The configuration moved back along its approach, ``BACK_OFF_STEP_M`` at a time and
    ``BACK_OFF_MAX_M`` at most, until its wrist and pre-grasp lie in front of the surface
    the image ``depth_mm`` shows on their rays (a crop, or the frame with the identity
    ``crop``; ``hole_px`` as in ``behind_mm``) and the hand stays above the support ``plane``:
    the pose network places the hand from the image alone, and a wrist inside what the
    camera sees is one a robot cannot bring there. -> the configuration moved, ``clear``;
    where no step clears it (a grasp of the far side, whose approach points at the
    camera), the configuration where it was, not ``clear``."""
    a = cfg.approach
    for k in range(round(BACK_OFF_MAX_M / BACK_OFF_STEP_M) + 1):
        t = k * BACK_OFF_STEP_M
        moved = replace(cfg, position_m=cfg.position_m - t * a, backed_off_m=t)
        inside = (
            behind_mm(p, depth_mm, crop, K, hole_px)
            for p in (moved.position_m, moved.pregrasp_position())
        )
        if any(d is not None and d > BEHIND_MM for d in inside):
            continue
        if plane is not None and below_support_mm(moved, plane) > THROUGH_TABLE_MM:
            continue
        return replace(moved, clear=True)
    return replace(cfg, clear=False)


def decode(
    d6: np.ndarray,
    offset_m: np.ndarray,
    joints: np.ndarray,
    scale: float,
    anchor: np.ndarray,
    Rc: np.ndarray,
) -> HandConfiguration:
    """The pose network's output for one method -> a configuration in the camera frame
    (``Rc``: the camera-from-label rotation of ``label_frame``)."""
    lo, hi = joint_limits()
    R = Rc @ rotation_from_6d(np.asarray(d6, float))
    return HandConfiguration(
        R,
        np.asarray(anchor, float) + Rc @ np.asarray(offset_m, float),
        np.clip(np.asarray(joints, float), lo, hi),
        float(scale),
    )
