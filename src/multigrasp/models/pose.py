"""Hand configuration network: depth image + one heatmap -> wrist rotation (6-D),
wrist offset from the grasp point, 20 joint angles and hand scale, in the crop or the
gravity frame (``grasp_config`` says what each means). A small strided CNN and two
linear layers: it runs beside psi on every graspable channel for about a millisecond
each."""

from __future__ import annotations

import torch
from torch import nn

from multigrasp.hand.kinematics import JOINT_NAMES
from multigrasp.hand.pose_labels import POSE_FRAMES
from multigrasp.heatmaps import gaussian_torch
from multigrasp.models.configs import POSE_SEES, PoseConfig

OFFSET_UNIT_M = 0.1  # the offset output is in these units (the palm sits ~2-12 cm off)


def method_heatmaps(cfg: PoseConfig, heats: torch.Tensor, peaks_uv) -> torch.Tensor:
    """What the pose network sees of each method at recall: its heatmaps (N, 1, S, S) as
    they are, or (``sees`` "place") a Gaussian at each peak ``peaks_uv`` (N, 2)."""
    if cfg.sees == "heatmap":
        return heats
    uv = torch.as_tensor(peaks_uv, dtype=heats.dtype, device=heats.device).reshape(-1, 1, 2)
    return gaussian_torch(uv, heats.shape[-1])


def rotation_6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """(B, 6) -> (B, 3, 3) by Gram-Schmidt (Zhou et al. 2019); columns x, y, z."""
    x = nn.functional.normalize(d6[:, :3], dim=1)
    b = d6[:, 3:]
    y = nn.functional.normalize(b - (x * b).sum(1, keepdim=True) * x, dim=1)
    return torch.stack([x, y, torch.cross(x, y, dim=1)], dim=2)


class PoseNet(nn.Module):
    """(B, 1, S, S) depth and (B, 1, S, S) heatmap -> dict of rotation6d (B, 6),
    offset (B, 3) in OFFSET_UNIT_M, joints (B, 20) rad, scale (B,)."""

    def __init__(self, cfg: PoseConfig | None = None):
        super().__init__()
        self.cfg = cfg or PoseConfig()
        if self.cfg.frame not in POSE_FRAMES:
            raise ValueError(f"frame must be one of {POSE_FRAMES}, not {self.cfg.frame!r}")
        if self.cfg.sees not in POSE_SEES:
            raise ValueError(f"sees must be one of {POSE_SEES}, not {self.cfg.sees!r}")
        if self.cfg.convs < 1:
            raise ValueError(f"convs must be at least 1, not {self.cfg.convs}")
        layers, c = [], 2
        for w in self.cfg.widths:
            for i in range(self.cfg.convs):
                stride = 2 if i == 0 else 1
                layers += [nn.Conv2d(c, w, 3, stride, 1, bias=False), nn.BatchNorm2d(w), nn.ReLU()]
                c = w
        self.features = nn.Sequential(*layers)
        side = self.cfg.size // 2 ** len(self.cfg.widths)
        self.head = nn.Sequential(
            nn.Flatten(),
            nn.Linear(c * side * side, self.cfg.hidden),
            nn.ReLU(),
            nn.Linear(self.cfg.hidden, 6 + 3 + len(JOINT_NAMES) + 1),
        )
        with torch.no_grad():  # start at the identity rotation and the mean hand
            self.head[-1].bias.zero_()
            self.head[-1].bias[[0, 4]] = 1.0
            self.head[-1].bias[-1] = 1.0

    def forward(self, x: torch.Tensor, heat: torch.Tensor) -> dict[str, torch.Tensor]:
        out = self.head(self.features(torch.cat([x, heat], dim=1)))
        n = len(JOINT_NAMES)
        return {
            "rotation6d": out[:, :6],
            "offset": out[:, 6:9],
            "joints": out[:, 9 : 9 + n],
            "scale": out[:, 9 + n],
        }
