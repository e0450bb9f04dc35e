"""Model directories: ``model.safetensors`` (every network) + ``model.json``.

Nothing is unpickled: weights are safetensors, everything else is JSON. This module is
the only one that reads or writes ``model.json``.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import torch
from safetensors.torch import load_file, save

from multigrasp import __version__, compat
from multigrasp.errors import MultigraspError
from multigrasp.files import atomic_write_bytes, atomic_write_json, check_header, read_json
from multigrasp.models.normalise import InputNorm
from multigrasp.models.registry import NETWORKS, build, required

MODEL_FORMAT = "multigrasp-model"
MODEL_VERSION = 1
_ADVICE = "retrain it with multigrasp train, or install the version that made it"


class ModelError(MultigraspError):
    """A model directory that cannot be loaded; the message says why and what to do."""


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


def read_model_json(path: str | Path) -> dict:
    """A model directory's (or ONNX export's) ``model.json``, its format and version
    checked, with ``norm`` as an InputNorm. Raises ModelError with advice."""
    mj = Path(path) / "model.json"
    if not mj.exists():
        raise ModelError(
            f"{path} is not a model directory (needs model.json and "
            "model.safetensors, written by multigrasp train)"
        )
    meta = read_json(mj, ModelError)
    if not isinstance(meta, dict):
        raise ModelError(f"{mj}: expected a JSON object, got {type(meta).__name__}")
    check_header(meta, mj, MODEL_FORMAT, MODEL_VERSION, ModelError, _ADVICE)
    nets = meta.get("networks")
    if not isinstance(nets, dict) or not all(isinstance(c, dict) for c in nets.values()):
        raise ModelError(f"{mj}: 'networks' must map each network's name to its config")
    meta["networks"] = nets = {n: compat.network_config(n, c) for n, c in nets.items()}
    unknown = [n for n in nets if n not in NETWORKS]
    missing = [n for n in required() if n not in nets]
    if unknown or missing:
        raise ModelError(
            f"{mj}: networks {sorted(nets)}; expected {list(NETWORKS)} (optional: "
            f"{[n for n in NETWORKS if n not in required()]}) "
            f"(missing {missing}, unknown {unknown}); {_ADVICE}"
        )
    t = meta.get("certainty_threshold")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 < t < 1:
        raise ModelError(
            f"{mj}: certainty_threshold {t!r} must be a number between 0 and 1 "
            "(multigrasp eval --write-threshold --model DIR chooses one)"
        )
    meta["norm"] = _norm(meta.get("norm", {}), mj)
    _check_crop(meta.get("dataset_config", {}), mj)
    return meta


def _check_crop(cfg, where) -> None:
    """The crop a model was trained on (``dataset_config``), where model.json gives it: a
    whole number of pixels of at least 8 and a positive size in metres."""
    if not isinstance(cfg, dict):
        raise ModelError(f"{where}: 'dataset_config' must be a JSON object")
    px, m = cfg.get("crop_px", 64), cfg.get("crop_size_m", 0.32)
    if isinstance(px, bool) or not isinstance(px, int) or px < 8:
        raise ModelError(f"{where}: dataset_config.crop_px {px!r} must be a whole number >= 8")
    if isinstance(m, bool) or not isinstance(m, (int, float)) or not (math.isfinite(m) and m > 0):
        raise ModelError(f"{where}: dataset_config.crop_size_m {m!r} must be a positive number")


def _norm(d, where) -> InputNorm:
    """The input normalisation of model.json, checked."""
    try:
        norm = InputNorm(**d)
    except TypeError as e:
        raise ModelError(f"{where}: 'norm' {d!r} is not an input normalisation ({e})") from e
    ok = all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0
        for v in (norm.scale_mm, norm.clip, norm.centre_px)
    )
    if not ok:
        raise ModelError(f"{where}: 'norm' {d} needs positive scale_mm, clip and centre_px")
    return norm


def build_checked(name: str, cfg: dict, where) -> torch.nn.Module:
    """A network from its model.json config; a config it does not take is a ModelError."""
    spec = NETWORKS[name]
    try:
        net = build(name, cfg)
        with torch.no_grad():  # the config runs: a stride or width it cannot take shows here
            spec.flatten(net.eval()(*spec.example_inputs(1)))
        return net
    # a config the network's layers cannot take fails inside torch or the config's
    # checks, each in its own way: every one of them is a config this version cannot build
    except (
        TypeError,
        ValueError,
        IndexError,
        KeyError,
        AttributeError,
        RuntimeError,
        OverflowError,
    ) as e:
        raise ModelError(
            f"{where}: the {name} config {cfg} is not one this version builds ({e})"
        ) from e


def load_model_dir(path: str | Path, device: str = "cpu"):
    """-> (dict of eval-mode networks, model.json dict). Raises ModelError with advice."""
    path = Path(path)
    mw = path / "model.safetensors"
    if not mw.exists():
        raise ModelError(
            f"{path} is not a model directory (needs model.json and "
            "model.safetensors, written by multigrasp train)"
        )
    meta = read_model_json(path)
    try:
        tensors = load_file(str(mw), device=device)
    except Exception as e:  # safetensors raises its own error types
        raise ModelError(
            f"{mw} is not a readable safetensors file ({e}); copy it again from the run "
            "that made it (RUN/model), or retrain"
        ) from e
    bad = [k for k, v in tensors.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise ModelError(f"{mw}: weights {bad[:3]} hold NaN or infinity; retrain the model")
    nets = {}
    for name, cfg in meta["networks"].items():
        net = build_checked(name, cfg, path / "model.json")
        sub = {k[len(name) + 1 :]: v for k, v in tensors.items() if k.startswith(name + ".")}
        _check_shapes(net, sub, name, mw)
        try:
            net.load_state_dict(sub)
        except RuntimeError as e:
            raise ModelError(f"{mw}: weights of {name} do not match its config ({e})") from e
        nets[name] = net.to(device).eval()
    return nets, meta


def _check_shapes(net: torch.nn.Module, tensors: dict, name: str, mw: Path) -> None:
    """The tensors of one network have the names and shapes its model.json config builds;
    else a ModelError that says how many differ, with the first of them."""
    want = {k: tuple(v.shape) for k, v in net.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in tensors.items()}
    # batch norm fills in a missing step counter itself (models saved before it had one)
    missing = [k for k in want if k not in got and not k.endswith("num_batches_tracked")]
    extra = [k for k in got if k not in want]
    differ = [k for k in want if k in got and got[k] != want[k]]
    if not (missing or extra or differ):
        return
    what = []
    if missing:
        what.append(f"{len(missing)} missing (e.g. {name}.{missing[0]})")
    if extra:
        what.append(f"{len(extra)} that no {name} network has (e.g. {name}.{extra[0]})")
    if differ:
        k = differ[0]
        what.append(
            f"{len(differ)} of another shape (e.g. {name}.{k}: {got[k]} in the file, "
            f"{want[k]} for the config)"
        )
    raise ModelError(
        f"{mw}: the {name} weights do not fit the {name} config in model.json: "
        + "; ".join(what)
        + ". The two files come from different models: copy both from the same run"
    )


def set_threshold(path: str | Path, threshold: float) -> Path:
    """Store a new certainty threshold in a model directory's ``model.json``."""
    meta = read_model_json(path)
    meta["norm"] = meta["norm"].to_dict()
    meta["certainty_threshold"] = float(threshold)
    out = Path(path) / "model.json"
    atomic_write_json(out, meta)
    return out


def model_identity(path: str | Path, backend: str, meta: dict) -> dict:
    """What identifies a model in results: its path, the sha256 of its weight files, its
    certainty threshold, the backend and this package's version."""
    path = Path(path)
    names = [f"{n}.onnx" for n in meta["networks"]] if backend == "onnx" else ["model.safetensors"]
    files = [path / n for n in names]
    h = hashlib.sha256()
    for f in files:
        h.update(f.read_bytes())
    return {
        "path": str(path),
        "weights_sha256": h.hexdigest(),
        "certainty_threshold": float(meta["certainty_threshold"]),
        "backend": backend,
        "multigrasp": __version__,
    }


__all__ = ["ModelError", "build", "load_model_dir", "read_model_json", "save_model_dir"]
