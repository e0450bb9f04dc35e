"""Training checkpoints: one safetensors file per checkpoint holding the weights, the
optimiser's state and, in its metadata, the step and counters as JSON. One file written
atomically, so a kill can never pair new weights with an old step. Nothing is pickled.
(Checkpoints of earlier versions kept the JSON beside the weights; they still load.)"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from safetensors import safe_open

from multigrasp.errors import MultigraspError
from multigrasp.files import atomic_write_bytes
from multigrasp.models.io import state_bytes

META_KEY = "multigrasp_checkpoint"


class CheckpointError(MultigraspError):
    """A checkpoint that cannot be read."""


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
    """``path``.safetensors: weights, optimiser state, and {step, param_groups, extra}."""
    tensors = {f"model.{k}": v for k, v in model.state_dict().items()}
    opt_t, groups = _flatten_optim(opt)
    tensors.update(opt_t)
    meta = json.dumps({"step": step, "param_groups": groups, **extra}, sort_keys=True)
    atomic_write_bytes(path.with_suffix(".safetensors"), state_bytes(tensors, {META_KEY: meta}))
    path.with_suffix(".json").unlink(missing_ok=True)  # an earlier version's side file


def load_checkpoint(path: Path, model, opt, device) -> dict:
    """Load weights (and the optimiser's state when ``opt`` is given); returns the JSON."""
    f = path.with_suffix(".safetensors")
    advice = (
        f"delete {f} to train this network again from its start "
        "(the other networks' checkpoints are kept)"
    )
    try:
        with safe_open(str(f), framework="pt", device=str(device)) as st:
            meta = st.metadata() or {}
            tensors = {k: st.get_tensor(k) for k in st.keys()}
        meta = json.loads(meta[META_KEY]) if META_KEY in meta else _side_json(path)
        model.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
        if opt is not None:
            opt.load_state_dict(_unflatten_optim(tensors, meta["param_groups"]))
    except CheckpointError:
        raise
    except Exception as e:  # safetensors, JSON and torch each raise their own types
        raise CheckpointError(f"{f} is not a readable checkpoint ({e}); {advice}") from e
    return meta


def _side_json(path: Path) -> dict:
    side = path.with_suffix(".json")
    if not side.exists():
        raise CheckpointError(f"{path}.safetensors has no step record (no {side})")
    return json.loads(side.read_text())
