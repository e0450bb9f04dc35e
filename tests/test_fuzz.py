"""Fuzzing the loaders with Hypothesis: whatever bytes or JSON a user hands over, the
answer is a valid result or the project's one error type, never another exception,
a NaN in the output, or a hang."""

import io
import json
import math
import shutil

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from PIL import Image

from multigrasp.camera import Intrinsics
from multigrasp.data import format as fmt
from multigrasp.errors import MultigraspError
from multigrasp.frames.depth import load_depth, to_millimetres
from multigrasp.models.io import load_model_dir, save_model_dir
from multigrasp.models.normalise import InputNorm
from multigrasp.models.registry import NETWORKS

FUZZ = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**6), 10**6)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4)
    ),
    max_leaves=12,
)


def _valid_depth(mm: np.ndarray) -> None:
    assert mm.dtype == np.float32 and mm.ndim == 2
    assert np.isfinite(mm).all() and (mm >= 0).all() and (mm > 0).any()


def _png_bytes(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(arr).save(buf, format="PNG")
    return buf.getvalue()


@FUZZ
@given(
    st.one_of(
        st.binary(max_size=300),
        st.builds(
            _png_bytes,
            st.integers(1, 12).flatmap(
                lambda h: st.lists(st.integers(0, 65535), min_size=h * 7, max_size=h * 7).map(
                    lambda v: np.array(v, np.uint16).reshape(h, 7)
                )
            ),
        ),
    ),
    st.sampled_from([".png", ".npy", ".tif"]),
    st.one_of(st.none(), st.floats(allow_nan=True, allow_infinity=True)),
)
def test_any_depth_file_loads_or_gets_the_project_error(tmp_path, data, suffix, scale):
    path = tmp_path / f"frame{suffix}"
    path.write_bytes(data)
    try:
        mm = load_depth(path, scale=scale)
    except MultigraspError:
        return
    _valid_depth(mm)


@FUZZ
@given(
    st.integers(1, 6).flatmap(
        lambda h: st.lists(
            st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=h * 5, max_size=h * 5
        ).map(lambda v: np.array(v, np.float32).reshape(h, 5))
    ),
    st.sampled_from([None, "m", "mm", "km"]),
)
def test_any_float_array_converts_or_gets_the_project_error(arr, unit):
    try:
        mm = to_millimetres(arr, unit=unit)
    except MultigraspError:
        return
    _valid_depth(mm)


@FUZZ
@given(json_values, st.one_of(st.none(), st.integers(-5, 5000)))
def test_any_intrinsics_json_loads_or_gets_the_project_error(tmp_path, value, width):
    path = tmp_path / "K.json"
    path.write_text(json.dumps(value))
    try:
        K = Intrinsics.load(path, width, 480)
    except MultigraspError:
        return
    assert all(math.isfinite(v) for v in (K.fx, K.fy, K.cx, K.cy))
    assert K.fx > 0 and K.fy > 0 and 0 <= K.cx <= K.width and 0 <= K.cy <= K.height


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("model")
    nets = {n: s.build() for n, s in NETWORKS.items()}
    save_model_dir(path, nets, {"norm": InputNorm().to_dict(), "certainty_threshold": 0.5})
    return path


@FUZZ
@given(
    st.sampled_from(["format", "version", "networks", "certainty_threshold", "norm", "x"]),
    json_values,
)
def test_any_model_json_edit_loads_or_gets_the_project_error(tmp_path, model_dir, key, value):
    d = tmp_path / "m"
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(model_dir, d)
    meta = json.loads((d / "model.json").read_text())
    meta[key] = value
    (d / "model.json").write_text(json.dumps(meta))
    try:
        nets, meta = load_model_dir(d)
    except MultigraspError:
        return
    assert set(nets) == set(NETWORKS) and 0 < meta["certainty_threshold"] < 1


@FUZZ
@given(st.binary(max_size=400), st.integers(0, 3000))
def test_any_shard_bytes_load_or_get_the_project_error(tmp_path, tiny_dataset, junk, cut):
    good = fmt.shard_path(tiny_dataset, 0).read_bytes()
    path = tmp_path / "shard.npz"
    # garbage, a truncated shard, or a shard with garbage spliced in
    for data in (junk, good[:cut], good[:cut] + junk + good[cut + len(junk) :]):
        path.write_bytes(data)
        try:
            arrays, _ = fmt.read_shard(path)
        except MultigraspError:
            continue
        assert set(fmt.VIEW_FIELDS) <= set(arrays)


@pytest.fixture(scope="module")
def shipped_copy(tmp_path_factory):
    from multigrasp.assets import SHIPPED_MODEL

    path = tmp_path_factory.mktemp("shipped") / "m"
    shutil.copytree(SHIPPED_MODEL, path)
    return path


@FUZZ
@given(
    st.sampled_from(["position", "hand", "certainty", "pose"]),
    st.sampled_from(["channels", "widths", "stride", "convs", "frame", "zz"]),
    json_values,
    st.sampled_from(["auto", "torch"]),
)
def test_any_network_config_edit_loads_on_both_backends_or_gets_the_project_error(
    tmp_path, shipped_copy, net, key, value, backend
):
    """A model.json that says other widths or channels than its weights: both backends
    refuse it with a message (the ONNX one used to recall with the old networks)."""
    from multigrasp.recall.recaller import Recaller

    d = tmp_path / "m"
    shutil.rmtree(d, ignore_errors=True)
    shutil.copytree(shipped_copy, d)
    meta = json.loads((d / "model.json").read_text())
    before = dict(meta["networks"][net])
    meta["networks"][net][key] = value
    (d / "model.json").write_text(json.dumps(meta))
    try:
        rec = Recaller.load(d, backend=backend)
    except MultigraspError:
        return
    # loaded: then the edit changed nothing the weights fix (or set what was already so)
    cfg = rec.nets[net].cfg.to_dict()
    assert all(cfg.get(k) == v for k, v in before.items() if k in ("channels", "widths"))


triangles = st.lists(
    st.lists(st.floats(-2.0, 2.0, allow_nan=False), min_size=9, max_size=9),
    min_size=1,
    max_size=300,
)


@FUZZ
@given(triangles, st.floats(1e-4, 1e3))
def test_any_triangle_soup_is_a_scan_or_gets_the_project_error(tmp_path, tris, scale):
    import trimesh

    from multigrasp.evaluation.scanned import scanned_object

    v = np.asarray(tris, float).reshape(-1, 3) * scale
    mesh = trimesh.Trimesh(v, np.arange(len(v)).reshape(-1, 3), process=False)
    path = tmp_path / "soup" / "m.ply"
    path.parent.mkdir(exist_ok=True)
    mesh.export(path)
    try:
        obj = scanned_object(path)
    except MultigraspError:
        return
    assert np.isfinite(obj.height) and obj.height > 0 and np.isfinite(obj.radius)


api_values = st.one_of(
    st.none(),
    st.integers(-5, 5),
    st.text(max_size=4),
    st.tuples(st.floats(allow_nan=True), st.floats(allow_nan=True)),
    st.lists(st.floats(-1e4, 1e4), max_size=5),
    st.dictionaries(st.sampled_from(["fx", "fy", "cx", "cy", "w"]), st.floats(), max_size=5),
)


@FUZZ
@given(api_values, api_values, api_values)
def test_the_python_api_takes_any_argument_or_gets_the_project_error(shipped_copy, K, pixel, box):
    """What a ROS node may hand to Recaller.recall: a result or a MultigraspError."""
    from multigrasp.recall.recaller import Recaller

    rec = _api_recaller(shipped_copy)
    depth = np.full((120, 160), 900.0, np.float32)
    depth[40:80, 60:100] = 850.0
    try:
        r = rec.recall(depth, K, object_box=box, object_pixel=pixel)
    except MultigraspError:
        return
    assert len(r.methods) == 3 and isinstance(rec, Recaller)


_RECALLERS: dict = {}


def _api_recaller(path):
    from multigrasp.recall.recaller import Recaller

    if path not in _RECALLERS:
        _RECALLERS[path] = Recaller.load(path)
    return _RECALLERS[path]
