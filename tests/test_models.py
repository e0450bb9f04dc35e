"""Every network of the registry: shapes, gradients, size budget, its training stage;
FLOP counting and input normalisation."""

import re

import numpy as np
import pytest
import torch
from torch import nn

from multigrasp.models.blocks import count_flops, count_parameters, for_inference
from multigrasp.models.normalise import InputNorm, fill_invalid, normalise, normalise_many
from multigrasp.models.registry import NETWORKS, build
from multigrasp.training.stages import STAGES


@pytest.mark.parametrize("name", NETWORKS)
def test_forward_backward_and_size(name):
    net = build(name)
    out = net(*NETWORKS[name].example_inputs(2, 64))
    loss = sum(v.sum() for v in (out.values() if isinstance(out, dict) else [out]))
    loss.backward()
    grads = [p.grad for p in net.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    # real time on a CPU: FLOPs set the latency (the pose network's 0.6 M parameters are
    # mostly one linear layer, 1 % of phi's FLOPs)
    assert count_parameters(net) <= 1_000_000
    assert count_flops(net, *NETWORKS[name].example_inputs(1, 64)) <= 0.2e9


@pytest.mark.parametrize("name", NETWORKS)
def test_inference_form_computes_the_same_function(name):
    torch.manual_seed(0)
    net = build(name)
    for m in net.modules():  # batch norms with statistics far from the identity
        if isinstance(m, nn.BatchNorm2d):
            m.running_mean.uniform_(-1, 1)
            m.running_var.uniform_(0.2, 3)
            m.weight.data.uniform_(0.5, 2)
            m.bias.data.uniform_(-1, 1)
    net.eval()
    args = NETWORKS[name].example_inputs(3, 64)
    with torch.no_grad():
        want = net(*args)
        fast = build(name)
        fast.load_state_dict(net.state_dict())
        fast = for_inference(fast)
        fast = for_inference(fast)  # folding again finds nothing left to fold
        got = fast(*args)
    assert not any(isinstance(m, nn.BatchNorm2d) for m in fast.modules())
    for a, b in zip(*(v.values() if isinstance(v, dict) else [v] for v in (want, got))):
        assert torch.allclose(a, b, atol=1e-4, rtol=1e-4)


def test_every_network_has_a_training_stage_after_the_ones_it_needs():
    assert list(STAGES) == list(NETWORKS)
    order = list(NETWORKS)
    for name, spec in NETWORKS.items():
        assert all(order.index(n) < order.index(name) for n in spec.needs)


@pytest.mark.parametrize("name", NETWORKS)
def test_flatten_and_unflatten_are_inverse(name):
    spec = NETWORKS[name]
    out = build(name).eval()(*spec.example_inputs(1, 64))
    flat = spec.flatten(out)
    assert list(flat) == list(spec.outputs)
    back = spec.unflatten(flat)
    for a, b in zip(*(v.values() if isinstance(v, dict) else [v] for v in (out, back))):
        assert a is b


def test_hand_net_one_channel_variant():
    net = build("hand", {"outputs": 1})
    out = net(torch.zeros(1, 1, 64, 64), torch.zeros(1, 1, 64, 64))
    assert set(out) == {"depth"} and out["depth"].shape == (1, 64, 64)


def test_hand_net_at_half_the_size_draws_the_whole_crop_for_a_quarter_of_the_flops():
    full, half = build("hand", {"stride": 1}), build("hand")
    half.load_state_dict(full.state_dict())  # the same weights fit: only the size changes
    x, h = NETWORKS["hand"].example_inputs(2, 64)
    out = half.eval()(x, h)
    assert out["region_logit"].shape == out["depth"].shape == (2, 64, 64)
    one = NETWORKS["hand"].example_inputs(1, 64)
    assert count_flops(half, *one) / count_flops(full, *one) == pytest.approx(0.25, abs=0.01)
    # a crop whose 2 x 2 blocks are constant is the half-size crop, seen by the same weights
    x2, h2 = (
        t.repeat_interleave(2, -1).repeat_interleave(2, -2)
        for t in (x[..., ::2, ::2], h[..., ::2, ::2])
    )
    with torch.no_grad():
        got = half(x2, h2)["depth"][:, None]
        want = full.eval().net(torch.cat([x[..., ::2, ::2], h[..., ::2, ::2]], 1))[:, 1:]
    want = torch.nn.functional.interpolate(
        want, size=(64, 64), mode="bilinear", align_corners=False
    )
    assert torch.allclose(got, want, atol=1e-5)


def test_certainty_net_at_half_the_size_is_its_weights_on_the_half_size_crop():
    full, half = build("certainty", {"stride": 1}), build("certainty")
    half.load_state_dict(full.state_dict())
    x, h = NETWORKS["certainty"].example_inputs(3, 64)
    small = x[..., ::2, ::2], h[..., ::2, ::2]
    big = (t.repeat_interleave(2, -1).repeat_interleave(2, -2) for t in small)
    with torch.no_grad():
        assert torch.allclose(half.eval()(*big), full.eval()(*small), atol=1e-5)
    one = NETWORKS["certainty"].example_inputs(1, 64)
    assert count_flops(half, *one) / count_flops(full, *one) == pytest.approx(0.25, abs=0.01)


def test_pose_net_with_more_convolutions_a_stage():
    net = build("pose", {"convs": 2})
    convs = [m for m in net.modules() if isinstance(m, nn.Conv2d)]
    assert [c.stride for c in convs] == [(2, 2), (1, 1)] * 4
    out = net(*NETWORKS["pose"].example_inputs(2, 64))
    assert out["offset"].shape == (2, 3) and out["joints"].shape == (2, 20)
    with pytest.raises(ValueError, match="convs"):
        build("pose", {"convs": 0})


def test_a_pose_net_that_sees_the_place_gets_a_gaussian_at_the_peak():
    from multigrasp.models.pose import method_heatmaps

    heats = torch.rand(2, 1, 64, 64)
    peaks = torch.tensor([[10.0, 20.0], [33.0, 5.0]])
    assert method_heatmaps(build("pose", {"sees": "heatmap"}).cfg, heats, peaks) is heats
    g = method_heatmaps(build("pose").cfg, heats, peaks)
    assert g.shape == (2, 1, 64, 64) and g[0, 0, 20, 10] == 1 and g[1, 0, 5, 33] == 1
    # sigma 2 px: two pixels off the peak, exp(-1/2)
    assert g[0, 0, 22, 10].item() == pytest.approx(np.exp(-0.5), rel=1e-6)
    with pytest.raises(ValueError, match="sees"):
        build("pose", {"sees": "everything"})


def test_count_flops_of_one_conv():
    # a 3x3 conv, 1 -> 2 channels, on 4x4 with padding: 2 * (2 * 16 outputs) * 9 MACs
    assert count_flops(nn.Conv2d(1, 2, 3, padding=1), torch.zeros(1, 1, 4, 4)) == 576


def test_normalise_fills_holes_and_centres_on_the_object():
    d = np.full((64, 64), 1200.0, np.float32)
    d[24:40, 24:40] = 900.0  # object in the centre window
    d[0:5, 0:5] = 0.0  # a hole
    d[10, 10] = np.nan
    x, ref = normalise(d, InputNorm())
    assert ref == 900.0
    assert np.isfinite(x).all() and x[0, 0] == pytest.approx(3.0)  # 300 mm -> clipped at 3
    assert x[32, 32] == 0.0
    with pytest.raises(ValueError, match="no valid pixel"):
        fill_invalid(np.zeros((8, 8)))


def test_normalise_many_is_each_crop_normalised_against_np_median():
    # a batch with holes in some crops and repeated depths (ties at the median), against
    # the rule computed independently: nearest-valid fill, np.median of the centre window
    rng = np.random.default_rng(3)
    crops = np.round(rng.uniform(500, 1500, (6, 32, 32)) / 40) * 40
    crops[1, :3, :3], crops[4, 10, 12] = 0.0, np.nan
    norm = InputNorm(centre_px=7)  # an odd window: the middle value itself
    for n in (InputNorm(), norm):
        xs, refs = normalise_many(crops, n)
        for c, x, ref in zip(crops, xs, refs):
            filled = fill_invalid(c)
            a = (32 - n.centre_px) // 2
            want = np.median(filled[a : a + n.centre_px, a : a + n.centre_px])
            assert ref == want and np.array_equal(x, normalise(c, n)[0])
            assert np.array_equal(x, np.clip((filled - want) / n.scale_mm, -n.clip, n.clip))
    with pytest.raises(ValueError, match="no valid pixel"):
        normalise_many(np.zeros((2, 8, 8)), InputNorm())


@pytest.fixture(scope="module")
def shipped_dir(tmp_path_factory):
    import shutil

    from multigrasp.assets import SHIPPED_MODEL

    path = tmp_path_factory.mktemp("shipped") / "m"
    shutil.copytree(SHIPPED_MODEL, path)
    return path


def _broken_copies(shipped_dir, tmp_path):
    """(name, model directory broken that way, what the refusal must say)."""
    import hashlib
    import json
    import shutil

    import safetensors.torch as st

    def copy(name):
        d = tmp_path / name
        shutil.copytree(shipped_dir, d)
        return d

    def edit_json(d, net, key, value):
        meta = json.loads((d / "model.json").read_text())
        meta["networks"][net][key] = value
        (d / "model.json").write_text(json.dumps(meta))

    out = []
    d = copy("channels")
    edit_json(d, "position", "channels", 5)
    out.append((d, "the position weights do not fit the position config"))
    d = copy("widths")
    edit_json(d, "hand", "widths", [8, 8, 8, 8])
    out.append((d, "87 of another shape"))
    d = copy("truncated")
    (d / "model.safetensors").write_bytes((d / "model.safetensors").read_bytes()[:5000])
    out.append((d, "model.safetensors is not a readable safetensors file"))
    d = copy("torch_save")
    torch.save({"a": torch.zeros(3)}, d / "model.safetensors")
    out.append((d, "model.safetensors is not a readable safetensors file"))
    for name, change, says in [
        (
            "missing",
            lambda t: t.pop("hand.net.head.weight"),
            "1 missing (e.g. hand.net.head.weight)",
        ),
        (
            "extra",
            lambda t: t.__setitem__("pose.extra", torch.zeros(2)),
            "that no pose network has",
        ),
        ("nan", lambda t: t["certainty.head.0.weight"].fill_(float("nan")), "NaN or infinity"),
    ]:
        d = copy(name)
        t = st.load_file(str(d / "model.safetensors"))
        change(t)
        st.save_file(t, str(d / "model.safetensors"))
        out.append((d, says))
    d = copy("forged")  # another network's ONNX file under this name, manifest forged to fit
    shutil.copy(d / "hand.onnx", d / "position.onnx")
    m = json.loads((d / "onnx.json").read_text())
    m["networks"]["position"] = hashlib.sha256((d / "position.onnx").read_bytes()).hexdigest()
    (d / "onnx.json").write_text(json.dumps(m))
    out.append((d, "position.onnx takes ['depth', 'heatmap']"))
    d = copy("crop")
    meta = json.loads((d / "model.json").read_text())
    meta.setdefault("dataset_config", {})["crop_px"] = 0
    (d / "model.json").write_text(json.dumps(meta))
    out.append((d, "dataset_config.crop_px 0 must be a whole number >= 8"))
    return out


def test_a_broken_model_directory_is_named_as_broken_on_either_backend(shipped_dir, tmp_path):
    from multigrasp.models.io import ModelError
    from multigrasp.recall.recaller import Recaller

    for d, says in _broken_copies(shipped_dir, tmp_path):
        backends = ["auto"] if d.name == "forged" else ["auto", "torch"]  # torch runs no ONNX
        for backend in backends:
            with pytest.raises(ModelError, match=re.escape(says)):
                Recaller.load(d, backend=backend)
