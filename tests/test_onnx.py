"""The ONNX export and the ONNX Runtime backend (models.onnx): the same function as the
weights, and files that are not those of the weights refused."""

import numpy as np
import pytest
import torch

from multigrasp.camera import Intrinsics
from multigrasp.frames.depth import load_depth
from multigrasp.models.registry import NETWORKS
from multigrasp.recall.recaller import Recaller


def test_onnx_backend_matches_pytorch(mug_frame, untrained_model, tmp_path):
    from multigrasp.models.onnx import export_onnx

    export_onnx(untrained_model, tmp_path / "onnx")
    from multigrasp.models.io import load_model_dir
    from multigrasp.models.onnx import load_onnx_nets

    torch_nets, _ = load_model_dir(untrained_model)
    onnx_nets, _ = load_onnx_nets(tmp_path / "onnx")
    gen = torch.Generator().manual_seed(1)
    x, h = torch.randn(5, 1, 64, 64, generator=gen), torch.rand(5, 1, 64, 64, generator=gen)
    assert set(onnx_nets) == set(NETWORKS)
    with torch.no_grad():  # every network output within 1e-4, at another batch size too
        for name, spec in NETWORKS.items():
            args = (x, h)[: len(spec.inputs)]
            a, b = spec.flatten(torch_nets[name](*args)), spec.flatten(onnx_nets[name](*args))
            assert all((a[k] - b[k]).abs().max() < 1e-4 for k in a), name
    depth, K, _, _ = mug_frame
    rt = Recaller.load(untrained_model).recall(depth, K, all_channels=True)
    ro = Recaller.load(tmp_path / "onnx", backend="onnx").recall(depth, K, all_channels=True)
    for a, b in zip(
        sorted(rt.methods, key=lambda m: m.channel), sorted(ro.methods, key=lambda m: m.channel)
    ):
        assert np.abs(a.heatmap - b.heatmap).max() < 1e-4
        assert abs(a.certainty - b.certainty) < 1e-4
        assert (a.hand_mask == b.hand_mask).mean() > 0.999
        both = a.hand_mask & b.hand_mask
        if both.any():  # depth is 100 mm per network unit: 1e-4 units = 0.01 mm
            assert np.abs(a.hand_depth_mm[both] - b.hand_depth_mm[both]).max() < 1e-2
        assert (a.configuration is None) == (b.configuration is None)
        if a.configuration is not None:
            assert np.abs(a.configuration.position_m - b.configuration.position_m).max() < 1e-4
            assert np.abs(a.configuration.joints - b.configuration.joints).max() < 1e-4


def test_the_shipped_onnx_files_compute_the_shipped_weights_function():
    # guards against ONNX files left behind by a retrained model: same outputs, both ways
    torch_rec, onnx_rec = Recaller.load(backend="torch"), Recaller.load(backend="onnx")
    assert onnx_rec.identity["backend"] == "onnx" and Recaller.load().identity["backend"] == "onnx"
    from multigrasp.assets import SAMPLES

    for f in sorted(SAMPLES.glob("*.png")):
        d = load_depth(f)
        K = Intrinsics.load(SAMPLES / "intrinsics.json", d.shape[1], d.shape[0])
        a, b = torch_rec.recall(d, K), onnx_rec.recall(d, K)
        for ma, mb in zip(a.methods, b.methods):
            assert ma.channel == mb.channel  # the sub-pixel peaks to the backends' rounding
            np.testing.assert_allclose(ma.uv_crop, mb.uv_crop, atol=1e-3)
            assert abs(ma.certainty - mb.certainty) < 1e-4
            assert np.abs(ma.heatmap - mb.heatmap).max() < 1e-4


def test_onnx_files_of_other_weights_are_refused(untrained_model, tmp_path):
    import shutil

    from multigrasp.models import segmenter as segnet
    from multigrasp.models.io import ModelError
    from multigrasp.models.onnx import export_onnx

    d = tmp_path / "m"
    shutil.copytree(untrained_model, d)
    segnet.save_segmenter(d / segnet.FILE, segnet.SegmenterNet(segnet.SegmenterConfig((4, 8))))
    export_onnx(d, d)  # ONNX beside the weights, as the shipped model has them
    assert Recaller.load(d).identity["backend"] == "onnx"
    # the segmenter is exported too and runs in ONNX Runtime with the networks
    assert Recaller.load(d).identity["segmenter"].endswith("(onnx)")
    assert not Recaller.load(d, backend="torch").identity["segmenter"].endswith("(onnx)")
    from safetensors.torch import load_file, save_file

    w = load_file(d / "model.safetensors")
    w["certainty.head.2.bias"] += 1.0  # retrained, ONNX files left as they were
    save_file(w, d / "model.safetensors")
    with pytest.raises(ModelError, match="exported from other weights"):
        Recaller.load(d)
    assert Recaller.load(d, backend="torch").identity["backend"] == "torch"
    # exporting another model into it would put that model's files beside these weights
    meta = (d / "model.json").read_text()
    with pytest.raises(ModelError, match="holds another model's weights"):
        export_onnx(None, d)
    assert (d / "model.json").read_text() == meta
    # `multigrasp export --onnx DIR` of a model directory exports that model, in place
    from multigrasp.cli import main

    assert main(["export", "--onnx", str(d)]) == 0
    assert Recaller.load(d).identity["backend"] == "onnx"
