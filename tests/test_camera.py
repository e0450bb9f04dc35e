"""Pinhole projection, camera poses and metric crops against hand-computed values."""

import numpy as np
import pytest

from multigrasp.camera import (
    PRESETS,
    Crop,
    Intrinsics,
    _nanmedian_rows,
    look_at,
    metric_crop,
    object_crop,
    project,
    resample,
    transform,
    unproject,
)

K = PRESETS["kinect_v2"]


def test_known_point_projects_where_pinhole_says():
    # x = 0.1 m, y = -0.05 m at z = 1 m: u = fx * 0.1 + cx, v = fy * -0.05 + cy
    uv = project(np.array([[0.1, -0.05, 1.0]]), K)[0]
    assert uv == pytest.approx([365.456 * 0.1 + 254.878, 365.456 * -0.05 + 205.395])


def test_unproject_inverts_project():
    p = np.array([[0.2, 0.1, 0.8], [-0.3, 0.05, 1.4]])
    assert unproject(project(p, K), p[:, 2], K) == pytest.approx(p)


def test_look_at_is_opencv_and_level():
    # a camera 1 m in front of the origin (at -y) looking at it: world +x is image right,
    # world +z is image up (smaller v), and the optical axis is world +y
    T = look_at([0.0, -1.0, 0.0], [0.0, 0.0, 0.0])
    T_cw = np.linalg.inv(T)
    right, up = transform(T_cw, np.array([[0.1, 0, 0], [0, 0, 0.1]]))
    assert project(right[None], K)[0, 0] > K.cx
    assert project(up[None], K)[0, 1] < K.cy
    assert T[:3, 2] == pytest.approx([0, 1, 0])
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)


@pytest.mark.parametrize("z, cam", [(0.6, "kinect_v2"), (1.5, "kinect_v2"), (0.5, "realsense")])
def test_metric_crop_gives_same_size_in_crop_pixels(z, cam):
    Kc = PRESETS[cam]
    crop = metric_crop(np.array([Kc.cx, Kc.cy]), z, Kc, size_m=0.32, size_px=64)
    # a 0.1 m wide object at depth z spans 0.1 / 0.32 * 64 = 20 crop pixels
    ends = project(np.array([[-0.05, 0, z], [0.05, 0, z]]), Kc)
    width = np.diff(crop.from_frame(ends)[:, 0])[0]
    assert width == pytest.approx(20.0, rel=1e-9)
    assert crop.from_frame(np.array([Kc.cx, Kc.cy])) == pytest.approx([31.5, 31.5])


def test_resample_constant_and_holes():
    frame = np.full((100, 120), 800.0, np.float32)
    frame[:, :60] = 0.0  # left half invalid
    crop = Crop(20.0, 20.0, 1.0, 1.0, size=64)
    img, frac = resample(frame, crop)
    assert np.all(img[:, 45:] == 800.0)
    assert np.all(img[:, :35] == 0.0) and np.all(frac[:, :35] == 0.0)


def test_resample_takes_median_over_footprint():
    frame = np.zeros((8, 8), np.float32)
    frame[0:2, 0:2] = [[1, 2], [3, 100]]  # one outlier in a 2x2 footprint
    crop = Crop(0.5, 0.5, 2.0, 2.0, size=1)
    img, _ = resample(frame, crop)
    assert img[0, 0] == pytest.approx(2.5)


def test_object_crop_centres_on_mask():
    mask = np.zeros((K.height, K.width), bool)
    mask[100:121, 200:241] = True
    depth = np.full(mask.shape, 1000.0)
    crop = object_crop(mask, depth, K)
    assert crop.to_frame(np.array([31.5, 31.5])) == pytest.approx([220.0, 110.0])
    with pytest.raises(ValueError, match="empty"):
        object_crop(np.zeros_like(mask), depth, K)


