"""A hand configuration a robot can execute, and how the pose network learns it.

For one grasping method the pose network (``models/pose.py``) predicts, from the object
image and the method's heatmap, the wrist rotation, the wrist position relative to the
method's 3-D grasp point, the 20 joint angles and the hand scale. Rotation and offset
are expressed in the **crop frame**: the camera frame turned so that its z axis is the
ray through the crop centre (x stays as close as possible to the camera's x). An object
looks the same in its crop wherever it stands in the image and however far, so the same
image gives the same numbers; ``decode`` turns them back into the camera frame. A pose
network may instead use the **gravity frame** (its config's ``frame``): z the table's
up, x the crop's ray made horizontal. A grasp placed relative to the object and the
table then has the same numbers at every camera elevation (in the crop frame they turn
with it, and the network had to read the elevation from the image); recall takes the up
from the table it fits.

Labels come from each observation's true grasp (``wrist_pose``, ``joints``,
``hand_scale``). The *anchor* is the grasp point as recall computes it (the object
image's depth at the heatmap peak, unprojected), so training and recall measure the
offset from the same point. Rim, side and knob grasps of round parts have no preferred
azimuth: the generator draws it at random (and a handle across the top is taken from
either side), so no image can tell it. Their labels are turned about the vertical
through the grasp centre to the one azimuth that the image does fix (the fingers'
horizontal part pointing away from the camera; for the top handle, the nearer of the
two), and evaluation reports the orientation error both as is and up to that turn.

The rotation is predicted as two 3-vectors made orthonormal by Gram-Schmidt (the 6-D
representation of Zhou et al., "On the Continuity of Rotation Representations in Neural
Networks", CVPR 2019): unlike Euler angles or quaternions it has no discontinuity for
the network to straddle.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from multigrasp.camera import Crop, Intrinsics, project, unproject
from multigrasp.conventions import MM_PER_M
from multigrasp.hand.description import joints
from multigrasp.hand.grasp_pose import GraspPose
from multigrasp.hand.kinematics import JOINT_NAMES, HandPose, capsules

# grasp kinds whose azimuth about the vertical the generator draws at random: any angle
# (None) or one of n turns (a handle across the top is taken from either side)
SYMMETRIC_KINDS = {"rim": None, "side": None, "knob": None, "top_handle": 2}
PREGRASP_M = 0.10  # pre-grasp: the wrist this far back along the approach
PREGRASP_MIN_M = 0.04  # the shortest useful approach (synthesis starts the hand 4 cm off)
RETREAT_M = 0.10  # post-grasp retreat: lift this far along the table normal
OPEN_FRACTION = 0.25  # the pre-grasp posture: flexions at this share of the grasp's
CAMERA_FRAME_ID = "camera_optical"  # OpenCV: x right, y down, z forward


def depth_at(depth_mm: np.ndarray, uv) -> float:
    """The crop's depth (mm) at an integer-truncated pixel, or at the nearest valid one
    where it is a hole (recall's rule for a method's 3-D point)."""
    v, u = int(uv[1]), int(uv[0])
    h, w = depth_mm.shape
    if 0 <= v < h and 0 <= u < w and depth_mm[v, u] > 0:
        return float(depth_mm[v, u])
    vs, us = np.nonzero(depth_mm > 0)
    if len(vs) == 0:
        return float("nan")
    k = np.argmin((vs - v) ** 2 + (us - u) ** 2)
    return float(depth_mm[vs[k], us[k]])


def grasp_point(depth_mm: np.ndarray, uv, crop: Crop, K: Intrinsics) -> np.ndarray:
    """A method's 3-D point (camera frame, m): the crop pixel ``uv`` unprojected at the
    crop's depth there (``depth_at``). Recall, the pose labels and evaluation all use it."""
    return unproject(crop.to_frame(np.asarray(uv, float)), depth_at(depth_mm, uv) / MM_PER_M, K)


HOLE_MM = 20.0  # the object's surface this much in front of the depth at a peak ...
HOLE_RADIUS_PX = 6  # ... within this many crop pixels (3 cm at 0.32 m) where the peak
# shows the support (through a handle's opening, past the object's edge), ...
EDGE_RADIUS_PX = 2  # ... within this many elsewhere (a peak on a depth edge) takes its place
SUPPORT_TOL_M = 0.012  # a point this close to the support plane is the support seen


