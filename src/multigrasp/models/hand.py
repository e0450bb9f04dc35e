"""Grasping hand shape network psi: depth image + one heatmap -> hand region and depth
(paper Sec. 2.2, Fig. 4: the two-channel representation)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn
from torch.nn import functional as F

from multigrasp.models.blocks import ResUNet


@dataclass
class HandConfig:
    outputs: int = 2  # 2 = region likelihood + depth (the paper); 1 = depth only (Fig. 4 c)
    widths: tuple[int, ...] = (8, 24, 48, 64)  # encoder widths at 64, 32, 16, 8 px
    region_threshold: float = 0.5  # recall binarises the region at this likelihood
    # psi sees the crop averaged down by this factor and its outputs are resized back
    # (its cost is per layer at that size); 1 is the paper's and the older models'
    stride: int = 1

    def to_dict(self) -> dict:
        return {**asdict(self), "widths": list(self.widths)}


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
