"""The segmenter's network and its file: a small residual U-Net from grid features to
object logits and centre offsets (``frames/segmenter.py`` makes its grid and reads its
votes), stored as ``segmenter.safetensors`` with its config as metadata."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save
from torch import nn

from multigrasp.errors import MultigraspError
from multigrasp.files import atomic_write_bytes
from multigrasp.models.blocks import ResUNet
from multigrasp.models.configs import SegmenterConfig

FILE = "segmenter.safetensors"
ONNX_FILE = "segmenter.onnx"  # the same network for ONNX Runtime (multigrasp export --onnx)
FORMAT = "multigrasp-segmenter"
VERSION = 1
OFFSET_UNIT = 16.0  # the network's offsets are in units of this many cells
INPUTS = 4  # height, the finder's object mask, relative depth, valid


class SegmenterError(MultigraspError):
    """A segmenter file that cannot be used; the message says why and what to do."""


class SegmenterNet(nn.Module):
    """(B, INPUTS, H, W) grid features -> (B, 3, H, W): object logit, offset to the object's
    centre (u, v) in ``OFFSET_UNIT`` cells."""

    def __init__(self, cfg: SegmenterConfig | None = None):
        super().__init__()
        self.cfg = cfg or SegmenterConfig()
        self.net = ResUNet(INPUTS, 3, tuple(self.cfg.widths))

    @property
    def multiple(self) -> int:
        """Grid sizes that are a multiple of this keep the stages' cells aligned."""
        return 2 ** (len(self.cfg.widths) - 1)

    def round_up(self, n: int) -> int:
        """The smallest multiple of ``multiple`` that is at least ``n``."""
        return -(-n // self.multiple) * self.multiple

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def save_segmenter(path: str | Path, net: SegmenterNet, info: dict | None = None) -> Path:
    """Write ``net`` as ``path`` (a ``.safetensors`` file) atomically, its config and
    ``info`` as metadata."""
    meta = {
        "format": FORMAT,
        "version": str(VERSION),
        "config": json.dumps(net.cfg.to_dict()),
        "info": json.dumps(info or {}),
    }
    tensors = {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}
    atomic_write_bytes(Path(path), save(tensors, metadata=meta))
    return Path(path)


def read_segmenter(path: str | Path) -> SegmenterNet:
    """The network of a file ``save_segmenter`` wrote, as trained (batch norm unfolded:
    to fine-tune it). Raises SegmenterError with advice for a missing, corrupt or
    foreign file."""
    path = Path(path)
    advice = "train one with multigrasp train-segmenter, or recall without it (--segmenter off)"
    if not path.exists():
        raise SegmenterError(f"no segmenter at {path}; {advice}")
    try:
        with safe_open(str(path), "pt") as f:
            meta = f.metadata() or {}
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as e:
        raise SegmenterError(f"{path} is not a readable segmenter ({e}); {advice}") from None
    if meta.get("format") != FORMAT or meta.get("version") != str(VERSION):
        raise SegmenterError(
            f"{path} is not a version-{VERSION} {FORMAT} file (format {meta.get('format')!r},"
            f" version {meta.get('version')!r}); {advice}"
        )
    cfg = json.loads(meta["config"])
    net = SegmenterNet(SegmenterConfig(widths=tuple(cfg["widths"])))
    try:
        net.load_state_dict(tensors)
    except RuntimeError as e:
        raise SegmenterError(f"{path}: its weights do not fit its config ({e}); {advice}") from None
    return net