def surface_point(depth_mm: np.ndarray, uv, crop: Crop, K: Intrinsics, on_object=None, plane=None):
    """A recalled method's 3-D point on the object as seen (camera frame, m):
    ``grasp_point``, unless the object's surface lies ``HOLE_MM`` or more in front of it
    near the peak: within ``HOLE_RADIUS_PX`` where that point is on the support
    (``plane``: the table or board seen through a handle's opening or past the object's
    edge), within ``EDGE_RADIUS_PX`` elsewhere (a peak on a depth edge, the far side
    seen past the near rim). The point is then the nearest pixel of that surface, at
    its own place and depth. ``on_object``: (S, S) bool, the crop pixels of the object
    found (None: every pixel)."""
    p = grasp_point(depth_mm, uv, crop, K)
    if not np.all(np.isfinite(p)):
        return p
    at_support = plane is not None and abs(float(np.asarray(plane[0]) @ p) - plane[1]) <= (
        SUPPORT_TOL_M
    )
    v, u = int(uv[1]), int(uv[0])
    h, w = depth_mm.shape
    r = HOLE_RADIUS_PX if at_support else EDGE_RADIUS_PX
    v0, v1, u0, u1 = max(v - r, 0), min(v + r + 1, h), max(u - r, 0), min(u + r + 1, w)
    vs, us = np.mgrid[v0:v1, u0:u1]
    win = depth_mm[v0:v1, u0:u1]
    d2 = np.square(vs - v) + np.square(us - u)
    front = (win > 0) & (win <= MM_PER_M * p[2] - HOLE_MM) & (d2 <= r * r)
    if on_object is not None:
        front &= on_object[v0:v1, u0:u1]
    if plane is not None and front.any():  # the support seen nearer is not the object
        fv, fu = np.nonzero(front)
        q = unproject(
            crop.to_frame(np.stack([fu + u0, fv + v0], 1).astype(float)), win[front] / MM_PER_M, K
        )
        front[fv, fu] = np.abs(q @ np.asarray(plane[0], float) - plane[1]) > SUPPORT_TOL_M
    if not front.any():
        return p
    k = int(np.argmin(np.where(front, d2, np.iinfo(d2.dtype).max)))
    pv, pu = vs.flat[k], us.flat[k]
    return unproject(crop.to_frame(np.array([pu, pv], float)), depth_mm[pv, pu] / MM_PER_M, K)


def crop_rotation(crop: Crop, K: Intrinsics) -> np.ndarray:
    """Camera-from-crop rotation (3, 3): z = the ray through the crop centre."""
    c = 0.5 * (crop.size - 1)
    u, v = crop.to_frame(np.array([c, c]))
    z = np.array([(u - K.cx) / K.fx, (v - K.cy) / K.fy, 1.0])
    z /= np.linalg.norm(z)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


POSE_FRAMES = ("crop", "gravity")


def camera_up(camera_pose: np.ndarray) -> np.ndarray:
    """The table's up (world +z) in the camera frame of a view's ``camera_pose``
    (camera-to-world, 4 x 4)."""
    return np.asarray(camera_pose, float)[:3, :3].T @ np.array([0.0, 0.0, 1.0])


