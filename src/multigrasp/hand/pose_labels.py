"""What the pose network learns: its frames (crop or gravity), its labels, the 6-D rotation.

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

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from multigrasp.camera import Crop, Intrinsics
from multigrasp.hand.surface import grasp_point

# grasp kinds whose azimuth about the vertical the generator draws at random: any angle
# (None) or one of n turns (a handle across the top is taken from either side)
SYMMETRIC_KINDS = {"rim": None, "side": None, "knob": None, "top_handle": 2}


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


def in_plane(angle) -> np.ndarray:
    """Rotation about the crop's z axis matching an image rotation by ``angle`` (rad,
    u toward v): augmentation turns the labels with the image. An array of angles
    gives one rotation each, (..., 3, 3)."""
    c, s = np.cos(angle), np.sin(angle)
    o, one = np.zeros_like(c), np.ones_like(c)
    return np.stack([c, -s, o, s, c, o, o, o, one], -1).reshape(*np.shape(c), 3, 3)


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
