"""ONNX export of the three networks, and an ONNX Runtime backend for recall.

``multigrasp export --onnx DIR`` writes ``position.onnx``, ``hand.onnx``,
``certainty.onnx`` (batch dimension dynamic) and a copy of ``model.json``; recall with
``--backend onnx`` runs them with ONNX Runtime. Needs the ``onnx`` extra
(``pip install multigrasp[onnx]``).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import torch

from multigrasp.models.io import NETWORKS, ModelError, load_model_dir

INPUTS = {"position": ["depth"], "hand": ["depth", "heatmap"], "certainty": ["depth", "heatmap"]}
OUTPUTS = {"position": ["heatmaps"], "hand": ["region_logit", "hand_depth"], "certainty": ["logit"]}


class _Flat(torch.nn.Module):
    """The hand network's dict output as a tuple, for export."""

    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, x, heat):
        out = self.net(x, heat)
        return out["region_logit"], out["depth"]


def export_onnx(model_dir: str | Path | None, out: str | Path) -> Path:
    """Write the networks of a model directory (None = the shipped one) as ONNX files."""
    from multigrasp.recall import SHIPPED_MODEL

    src = Path(model_dir) if model_dir else SHIPPED_MODEL
    nets, _ = load_model_dir(src)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(2, 1, 64, 64, generator=gen)
    heat = torch.rand(2, 1, 64, 64, generator=gen)
    batch = torch.export.Dim("batch")
    for name in NETWORKS:
        net = nets[name].eval()
        module = (_Flat(net) if name == "hand" else net).eval()
        args = (x,) if name == "position" else (x, heat)
        dims = {"x": {0: batch}} if name == "position" else {"x": {0: batch}, "heat": {0: batch}}
        torch.onnx.export(
            module,
            args,
            str(out / f"{name}.onnx"),
            input_names=INPUTS[name],
            output_names=OUTPUTS[name],
            dynamic_shapes=dims,
            verbose=False,
        )
    shutil.copy(src / "model.json", out / "model.json")
    return out


class OnnxNet:
    """An ONNX Runtime session that recall can call like the torch network it replaces."""

    def __init__(self, path: Path, name: str, cfg, threads: int | None = None):
        import onnxruntime as ort

        opts = ort.SessionOptions()
        if threads:
            opts.intra_op_num_threads = threads
        # idle threads sleep instead of spinning: recall interleaves three sessions and
        # torch's own thread pool, which spinning workers would starve
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        self.name, self.cfg = name, cfg

    def __call__(self, *inputs: torch.Tensor):
        feed = {
            k: v.detach().cpu().numpy().astype(np.float32)
            for k, v in zip(INPUTS[self.name], inputs)
        }
        outs = [torch.from_numpy(o) for o in self.session.run(None, feed)]
        if self.name == "hand":
            return {"region_logit": outs[0], "depth": outs[1]}
        return outs[0]


def load_onnx_nets(onnx_dir: str | Path, threads: int | None = None):
    """-> (networks as OnnxNet, model.json) from an ``export --onnx`` directory."""
    from multigrasp.models.io import build
    from multigrasp.models.normalise import InputNorm

    d = Path(onnx_dir)
    missing = [n for n in NETWORKS if not (d / f"{n}.onnx").exists()]
    if missing or not (d / "model.json").exists():
        raise ModelError(
            f"{d} is not an ONNX export (missing {missing or 'model.json'}); "
            "run multigrasp export --onnx DIR first"
        )
    meta = json.loads((d / "model.json").read_text())
    nets = {
        n: OnnxNet(d / f"{n}.onnx", n, build(n, meta["networks"][n]).cfg, threads) for n in NETWORKS
    }
    meta["norm"] = InputNorm(**meta.get("norm", {}))
    return nets, meta