def gravity_frame(Rc: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-from-gravity rotation (3, 3): z the table's up, x the horizontal part of the
    crop's ray (away from the camera), y = z x x. Looking straight down, x is the
    horizontal part of the crop's image-up direction instead."""
    z = np.asarray(up, float) / np.linalg.norm(up)
    for ref in (Rc[:, 2], -Rc[:, 1]):
        x = ref - (ref @ z) * z
        if np.linalg.norm(x) > 1e-3:
            break
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def label_frame(frame: str, crop: Crop, K: Intrinsics, up: np.ndarray | None) -> np.ndarray:
    """The camera-from-label rotation a pose network's outputs are expressed in: the crop
    frame, or the gravity frame (``gravity_frame``; ``up`` the table's normal in the
    camera frame, None: the camera's image-up, -y)."""
    if frame not in POSE_FRAMES:
        raise ValueError(f"pose frame must be one of {POSE_FRAMES}, not {frame!r}")
    Rc = crop_rotation(crop, K)
    if frame == "crop":
        return Rc
    return gravity_frame(Rc, np.array([0.0, -1.0, 0.0]) if up is None else up)


def in_plane(angle: float) -> np.ndarray:
    """Rotation about the crop's z axis matching an image rotation by ``angle`` (rad,
    u toward v): augmentation turns the labels with the image."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def canonical_azimuth(
    R: np.ndarray, t: np.ndarray, centre: np.ndarray, up: np.ndarray, fold: int | None = None
):
    """Turn a hand (rotation R, palm centre t; camera frame) about the vertical ``up``
    through ``centre`` so that its fingers' horizontal part points away from the camera
    (``fold`` n: by the one of n equal turns that brings it nearest to that)."""
    view = centre / np.linalg.norm(centre)
    ref = view - (view @ up) * up
    fingers = R[:, 1] - (R[:, 1] @ up) * up
    if np.linalg.norm(ref) < 1e-6 or np.linalg.norm(fingers) < 1e-6:
        return R, t  # looking straight down, or fingers vertical: no azimuth to fix
    angle = np.arctan2(np.cross(fingers, ref) @ up, fingers @ ref)
    if fold:
        step = 2 * np.pi / fold
        angle = step * np.round(angle / step)
    turn = Rotation.from_rotvec(angle * up).as_matrix()
    return turn @ R, centre + turn @ (t - centre)


@dataclass
class PoseLabel:
    """What the pose network should output for one observation (crop frame)."""

    rotation: np.ndarray  # (3, 3) crop-from-hand
    offset_m: np.ndarray  # (3,) palm centre minus anchor, crop frame
    joints: np.ndarray  # (20,) rad
    scale: float


def pose_label(
    wrist_pose: np.ndarray,
    joints: np.ndarray,
    hand_scale: float,
    kind: str,
    grasp_xyz: np.ndarray,
    grasp_uv: np.ndarray,
    depth_mm: np.ndarray,
    crop: Crop,
    K: Intrinsics,
    camera_pose: np.ndarray,
    frame: str = "crop",
) -> PoseLabel:
    """The label of one observation from the dataset's arrays (before augmentation), in
    the ``frame`` of ``label_frame``."""
    R, t = np.asarray(wrist_pose[:3, :3], float), np.asarray(wrist_pose[:3, 3], float)
    up = camera_up(camera_pose)
    if kind in SYMMETRIC_KINDS:
        R, t = canonical_azimuth(R, t, np.asarray(grasp_xyz, float), up, SYMMETRIC_KINDS[kind])
    anchor = grasp_point(depth_mm, grasp_uv, crop, K)
    F = label_frame(frame, crop, K, up)
    return PoseLabel(F.T @ R, F.T @ (t - anchor), np.asarray(joints, float), float(hand_scale))


def rotation_from_6d(d6: np.ndarray) -> np.ndarray:
    """(..., 6) -> (..., 3, 3): columns a/|a|, then b made orthogonal to it, then their
    cross product (Zhou et al. 2019)."""
    a, b = d6[..., :3], d6[..., 3:]
    x = a / np.linalg.norm(a, axis=-1, keepdims=True)
    y = b - (x * b).sum(-1, keepdims=True) * x
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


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


def behind_mm(
    point_m, depth_mm: np.ndarray, crop: Crop, K: Intrinsics, hole_px: int = 0
) -> float | None:
    """How far (mm) a 3-D point lies deeper than the surface the image ``depth_mm`` (a
    crop, or a frame with the identity ``crop``) shows on its camera ray: negative in
    front; None off the image, or at a hole (where the nearest valid depth within
    ``hole_px`` pixels stands in, the nearest to the camera)."""
    p = np.asarray(point_m, float)
    if p[2] <= 0:
        return None
    u, v = (int(np.floor(x + 0.5)) for x in crop.from_frame(project(p[None], K)[0]))
    h, w = depth_mm.shape
    if not (0 <= u < w and 0 <= v < h):
        return None
    z = depth_mm[v, u]
    if z <= 0 and hole_px > 0:
        r = hole_px
        win = depth_mm[max(v - r, 0) : v + r + 1, max(u - r, 0) : u + r + 1]
        z = win[win > 0].min() if (win > 0).any() else 0.0
    return None if z <= 0 else float(MM_PER_M * p[2] - z)


def below_support_mm(cfg: HandConfiguration, plane) -> float:
    """How far (mm) the hand's lowest capsule reaches below the support plane (n . p = c,
    n toward the camera); 0 when it stays above."""
    ends, radii, _ = capsules(cfg.hand_pose())
    low = (ends @ np.asarray(plane[0], float) - float(plane[1])).min(axis=1) - radii
    return float(max(0.0, -MM_PER_M * low.min()))


def back_off(
    cfg: HandConfiguration, depth_mm: np.ndarray, crop: Crop, K: Intrinsics, plane=None
) -> HandConfiguration:
    """The configuration moved back along its approach, ``BACK_OFF_STEP_M`` at a time and
    ``BACK_OFF_MAX_M`` at most, until its wrist and pre-grasp lie in front of the surface
    the crop image shows on their rays and the hand stays above the support ``plane``:
    the pose network places the hand from the image alone, and a wrist inside what the
    camera sees is one a robot cannot bring there. Where no step clears it (a grasp of
    the far side, whose approach points at the camera), it is returned as it was."""
    a = cfg.approach
    for k in range(round(BACK_OFF_MAX_M / BACK_OFF_STEP_M) + 1):
        t = k * BACK_OFF_STEP_M
        moved = replace(cfg, position_m=cfg.position_m - t * a, backed_off_m=t)
        inside = (
            behind_mm(p, depth_mm, crop, K) for p in (moved.position_m, moved.pregrasp_position())
        )
        if any(d is not None and d > BEHIND_MM for d in inside):
            continue
        if plane is not None and below_support_mm(moved, plane) > THROUGH_TABLE_MM:
            continue
        return moved
    return cfg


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
