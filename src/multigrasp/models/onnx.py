"""ONNX export of the networks, and an ONNX Runtime backend for recall.

``multigrasp export --onnx DIR`` writes one ``NAME.onnx`` per network of the registry
(batch dimension dynamic) and a copy of ``model.json``; ``--onnx`` the model directory
itself puts them beside its weights, as the shipped model has them. Recall runs them with
ONNX Runtime (``--backend onnx``, or ``auto`` where they exist). Exporting needs the
``onnx`` extra (``pip install multigrasp[onnx]``); running them only ``onnxruntime``.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import logging
import shutil
import warnings
from pathlib import Path

import numpy as np
import torch

from multigrasp.assets import SHIPPED_MODEL
from multigrasp.files import atomic_write_json, check_header, read_json
from multigrasp.models.blocks import for_inference
from multigrasp.models.io import ModelError, build_checked, load_model_dir, read_model_json
from multigrasp.models.registry import NETWORKS, NetworkSpec
from multigrasp.models.segmenter import FILE as SEGMENTER_FILE
from multigrasp.models.segmenter import INPUTS as SEGMENTER_INPUTS
from multigrasp.models.segmenter import ONNX_FILE as SEGMENTER_ONNX
from multigrasp.models.segmenter import read_segmenter

MANIFEST = "onnx.json"  # which ONNX files, exported from which weights
MANIFEST_FORMAT = "multigrasp-onnx"
MANIFEST_VERSION = 1


class _Flat(torch.nn.Module):
    """A network's output as the tuple ONNX exports."""

    def __init__(self, net, spec: NetworkSpec):
        super().__init__()
        self.net, self.spec = net, spec

    def forward(self, *inputs):
        return tuple(self.spec.flatten(self.net(*inputs)).values())


def export_onnx(model_dir: str | Path | None, out: str | Path) -> Path:
    """Write the networks of a model directory (None = the shipped one) as ONNX files
    into ``out`` (the model directory itself, or a new one that gets its model.json)."""
    src = Path(model_dir) if model_dir else SHIPPED_MODEL
    out = Path(out)
    weights = out / "model.safetensors"
    if weights.exists() and sha256(weights) != sha256(src / "model.safetensors"):
        raise ModelError(
            f"{out} holds another model's weights: exporting {src} there would leave its "
            f"ONNX files and model.json beside other weights; give --model {out} to export "
            "that model, or an empty directory"
        )
    nets, _ = load_model_dir(src)
    out.mkdir(parents=True, exist_ok=True)
    batch = torch.export.Dim("batch")
    with _quiet_exporter():
        for name, net in nets.items():
            _export_one(net.eval(), NETWORKS[name], out / f"{name}.onnx", batch)
    if (out / "model.json").resolve() != (src / "model.json").resolve():
        shutil.copy(src / "model.json", out / "model.json")
        if (src / SEGMENTER_FILE).exists():  # recall's "auto" segmenter goes along
            shutil.copy(src / SEGMENTER_FILE, out / SEGMENTER_FILE)
    manifest = {
        "format": MANIFEST_FORMAT,
        "version": MANIFEST_VERSION,
        "weights_sha256": sha256(src / "model.safetensors"),
        "networks": {n: sha256(out / f"{n}.onnx") for n in nets},
    }
    if (out / SEGMENTER_FILE).exists():
        with _quiet_exporter():
            net = for_inference(read_segmenter(out / SEGMENTER_FILE))
            _export_segmenter(net, out / SEGMENTER_ONNX)
        manifest["segmenter"] = {
            "onnx_sha256": sha256(out / SEGMENTER_ONNX),
            "weights_sha256": sha256(out / SEGMENTER_FILE),
        }
    atomic_write_json(out / MANIFEST, manifest)
    return out


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def check_manifest(d: Path) -> None:
    """The ONNX files of ``d`` are the ones its manifest lists, exported from the weights
    beside them (when there are any): else a ModelError, so that ONNX Runtime never runs
    networks other than the model's."""
    path = d / MANIFEST
    if not path.exists():
        raise ModelError(f"{d} has no {MANIFEST}; run multigrasp export --onnx {d} again")
    m = check_header(
        read_json(path, ModelError),
        path,
        MANIFEST_FORMAT,
        MANIFEST_VERSION,
        ModelError,
        f"run multigrasp export --onnx {d} again",
    )
    try:
        changed = [n for n, h in m["networks"].items() if sha256(d / f"{n}.onnx") != h]
        weights = d / "model.safetensors"
        stale = weights.exists() and sha256(weights) != m["weights_sha256"]
    except (KeyError, TypeError) as e:
        raise ModelError(f"{path} is not an ONNX manifest ({e})") from e
    if changed or stale:
        what = f"{changed} changed since the export" if changed else "exported from other weights"
        raise ModelError(
            f"{d}: the ONNX files are {what}; run multigrasp export --onnx {d} again, "
            "or use --backend torch"
        )


@contextlib.contextmanager
def _quiet_exporter():
    """The exporter's notes (torchvision absent, deprecations, axis renames) are not the
    user's business: silenced while exporting, errors still raised."""
    logger = logging.getLogger("torch.onnx")
    level = logger.level
    logger.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        logger.setLevel(level)


