"""Grasping position certainty network Phi: depth image + one heatmap -> graspability
(paper Sec. 2.3, Fig. 5)."""

from __future__ import annotations

import torch
from torch import nn

from multigrasp.models.blocks import Encoder
from multigrasp.models.configs import CertaintyConfig


class CertaintyNet(nn.Module):
    """Phi(x, h): (B, 1, S, S) depth and (B, 1, S, S) heatmap -> (B,) logit of graspability.

    The heatmap's position is kept by pooling the features both globally and weighted
    by the (downsampled) heatmap itself.
    """

    def __init__(self, cfg: CertaintyConfig | None = None):
        super().__init__()
        self.cfg = cfg or CertaintyConfig()
        self.encoder = Encoder(2, tuple(self.cfg.widths))
        c = self.cfg.widths[-1]
        self.head = nn.Sequential(nn.Linear(2 * c, c), nn.ReLU(), nn.Linear(c, 1))

    def forward(self, x: torch.Tensor, heat: torch.Tensor) -> torch.Tensor:
        inp = torch.cat([x, heat], dim=1)
        if self.cfg.stride > 1:
            inp = nn.functional.avg_pool2d(inp, self.cfg.stride)
        f = self.encoder(inp)[-1]  # (B, c, s, s)
        h = nn.functional.adaptive_avg_pool2d(heat, f.shape[-2:])
        h = h / h.flatten(1).sum(1).clamp_min(1e-6)[:, None, None, None]
        local = (f * h).flatten(2).sum(-1)
        return self.head(torch.cat([f.mean((2, 3)), local], dim=1))[:, 0]
