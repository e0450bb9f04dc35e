"""Grasping position network phi: object depth image -> C heatmaps (paper Sec. 2.1)."""

from __future__ import annotations

import torch
from torch import nn

from multigrasp.models.blocks import ResUNet
from multigrasp.models.configs import PositionConfig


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
