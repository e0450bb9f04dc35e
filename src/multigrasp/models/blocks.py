"""Building blocks shared by the networks: residual blocks, a residual U-Net, FLOPs."""

from __future__ import annotations

import itertools

import torch
from torch import nn
from torch.nn import functional as F
from torch.nn.utils.fusion import fuse_conv_bn_eval


class ResBlock(nn.Module):
    """Two 3x3 convolutions with batch norm and an identity (or 1x1) shortcut."""

    def __init__(self, c_in: int, c_out: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.skip = (
            nn.Identity()
            if stride == 1 and c_in == c_out
            else nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))
        )

    def forward(self, x):
        h = F.relu(self.bn1(self.conv1(x)))
        return F.relu(self.bn2(self.conv2(h)) + self.skip(x))


class Encoder(nn.Module):
    """A stem and one strided residual stage per width; returns every stage's features."""

    def __init__(self, c_in: int, widths: tuple[int, ...]):
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(c_in, widths[0], 3, 1, 1, bias=False), nn.BatchNorm2d(widths[0]), nn.ReLU()
        )
        self.stages = nn.ModuleList(
            [ResBlock(widths[0], widths[0])]
            + [ResBlock(a, b, stride=2) for a, b in itertools.pairwise(widths)]
        )

    def forward(self, x) -> list[torch.Tensor]:
        feats, h = [], self.stem(x)
        for stage in self.stages:
            h = stage(h)
            feats.append(h)
        return feats


class ResUNet(nn.Module):
    """Residual encoder-decoder with skip connections (lightweight, after ResNet)."""

    def __init__(self, c_in: int, c_out: int, widths: tuple[int, ...]):
        super().__init__()
        self.encoder = Encoder(c_in, widths)
        self.bottleneck = ResBlock(widths[-1], widths[-1])
        self.up = nn.ModuleList([ResBlock(a + b, b) for a, b in zip(widths[:0:-1], widths[-2::-1])])
        self.head = nn.Conv2d(widths[0], c_out, 1)

    def forward(self, x):
        feats = self.encoder(x)
        h = self.bottleneck(feats[-1])
        for block, skip in zip(self.up, feats[-2::-1]):
            h = F.interpolate(h, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            h = block(torch.cat([h, skip], dim=1))
        return self.head(h)


def fold_batch_norm(model: nn.Module) -> nn.Module:
    """Fold every eval-mode batch norm into the convolution before it (in place): the same
    function with one layer fewer each, for inference only (the statistics are frozen)."""
    model.eval()
    for m in list(model.modules()):
        if isinstance(m, ResBlock) and isinstance(m.bn1, nn.BatchNorm2d):
            m.conv1, m.bn1 = fuse_conv_bn_eval(m.conv1, m.bn1), nn.Identity()
            m.conv2, m.bn2 = fuse_conv_bn_eval(m.conv2, m.bn2), nn.Identity()
        elif isinstance(m, nn.Sequential):
            for i in range(len(m) - 1):
                if isinstance(m[i], nn.Conv2d) and isinstance(m[i + 1], nn.BatchNorm2d):
                    m[i], m[i + 1] = fuse_conv_bn_eval(m[i], m[i + 1]), nn.Identity()
    return model


def for_inference(model: nn.Module) -> nn.Module:
    """Batch norm folded and channels-last weights: the layout oneDNN runs fastest on CPU
    (about 2 x on these small networks, measured by ``multigrasp bench``)."""
    return fold_batch_norm(model).to(memory_format=torch.channels_last)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def count_flops(model: nn.Module, *inputs: torch.Tensor) -> int:
    """Multiply-accumulates x 2 of the convolutions and linear layers for one forward pass."""
    total = 0

    def conv_hook(m, _inp, out):
        nonlocal total
        k = m.kernel_size[0] * m.kernel_size[1] * (m.in_channels // m.groups)
        total += 2 * out.numel() * k

    def linear_hook(m, _inp, out):
        nonlocal total
        total += 2 * out.numel() * m.in_features

    hooks = [
        m.register_forward_hook(conv_hook if isinstance(m, nn.Conv2d) else linear_hook)
        for m in model.modules()
        if isinstance(m, nn.Conv2d | nn.Linear)
    ]
    was_training = model.training
    model.eval()
    with torch.no_grad():
        model(*inputs)
    model.train(was_training)
    for h in hooks:
        h.remove()
    return total