def test_intrinsics_from_dict_errors():
    with pytest.raises(ValueError, match="fx"):
        Intrinsics.from_dict({"fy": 1, "cx": 1, "cy": 1, "width": 2, "height": 2})
    with pytest.raises(ValueError, match="width"):
        Intrinsics.from_dict({"fx": 1, "fy": 1, "cx": 1, "cy": 1})


def test_row_median_is_numpys_nanmedian_bit_for_bit():
    # resample's median feeds the training data: it must not change a single byte
    rng = np.random.default_rng(0)
    for m in (1, 4, 9, 16):
        s = rng.uniform(300, 3000, (400, m)).astype(np.float32)
        s[: m * 20] = np.round(s[: m * 20])  # ties, as integer millimetres give
        s[rng.random(s.shape) < 0.4] = np.nan
        s = s[(~np.isnan(s)).any(1)]
        got = _nanmedian_rows(s)
        assert got.dtype == np.float32
        assert np.array_equal(got, np.nanmedian(s, axis=-1))


@pytest.mark.parametrize(
    "d, match",
    [
        ({"fx": 0, "fy": 365, "cx": 256, "cy": 212}, "fx = 0.0 px is not a focal length"),
        ({"fx": -365, "fy": 365, "cx": 256, "cy": 212}, "fx = -365.0"),
        ({"fx": 0.01, "fy": 365, "cx": 256, "cy": 212}, "not a focal length"),
        ({"fx": 365, "fy": 365, "cx": 9000, "cy": 212}, "principal point"),
        ({"fx": 365, "fy": 365, "cx": 256, "cy": float("nan")}, "not a finite number"),
        ({"fx": "abc", "fy": 365, "cx": 256, "cy": 212}, "fx = 'abc' is not a number"),
        ({"fx": 365, "fy": 365, "cx": 256}, "lacks \\['cy'\\]"),
        ({"fx": 365, "fy": 365, "cx": 256, "cy": 212, "width": 512.5}, "whole number"),
        (None, "expected a JSON object"),
        (3.5, "expected a JSON object"),
    ],
)
def test_intrinsics_that_no_camera_has_are_refused(tmp_path, d, match):
    import json

    from multigrasp.camera import IntrinsicsError

    path = tmp_path / "K.json"
    path.write_text(json.dumps(d))
    with pytest.raises(IntrinsicsError, match=match) as e:
        Intrinsics.load(path, 512, 424)
    assert str(path) in str(e.value)  # the message names the file


def test_presets_and_plausible_intrinsics_load(tmp_path):
    path = tmp_path / "K.json"
    path.write_text('{"fx": 616.4, "fy": 616.2, "cx": 310.3, "cy": 236.6}')
    assert Intrinsics.load(path, 640, 480) == PRESETS["realsense"]


def test_views_are_drawn_from_the_configured_distance_and_elevation():
    from multigrasp.synth.catalogue import make_object
    from multigrasp.synth.config import SynthConfig
    from multigrasp.synth.scene import _view_pose

    obj = make_object("cylinder_mug", np.random.default_rng(0))
    rng = np.random.default_rng(1)
    # the view aims at the object's middle jittered by a few cm: at 3.5 m that moves
    # the elevation by about a degree, at 0.35 m the distance by a few cm
    for distance, elevation, tol_m, tol_deg in [
        ((0.35, 0.4), (20, 65), 0.05, 15),
        ((3.5, 3.6), (50, 60), 0.1, 2),
    ]:
        cfg = SynthConfig(distance_m=distance, elevation_deg=elevation)
        for k in range(cfg.views):
            T, _ = _view_pose(cfg, obj, k, 0.0, rng)
            ray = T[:3, 3] - np.array([0.0, 0.0, 0.5 * obj.height])
            dist = np.linalg.norm(ray)
            assert distance[0] - tol_m < dist < distance[1] + tol_m
            el = np.degrees(np.arcsin(ray[2] / dist))
            assert elevation[0] - tol_deg < el < elevation[1] + tol_deg
