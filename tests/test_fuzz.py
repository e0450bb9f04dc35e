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
from multigrasp.frames import load_depth, to_millimetres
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
