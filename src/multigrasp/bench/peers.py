"""Two published grasp networks, built from the architectures their papers give, so the
bench times multigrasp beside them in the same process (their weights do not matter for
speed: they are initialised at random and never trained here).

- GG-CNN (Morrison, Corke, Leitner, RSS 2018, "Closing the Loop for Robotic Grasping"):
  a 300 x 300 depth image; convolutions of 32, 16, 8 filters (9x9 / 3, 5x5 / 2, 3x3 / 2)
  and transposed convolutions back (8, 16, 32: 3x3 / 2, 5x5 / 2, 9x9 / 3), ReLU; four
  2 x 2 output maps (quality, cos 2 theta, sin 2 theta, width).
- GR-ConvNet (Kumra, Joshi, Sahin, IROS 2020, "Antipodal Robotic Grasping using
  Generative Residual Convolutional Neural Network"): a 224 x 224 RGB-D image (4
  channels); convolutions 9x9 32, 4x4 / 2 64, 4x4 / 2 128 with batch norm, five residual
  blocks of 128, transposed convolutions 4x4 / 2 64, 4x4 / 2 32, 9x9 32, and the same
  four output maps.
"""

from __future__ import annotations

import torch
from torch import nn


class GGCNN(nn.Module):
    def __init__(self):
        super().__init__()
        f, k, st = (32, 16, 8, 8, 16, 32), (9, 5, 3, 3, 5, 9), (3, 2, 2, 2, 2, 3)
        self.body = nn.Sequential(
            nn.Conv2d(1, f[0], k[0], st[0], padding=3),
            nn.ReLU(),
            nn.Conv2d(f[0], f[1], k[1], st[1], padding=2),
            nn.ReLU(),
            nn.Conv2d(f[1], f[2], k[2], st[2], padding=1),
            nn.ReLU(),
            nn.ConvTranspose2d(f[2], f[3], k[3], st[3], padding=1, output_padding=1),
            nn.ReLU(),
            nn.ConvTranspose2d(f[3], f[4], k[4], st[4], padding=2, output_padding=1),
            nn.ReLU(),
            nn.ConvTranspose2d(f[4], f[5], k[5], st[5], padding=3, output_padding=1),
            nn.ReLU(),
        )
        self.heads = nn.ModuleList(nn.Conv2d(f[5], 1, 2) for _ in range(4))

    def forward(self, x):
        y = self.body(x)
        return [h(y) for h in self.heads]


class _Residual(nn.Module):
    def __init__(self, c: int):
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(c, c, 3, padding=1),
            nn.BatchNorm2d(c),
            nn.ReLU(),
            nn.Conv2d(c, c, 3, padding=1),
            nn.BatchNorm2d(c),
        )

    def forward(self, x):
        return x + self.body(x)


def _conv(c_in, c_out, k, s, p, transposed=False, out_pad=0):
    conv = (
        nn.ConvTranspose2d(c_in, c_out, k, s, p, output_padding=out_pad)
        if transposed
        else nn.Conv2d(c_in, c_out, k, s, p)
    )
    return nn.Sequential(conv, nn.BatchNorm2d(c_out), nn.ReLU())


class GRConvNet(nn.Module):
    def __init__(self, channels: int = 4):
        super().__init__()
        self.body = nn.Sequential(
            _conv(channels, 32, 9, 1, 4),
            _conv(32, 64, 4, 2, 1),
            _conv(64, 128, 4, 2, 1),
            *(_Residual(128) for _ in range(5)),
            _conv(128, 64, 4, 2, 1, transposed=True, out_pad=1),
            _conv(64, 32, 4, 2, 2, transposed=True, out_pad=1),
            nn.ConvTranspose2d(32, 32, 9, 1, 4),
        )
        self.heads = nn.ModuleList(nn.Conv2d(32, 1, 2) for _ in range(4))

    def forward(self, x):
        y = self.body(x)
        return [h(y) for h in self.heads]


# name -> (network, its input shape as the paper gives it)
PEERS = {
    "GG-CNN (Morrison et al. 2018)": (GGCNN, (1, 1, 300, 300)),
    "GR-ConvNet (Kumra et al. 2020)": (GRConvNet, (1, 4, 224, 224)),
}


def peer_networks() -> dict[str, tuple[nn.Module, torch.Tensor]]:
    """Each peer in eval mode with a random input of its published size."""
    gen = torch.Generator().manual_seed(0)
    return {
        name: (make().eval(), torch.randn(*shape, generator=gen))
        for name, (make, shape) in PEERS.items()
    }
