"""From a recalled hand image to a grasp a robot can execute (the paper's future work).

A geometric rule, no learning: from the hand point cloud H (what psi recalls, unprojected),
the object points O near the grasp point g, all in the camera frame:

- approach a: from the hand's centroid towards the centroid of the object points within
  ``OBJECT_RADIUS_M`` of g (the hand moves onto the object along it; aiming at g itself
  is worse, because g can be a point in air such as the centre of a cup's opening);
- hand frame (the dataset's convention, ``docs/data-format.md``): +z out of the palm = a;
  +y (fingers) = the main axis of H across a, signed so that it points from the part of
  the hand far from the object (the wrist end) towards the part touching it; +x = y x z;
- wrist position: the centroid of H (the palm centre lies behind the visible surface;
  the bias this leaves is measured by ``multigrasp eval``);
- width: the spread, across a, of the hand points within ``contact_m`` of the object.

``multigrasp eval`` compares every part with the true hand of synthetic observations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from multigrasp.camera import unit

MIN_HAND_POINTS = 12
CONTACT_M = 0.015  # a hand point this close to the object counts as touching it
OBJECT_RADIUS_M = 0.12  # object points within this distance of g are used


@dataclass
class GraspPose:
    approach: np.ndarray  # (3,) unit, camera frame
    position_m: np.ndarray  # (3,) wrist (palm centre) estimate, camera frame
    rotation: np.ndarray  # (3, 3) camera-from-hand rotation, columns = hand x, y, z
    width_m: float

    def matrix(self) -> np.ndarray:
        """The 4 x 4 camera-from-hand transform."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.rotation, self.position_m
        return T

    def to_dict(self) -> dict:
        return {
            "approach": self.approach.tolist(),
            "wrist_position_m": self.position_m.tolist(),
            "wrist_rotation": self.rotation.tolist(),
            "grasp_width_m": self.width_m,
        }


def estimate_grasp_pose(
    hand_pts: np.ndarray, object_pts: np.ndarray, grasp_point: np.ndarray
) -> GraspPose | None:
    """The rule above; None when too few hand points are recalled to say anything.
    ``object_pts`` should hold the object alone (no table), camera frame."""
    H = np.asarray(hand_pts, float).reshape(-1, 3)
    H = H[np.isfinite(H).all(1)]
    if len(H) < MIN_HAND_POINTS:
        return None
    g = np.asarray(grasp_point, float)
    obj = np.asarray(object_pts, float).reshape(-1, 3)
    obj = obj[np.linalg.norm(obj - g, axis=1) < OBJECT_RADIUS_M]
    c = H.mean(0)
    a = unit((obj.mean(0) if len(obj) else g) - c)
    across = (H - c) - np.outer((H - c) @ a, a)
    _, _, vt = np.linalg.svd(across, full_matrices=False)
    y = unit(vt[0] - (vt[0] @ a) * a)
    near = np.zeros(len(H), bool)
    if len(obj):
        dist, _ = cKDTree(obj).query(H)
        near = dist < CONTACT_M
        if np.corrcoef(across @ y, -dist)[0, 1] < 0:  # fingers point to where H touches O
            y = -y
    x = np.cross(y, a)
    R = np.stack([x, y, a], 1)
    touch = across[near] if near.sum() >= 2 else across
    proj = touch - np.outer(touch @ a, a)
    width = float(pdist(proj).max()) if len(proj) >= 2 else 0.0
    return GraspPose(a, c, R, width)


def rotation_angle_deg(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """The angle of the rotation between two frames, degrees."""
    cos = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(unit(u) @ unit(v), -1.0, 1.0))))
