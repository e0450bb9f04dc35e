"""Grasping hand shape network psi: depth image + one heatmap -> hand region and depth
(paper Sec. 2.2, Fig. 4: the two-channel representation)."""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from multigrasp.models.blocks import ResUNet
from multigrasp.models.configs import HandConfig


class HandNet(nn.Module):
    """psi(x, h): (B, 1, S, S) depth and (B, 1, S, S) heatmap -> region logit (B, S, S)
    and hand depth (B, S, S) in normalised units (see models.normalise)."""

    def __init__(self, cfg: HandConfig | None = None):
        super().__init__()
        self.cfg = cfg or HandConfig()
        self.net = ResUNet(2, self.cfg.outputs, tuple(self.cfg.widths))

    def forward(self, x: torch.Tensor, heat: torch.Tensor) -> dict[str, torch.Tensor]:
        out = torch.cat([x, heat], dim=1)
        if self.cfg.stride > 1:
            out = F.avg_pool2d(out, self.cfg.stride)
        out = self.net(out)
        if self.cfg.stride > 1:
            out = F.interpolate(out, size=x.shape[-2:], mode="bilinear", align_corners=False)
        if self.cfg.outputs == 1:
            return {"depth": out[:, 0]}
        return {"region_logit": out[:, 0], "depth": out[:, 1]}
