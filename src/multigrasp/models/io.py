"""Model directories: ``model.safetensors`` (all three networks) + ``model.json``.

Nothing is unpickled: weights are safetensors, everything else is JSON.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors.torch import load_file, save

from multigrasp import __version__
from multigrasp.data.format import atomic_write_bytes, atomic_write_json
from multigrasp.models.certainty import CertaintyConfig, CertaintyNet
from multigrasp.models.hand import HandConfig, HandNet
from multigrasp.models.normalise import InputNorm
from multigrasp.models.position import PositionConfig, PositionNet

MODEL_FORMAT = "multigrasp-model"
MODEL_VERSION = 1
NETWORKS = ("position", "hand", "certainty")


class ModelError(ValueError):
    """A model directory that cannot be loaded; the message says why and what to do."""


def build(name: str, cfg: dict | None = None) -> torch.nn.Module:
    cfg = dict(cfg or {})
    if "widths" in cfg:
        cfg["widths"] = tuple(cfg["widths"])
    if name == "position":
        return PositionNet(PositionConfig(**cfg))
    if name == "hand":
        return HandNet(HandConfig(**cfg))
    if name == "certainty":
        return CertaintyNet(CertaintyConfig(**cfg))
    raise ValueError(f"unknown network {name!r}")


def state_bytes(tensors: dict[str, torch.Tensor], meta: dict[str, str] | None = None) -> bytes:
    return save({k: v.detach().cpu().contiguous() for k, v in tensors.items()}, metadata=meta)


def save_model_dir(path: str | Path, nets: dict[str, torch.nn.Module], info: dict) -> Path:
    """Write ``model.safetensors`` and ``model.json`` atomically into ``path``."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    tensors = {f"{n}.{k}": v for n, m in nets.items() for k, v in m.state_dict().items()}
    atomic_write_bytes(path / "model.safetensors", state_bytes(tensors))
    meta = {
        "format": MODEL_FORMAT,
        "version": MODEL_VERSION,
        "package_version": __version__,
        "networks": {n: m.cfg.to_dict() for n, m in nets.items()},
        **info,
    }
    atomic_write_json(path / "model.json", meta)
    return path


def load_model_dir(path: str | Path, device: str = "cpu"):
    """-> (dict of eval-mode networks, model.json dict). Raises ModelError with advice."""
    path = Path(path)
    mj, mw = path / "model.json", path / "model.safetensors"
    if not mj.exists() or not mw.exists():
        raise ModelError(
            f"{path} is not a model directory (needs model.json and "
            "model.safetensors, written by multigrasp train)"
        )
    try:
        meta = json.loads(mj.read_text())
    except json.JSONDecodeError as e:
        raise ModelError(f"{mj} is not valid JSON ({e})") from e
    if meta.get("format") != MODEL_FORMAT:
        raise ModelError(f"{mj}: format {meta.get('format')!r}, expected {MODEL_FORMAT!r}")
    if meta.get("version") != MODEL_VERSION:
        raise ModelError(
            f"{path} is a version {meta.get('version')} model (multigrasp "
            f"{meta.get('package_version')}); this multigrasp {__version__} reads version "
            f"{MODEL_VERSION}: retrain it with multigrasp train, or install the version that "
            "made it"
        )
    try:
        tensors = load_file(str(mw), device=device)
    except Exception as e:  # safetensors raises its own error types
        raise ModelError(f"{mw} is not a readable safetensors file ({e})") from e
    nets = {}
    for name, cfg in meta["networks"].items():
        net = build(name, cfg)
        sub = {k[len(name) + 1 :]: v for k, v in tensors.items() if k.startswith(name + ".")}
        try:
            net.load_state_dict(sub)
        except RuntimeError as e:
            raise ModelError(f"{mw}: weights of {name} do not match its config ({e})") from e
        nets[name] = net.to(device).eval()
    meta["norm"] = InputNorm(**meta.get("norm", {}))
    return nets, meta


__all__ = ["ModelError", "build", "load_model_dir", "save_model_dir"]
