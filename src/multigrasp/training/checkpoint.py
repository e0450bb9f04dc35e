"""Training checkpoints: weights and optimiser state (safetensors) + step and counters
(JSON), each written atomically. Nothing is pickled."""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors.torch import load_file

from multigrasp.files import atomic_write_bytes, atomic_write_json
from multigrasp.models.io import state_bytes


def _flatten_optim(opt: torch.optim.Optimizer):
    sd = opt.state_dict()
    tensors = {f"optim.{pid}.{k}": v for pid, st in sd["state"].items() for k, v in st.items()}
    return tensors, sd["param_groups"]


def _unflatten_optim(tensors: dict, groups: list) -> dict:
    state: dict[int, dict] = {}
    for key, v in tensors.items():
        if key.startswith("optim."):
            _, pid, name = key.split(".", 2)
            state.setdefault(int(pid), {})[name] = v
    return {"state": state, "param_groups": groups}


def exists(path: Path) -> bool:
    return path.with_suffix(".safetensors").exists()


def save_checkpoint(path: Path, model, opt, step: int, extra: dict) -> None:
    """``path``.safetensors (weights, optimiser) and ``path``.json (step, ``extra``)."""
    tensors = {f"model.{k}": v for k, v in model.state_dict().items()}
    opt_t, groups = _flatten_optim(opt)
    tensors.update(opt_t)
    atomic_write_bytes(path.with_suffix(".safetensors"), state_bytes(tensors))
    atomic_write_json(path.with_suffix(".json"), {"step": step, "param_groups": groups, **extra})


def load_checkpoint(path: Path, model, opt, device) -> dict:
    """Load weights (and the optimiser's state when ``opt`` is given); returns the JSON."""
    tensors = load_file(str(path.with_suffix(".safetensors")), device=str(device))
    meta = json.loads(path.with_suffix(".json").read_text())
    model.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
    if opt is not None:
        opt.load_state_dict(_unflatten_optim(tensors, meta["param_groups"]))
    return meta
