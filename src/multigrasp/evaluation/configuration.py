"""The pose network's hand configurations against each observation's true grasp, and
*closure from recall*: the recalled hand placed on the true object (regenerated from
the dataset's seed and object index) and closed by the generator's own approach and
closure, accepted by the generator's own rules."""

from __future__ import annotations

import numpy as np

from multigrasp.camera import Crop, Intrinsics
from multigrasp.conventions import MM_PER_M
from multigrasp.hand.configuration import HandConfiguration, decode
from multigrasp.hand.grasp_pose import rotation_angle_deg
from multigrasp.hand.kinematics import HandPose
from multigrasp.hand.pose_labels import SYMMETRIC_KINDS, camera_up, canonical_azimuth, label_frame
from multigrasp.hand.surface import grasp_point
from multigrasp.models.pose import OFFSET_UNIT_M, method_heatmaps
from multigrasp.physics import check_grasp
from multigrasp.synth.config import SynthConfig
from multigrasp.synth.grasp import execute
from multigrasp.synth.observe import object_of


def recalled(pose_net, x, heats, arrays, views, peaks_uv) -> list[HandConfiguration]:
    """The pose network on images ``x`` (N, 1, S, S) and heatmaps (N, 1, S, S) of the
    dataset views ``views`` (N,), anchored at each heatmap's peak ``peaks_uv`` (N, 2)."""
    out = pose_net(x, method_heatmaps(pose_net.cfg, heats, peaks_uv))
    d6, off, jnt, sc = (
        out[k].detach().cpu().numpy() for k in ("rotation6d", "offset", "joints", "scale")
    )
    configs = []
    for n, v in enumerate(views):
        crop = Crop(*arrays["crop"][v], size=arrays["object_depth_mm"].shape[-1])
        K = Intrinsics.from_row(arrays["intrinsics"][v])
        anchor = grasp_point(arrays["object_depth_mm"][v], peaks_uv[n], crop, K)
        F = label_frame(pose_net.cfg.frame, crop, K, camera_up(arrays["camera_pose"][v]))
        configs.append(decode(d6[n], OFFSET_UNIT_M * off[n], jnt[n], float(sc[n]), anchor, F))
    return configs


def errors(cfg: HandConfiguration, arrays, v: int, s: int, kind: str) -> dict:
    """Wrist position (mm), geodesic orientation (deg, as is and up to the azimuth the
    generator draws freely for ``kind``), mean absolute joint error (deg), scale error."""
    T = arrays["wrist_pose"][s].astype(np.float64)
    R, t = T[:3, :3], T[:3, 3]
    Rp, tp = cfg.rotation, cfg.position_m
    out = {
        "wrist_position_mm": MM_PER_M * float(np.linalg.norm(tp - t)),
        "orientation_deg": rotation_angle_deg(Rp, R),
        "joint_abs_deg": float(np.degrees(np.abs(cfg.joints - arrays["joints"][s]).mean())),
        "scale_abs": abs(cfg.scale - float(arrays["hand_scale"][s])),
    }
    if kind in SYMMETRIC_KINDS:
        up = camera_up(arrays["camera_pose"][v])
        g = arrays["grasp_xyz"][s].astype(np.float64)
        fold = SYMMETRIC_KINDS[kind]
        R, t = canonical_azimuth(R, t, g, up, fold)
        Rp, tp = canonical_azimuth(Rp, tp, g, up, fold)
    out["orientation_sym_deg"] = rotation_angle_deg(Rp, R)
    out["wrist_position_sym_mm"] = MM_PER_M * float(np.linalg.norm(tp - t))
    return out


def _world(camera_pose: np.ndarray, cfg: HandConfiguration, joints: np.ndarray) -> HandPose:
    Tcw = np.asarray(camera_pose, np.float64)
    R = Tcw[:3, :3] @ cfg.rotation
    t = Tcw[:3, :3] @ cfg.position_m + Tcw[:3, 3]
    return HandPose.from_joint_vector(joints, cfg.scale, R, t)


def physics(obj, camera_pose: np.ndarray, cfg: HandConfiguration) -> str:
    """The MuJoCo protocol (``physics.check``) on the configuration -> "holds" or why not."""

    return check_grasp(obj, _world(camera_pose, cfg, cfg.joints)).failure or "holds"


def closure(
    obj, camera_pose: np.ndarray, cfg: HandConfiguration, force_closure: bool = False
) -> str:
    """Place the configuration's pre-grasp posture on ``obj`` (world frame) at its wrist
    pose, approach and close as synthesis does (its ``force_closure`` rule as the
    dataset's) -> "accepted" or the failure's name."""

    pose = _world(camera_pose, cfg, cfg.open_joints())
    return execute(obj, pose, force_closure=force_closure).failure or "accepted"


class Objects:
    """The dataset's objects regenerated on demand from its dataset.json (the last few
    kept: evaluation visits one object's views together)."""

    def __init__(self, info: dict):

        self.cfg = SynthConfig.from_dict(info["config"])
        self.cache: dict[int, object] = {}

    def __call__(self, j: int):

        if j not in self.cache:
            if len(self.cache) > 8:
                self.cache.pop(next(iter(self.cache)))
            self.cache[j] = object_of(self.cfg, j)[0]
        return self.cache[j]
