"""Every network, declared once: name -> class, config, inputs, outputs, what it needs.

Model directories, ONNX export and both recall backends, the bench, training and the
tests iterate over ``NETWORKS``; adding a network is a model file, an entry here and a
training stage (``training/stages.py``, registered under the same name).

Inputs are named by what they are: ``depth`` is the normalised object image
(B, 1, S, S); ``heatmap`` one grasp-position heatmap per image (B, 1, S, S).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from multigrasp.compat import NETWORKS_ADDED
from multigrasp.errors import MultigraspError
from multigrasp.models.certainty import CertaintyNet
from multigrasp.models.configs import CONFIGS
from multigrasp.models.hand import HandNet
from multigrasp.models.pose import PoseNet
from multigrasp.models.position import PositionNet


@dataclass(frozen=True)
class NetworkSpec:
    """One network: how to build it and what goes in and out of it."""

    name: str
    net: type[nn.Module]
    config: type
    inputs: tuple[str, ...]  # forward's arguments in order, named for ONNX
    outputs: tuple[str, ...]  # ONNX output names, in order
    output_keys: tuple[str, ...] = ()  # the keys of forward's dict output ((): one tensor)
    needs: tuple[str, ...] = ()  # trained networks its training uses (trained before it)

    @property
    def optional(self) -> bool:
        """A model directory may lack it (made before it existed)."""
        return self.name in NETWORKS_ADDED

    def build(self, cfg: dict | None = None) -> nn.Module:
        """A network from its config dict (as stored in model.json; None = defaults)."""
        cfg = dict(cfg or {})
        if "widths" in cfg:
            cfg["widths"] = tuple(cfg["widths"])
        return self.net(self.config(**cfg))

    def example_inputs(self, batch: int = 2, size: int = 64, seed: int = 0):
        """Random inputs of the right shapes: depth ~ N(0, 1), heatmaps ~ U(0, 1)."""
        gen = torch.Generator().manual_seed(seed)
        draw = {"depth": torch.randn, "heatmap": torch.rand}
        return tuple(draw[k](batch, 1, size, size, generator=gen) for k in self.inputs)

    def flatten(self, out) -> dict[str, torch.Tensor]:
        """forward's output as ONNX output name -> tensor, in ``outputs`` order (a
        network configured without one of its outputs leaves that name out)."""
        if not self.output_keys:
            return {self.outputs[0]: out}
        return {n: out[k] for k, n in zip(self.output_keys, self.outputs) if k in out}

    def unflatten(self, named: dict[str, torch.Tensor]):
        """The inverse of ``flatten``: what the torch network would have returned."""
        if not self.output_keys:
            return named[self.outputs[0]]
        return {k: named[n] for k, n in zip(self.output_keys, self.outputs) if n in named}


NETWORKS: dict[str, NetworkSpec] = {
    s.name: s
    for s in (
        NetworkSpec("position", PositionNet, CONFIGS["position"], ("depth",), ("heatmaps",)),
        NetworkSpec(
            "hand",
            HandNet,
            CONFIGS["hand"],
            ("depth", "heatmap"),
            ("region_logit", "hand_depth"),
            output_keys=("region_logit", "depth"),
            needs=("position",),
        ),
        NetworkSpec(
            "certainty",
            CertaintyNet,
            CONFIGS["certainty"],
            ("depth", "heatmap"),
            ("logit",),
            needs=("position",),
        ),
        NetworkSpec(
            "pose",
            PoseNet,
            CONFIGS["pose"],
            ("depth", "heatmap"),
            ("rotation6d", "offset", "joints", "scale"),
            output_keys=("rotation6d", "offset", "joints", "scale"),
            needs=("position",),
        ),
    )
}


def spec(name: str) -> NetworkSpec:
    if name not in NETWORKS:
        raise MultigraspError(f"unknown network {name!r}; known: {', '.join(NETWORKS)}")
    return NETWORKS[name]


def build(name: str, cfg: dict | None = None) -> nn.Module:
    return spec(name).build(cfg)


def required() -> list[str]:
    """The networks every model directory has."""
    return [n for n, s in NETWORKS.items() if not s.optional]


def default_configs() -> dict[str, dict]:
    """Each network's default config as a JSON-able dict."""
    return {n: s.config().to_dict() for n, s in NETWORKS.items()}
