"""Grasping position network phi: object depth image -> C heatmaps (paper Sec. 2.1)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn

from multigrasp.models.blocks import ResUNet


@dataclass
class PositionConfig:
    channels: int = 3  # C, heatmap channels = grasping methods recalled (the paper: 3)
    widths: tuple[int, ...] = (8, 24, 48, 64)  # encoder widths at 64, 32, 16, 8 px
    init_bias: float = -4.0  # output bias: heatmaps start near 0, not at the 0.5 trap
    head_init_std: float = 1.0  # large random output weights: channels start unlike each
    # other, so Eq. 2 hands different modes to different channels (symmetry breaking)

    def to_dict(self) -> dict:
        return {**asdict(self), "widths": list(self.widths)}


class PositionNet(nn.Module):
    """phi(x): (B, 1, S, S) normalised depth -> (B, C, S, S) heatmaps in (0, 1)."""

    def __init__(self, cfg: PositionConfig | None = None):
        super().__init__()
        self.cfg = cfg or PositionConfig()
        self.net = ResUNet(1, self.cfg.channels, tuple(self.cfg.widths))
        nn.init.normal_(self.net.head.weight, std=self.cfg.head_init_std)
        nn.init.constant_(self.net.head.bias, self.cfg.init_bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.net(x))