def _export_one(net, spec: NetworkSpec, path: Path, batch) -> None:
    """One network as ONNX, its batch dimension dynamic."""
    args = spec.example_inputs()
    torch.onnx.export(
        _Flat(net, spec).eval(),
        args,
        str(path),
        input_names=list(spec.inputs),
        output_names=list(spec.flatten(net(*args))),
        dynamic_shapes=(tuple({0: batch} for _ in spec.inputs),),  # forward(*inputs)
        external_data=False,  # one self-contained file per network
        verbose=False,
    )


def _export_segmenter(net, path: Path) -> None:
    """The segmenter as ONNX, its grid's height and width dynamic (every frame's differ)."""
    dims = {
        2: torch.export.Dim("rows", min=8, max=4096),
        3: torch.export.Dim("cols", min=8, max=4096),
    }
    torch.onnx.export(
        net.eval(),
        (torch.zeros(1, SEGMENTER_INPUTS, 96, 120),),
        str(path),
        input_names=["grid"],
        output_names=["out"],
        dynamic_shapes=(dims,),
        external_data=False,
        verbose=False,
    )


def onnx_segmenter(weights: Path, threads: int | None = None):
    """An ONNX Runtime session of the segmenter ``weights`` (a ``segmenter.safetensors``),
    or None where ONNX Runtime is missing or the directory has no ``segmenter.onnx``
    exported from those weights (its manifest says which): recall then runs it in torch."""
    d = Path(weights).parent
    onnx_path, manifest = d / SEGMENTER_ONNX, d / MANIFEST
    if importlib.util.find_spec("onnxruntime") is None or not onnx_path.exists():
        return None
    try:
        entry = read_json(manifest, ModelError).get("segmenter") or {}
    except ModelError:
        return None
    if entry.get("weights_sha256") != sha256(weights) or entry.get("onnx_sha256") != sha256(
        onnx_path
    ):
        return None  # exported from other weights, or changed since
    return _session(onnx_path, threads)


def _session(path: Path, threads: int | None):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    if threads:
        opts.intra_op_num_threads = threads
    # idle threads sleep instead of spinning: recall interleaves its sessions (the
    # networks', the segmenter's) and torch's own thread pool, which spinning workers
    # would starve
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])


class OnnxNet:
    """An ONNX Runtime session that recall can call like the torch network it replaces."""

    def __init__(self, path: Path, spec: NetworkSpec, cfg, threads: int | None = None):
        self.session = _session(path, threads)
        self.spec, self.cfg = spec, cfg
        self.output_names = [o.name for o in self.session.get_outputs()]

    def __call__(self, *inputs: torch.Tensor):
        feed = {
            k: v.detach().cpu().numpy().astype(np.float32) for k, v in zip(self.spec.inputs, inputs)
        }
        outs = self.session.run(None, feed)
        return self.spec.unflatten(
            {n: torch.from_numpy(o) for n, o in zip(self.output_names, outs)}
        )


def onnx_ready(model_dir: Path) -> bool:
    """Whether ONNX Runtime is installed and ``model_dir`` holds every network of its
    model.json as ONNX."""
    if importlib.util.find_spec("onnxruntime") is None:
        return False
    d = Path(model_dir)
    if not (d / MANIFEST).exists():
        return False
    try:
        names = read_model_json(d)["networks"]
    except ModelError:
        return False
    return all((d / f"{n}.onnx").exists() for n in names)


def load_onnx_nets(onnx_dir: str | Path, threads: int | None = None):
    """-> (networks as OnnxNet, model.json) from an ``export --onnx`` directory."""
    d = Path(onnx_dir)
    if not (d / "model.json").exists():
        raise ModelError(
            f"{d} is not an ONNX export (no model.json); run multigrasp export --onnx DIR first"
        )
    meta = read_model_json(d)
    missing = [n for n in meta["networks"] if not (d / f"{n}.onnx").exists()]
    if missing:
        raise ModelError(
            f"{d} is not an ONNX export (missing {missing}); run multigrasp export --onnx DIR first"
        )
    # the weights beside the ONNX files, read and matched to model.json's networks: a
    # broken or foreign model.safetensors is named as such, not as a stale export
    weights = d / "model.safetensors"
    built = load_model_dir(d)[0] if weights.exists() else {}
    check_manifest(d)
    nets = {}
    for n, cfg in meta["networks"].items():
        net = built.get(n) or build_checked(n, cfg, d / "model.json").eval()
        nets[n] = OnnxNet(d / f"{n}.onnx", NETWORKS[n], net.cfg, threads)
        _check_session(nets[n], net, n, d)
    return nets, meta


def _check_session(onnx: OnnxNet, net, name: str, d: Path) -> None:
    """An ONNX session takes the inputs and gives the outputs (names, and sizes apart
    from the batch) of the network model.json describes; else a ModelError naming both."""
    spec = NETWORKS[name]
    with torch.no_grad():
        want = {
            k: tuple(v.shape[1:]) for k, v in spec.flatten(net(*spec.example_inputs(1))).items()
        }
    ins = [i.name for i in onnx.session.get_inputs()]
    outs = {o.name: tuple(o.shape[1:]) for o in onnx.session.get_outputs()}
    fits = set(outs) == set(want) and all(
        len(outs[k]) == len(want[k])
        and all(not isinstance(a, int) or a == b for a, b in zip(outs[k], want[k]))
        for k in want
    )
    if ins != list(spec.inputs) or not fits:
        raise ModelError(
            f"{d / (name + '.onnx')} takes {ins} and gives {outs}, but the {name} network "
            f"that {d / 'model.json'} describes takes {list(spec.inputs)} and gives {want}; "
            f"run multigrasp export --onnx {d} again, or use --backend torch"
        )
