"""Recall on whole frames (recall.recaller): cropping, the networks, mapping back."""

import numpy as np
import pytest
import torch

from conftest import REALDATA
from multigrasp.camera import Intrinsics, project, transform
from multigrasp.frames.depth import FrameError, load_depth
from multigrasp.frames.objects import find_objects
from multigrasp.models.io import build, save_model_dir
from multigrasp.models.normalise import InputNorm
from multigrasp.recall.recaller import Recaller
from multigrasp.synth.scene import render_frame


def test_recall_maps_methods_back_to_the_frame(mug_frame, untrained_model):
    depth, K, _, _ = mug_frame
    r = Recaller.load(untrained_model).recall(depth, K, all_channels=True)
    assert len(r.methods) == 3
    assert [m.certainty for m in r.methods] == sorted(
        (m.certainty for m in r.methods), reverse=True
    )
    from multigrasp.hand.surface import HOLE_RADIUS_PX

    for m in r.methods:
        assert m.uv_frame == pytest.approx(r.crop.to_frame(m.uv_crop))
        # on the peak's ray, or moved off the table seen there onto the object beside it
        moved = np.linalg.norm(project(m.point_m[None], K)[0] - m.uv_frame)
        assert moved < 1e-6 or moved <= 1.5 * HOLE_RADIUS_PX * max(r.crop.su, r.crop.sv)
        assert m.hand_mask.shape == (64, 64)
    # the crop has the model's metric size: 0.32 m at the object's depth
    z = np.median(r.object_depth_mm[r.object_depth_mm > 0]) / 1000
    assert r.crop.su * 64 == pytest.approx(0.32 * K.fx / z, rel=0.15)
    d = r.to_dict()
    assert set(d["timings_s"]) >= {"crop", "position", "certainty", "hand", "total"}
    t = d["timings_s"]  # the table fit and the object finding are parts of the crop
    assert 0 < t["crop.table"] and 0 < t["crop.objects"]
    assert t["crop.table"] + t["crop.objects"] <= t["crop"]


def test_recall_errors(mug_frame, untrained_model, tmp_path):
    depth, K, _, _ = mug_frame
    rec = Recaller.load(untrained_model)
    wrong = Intrinsics(500, 500, 320, 240, 640, 480)
    with pytest.raises(FrameError, match="intrinsics are for 640x480"):
        rec.recall(depth, wrong)
    with pytest.raises(FrameError, match="needs intrinsics"):
        rec.recall(np.full((100, 120), 900, np.uint16))
    table = render_frame("straight_cup", seed=1)[0]
    flat = np.where(table > 0, table, 0)
    with pytest.raises(FrameError, match="box"):
        rec.recall(flat, K, object_box=(0, 0, 9999, 10))
    with pytest.raises(FrameError, match="every pixel"):
        rec.recall(np.zeros_like(depth), K)
    # a box on bare table holds nothing to grasp (it used to take the table for the object)
    assert (table[330:380, 10:60] > 0).mean() > 0.9  # the box sees the table itself
    with pytest.raises(FrameError, match="nothing stands above the table inside the box"):
        rec.recall(table, K, object_box=(10, 330, 60, 380))
    for box in [(5, 5, 1, 1), (0, 0, float("inf"), 9), ("a", 0, 1, 1)]:
        with pytest.raises(FrameError, match="box"):
            rec.recall(depth, K, object_box=box)
    # metres given where recall takes millimetres: refused, not converted behind one's back
    with pytest.raises(FrameError, match="median depth"):
        rec.recall(depth.astype(np.float32) / 1000.0, K)


def test_every_object_of_a_frame_at_once(untrained_model):
    # two 5 cm boxes apart on a table 1 m below the camera (the border test's frame)
    K = Intrinsics(365.0, 365.0, 256.0, 212.0, 512, 424)
    depth = np.full((424, 512), 1000.0, np.float32)
    depth[0:30, 0:40] = 950.0
    depth[200:240, 250:280] = 950.0
    rec = Recaller.load(untrained_model)
    objs = rec.recall_objects(depth, K, all_channels=True)
    assert [r.object_id for r in objs] == [0, 1]
    assert [r.object_box() for r in objs] == [[250, 200, 280, 240], [0, 0, 40, 30]]
    one = rec.recall(depth, K, all_channels=True)  # the nearest the centre, as alone
    # the same places, to the rounding of a batch of crops against one (sub-pixel peaks)
    np.testing.assert_allclose(
        [m.uv_frame for m in objs[0].methods], [m.uv_frame for m in one.methods], atol=1e-3
    )
    assert objs[1].to_dict()["object_box"] == [0, 0, 40, 30]


def test_a_region_wider_than_the_view_is_reported(untrained_model):
    # two 5 cm boxes touching side by side: 280 px at 0.95 m = 280 / 365 * 0.95 = 0.73 m
    # as one region (the crop sees 0.32 m), found by the geometric split (the segmenter
    # cuts a flat slab this size, larger than any it was trained on, into strips)
    K = Intrinsics(365.0, 365.0, 256.0, 212.0, 512, 424)
    depth = np.full((424, 512), 1000.0, np.float32)
    depth[150:260, 120:260] = 950.0
    depth[150:260, 260:400] = 950.0
    r = Recaller.load(untrained_model, segmenter="off").recall(depth, K)
    assert len(r.warnings) == 1 and "0.73 m" in r.warnings[0] and "--box" in r.warnings[0]
    assert r.to_dict()["warnings"] == r.warnings
    one = np.full((424, 512), 1000.0, np.float32)
    one[200:240, 250:290] = 950.0
    assert Recaller.load(untrained_model).recall(one, K).warnings == []


def test_broken_models_are_refused_with_the_reason(untrained_model, tmp_path):
    import json
    import shutil

    from multigrasp.models.io import ModelError, load_model_dir

    def broken(edit):
        d = tmp_path / f"m{len(list(tmp_path.iterdir()))}"
        shutil.copytree(untrained_model, d)
        meta = json.loads((d / "model.json").read_text())
        meta = edit(meta)
        (d / "model.json").write_text(json.dumps(meta))
        return d

    cases = [
        (lambda m: [m], "expected a JSON object"),
        (lambda m: {k: v for k, v in m.items() if k != "networks"}, "'networks' must map"),
        (lambda m: {**m, "networks": {"position": m["networks"]["position"]}}, "missing"),
        (lambda m: {**m, "certainty_threshold": float("nan")}, "certainty_threshold"),
        (lambda m: {k: v for k, v in m.items() if k != "certainty_threshold"}, "threshold"),
        (lambda m: {**m, "norm": {"scale_mm": 0.0}}, "positive scale_mm"),
        (
            lambda m: {
                **m,
                "networks": {**m["networks"], "hand": {**m["networks"]["hand"], "extra": 1}},
            },
            "hand config",
        ),
    ]
    for edit, match in cases:
        with pytest.raises(ModelError, match=match):
            load_model_dir(broken(edit))
    # NaN weights: refused at load, not answered with NaN certainties
    from safetensors.torch import load_file, save_file

    d = broken(lambda m: m)
    w = load_file(d / "model.safetensors")
    w["certainty.head.0.weight"][0, 0] = float("nan")
    save_file(w, d / "model.safetensors")
    with pytest.raises(ModelError, match="NaN"):
        load_model_dir(d)


@pytest.mark.realdata
@pytest.mark.skipif(not (REALDATA / "depth").exists(), reason="../shared/realdata absent")
def test_real_frames_object_is_found_and_framed(untrained_model):
    root = REALDATA / "depth" / "tabletop_realsense"
    K = Intrinsics.load(root / "intrinsics.json")
    rec = Recaller.load(untrained_model)
    for name in ("red_mug", "white_bowl", "green_bowl", "cylinder"):
        depth = load_depth(root / f"{name}_depth.png")
        r = rec.recall(depth, K)
        vs, us = np.nonzero(r.object_mask)
        # one object, in the middle third of the image, wholly inside the crop
        assert 640 / 3 < us.mean() < 2 * 640 / 3 and 60 < vs.mean() < 400
        uv = r.crop.from_frame(np.stack([us, vs], 1).astype(float))
        assert uv.min() >= -1 and uv.max() <= 64


def test_every_graspable_method_gets_a_configuration_and_a_moveit_grasp(mug_frame, untrained_model):
    depth, K, _, _ = mug_frame
    r = Recaller.load(untrained_model, backend="torch")
    r.threshold = 0.0  # untrained networks: every channel graspable, every pixel hand
    r.nets["hand"].cfg.region_threshold = 0.0
    res = r.recall(depth, K)
    graspable = [m for m in res.methods if m.graspable]
    assert graspable and all(m.configuration is not None for m in graspable)
    d = res.to_dict()
    assert len(d["moveit_grasps"]) == len(graspable)
    for m in graspable:  # the wrist is placed relative to the method's own 3-D point
        c = m.configuration
        assert np.linalg.norm(c.position_m - m.point_m) < 0.5
        np.testing.assert_allclose(c.rotation.T @ c.rotation, np.eye(3), atol=1e-9)
        assert m.grasp_pose is not None and m.grasp_pose.position_m is c.position_m
    assert d["table_normal"] is not None and np.linalg.norm(d["table_normal"]) == pytest.approx(1)


def test_a_model_without_the_pose_network_still_recalls(mug_frame, untrained_model, tmp_path):
    nets = {n: build(n) for n in ("position", "hand", "certainty")}
    save_model_dir(
        tmp_path, nets, {"norm": InputNorm().to_dict(), "channels": 3, "certainty_threshold": 0.5}
    )
    depth, K, _, _ = mug_frame
    res = Recaller.load(tmp_path, backend="torch").recall(depth, K, all_channels=True)
    assert all(m.configuration is None for m in res.methods)
    assert res.to_dict()["moveit_grasps"] == []


def test_stream_gives_the_one_by_one_results_in_order(mug_frame, untrained_model):
    from multigrasp.errors import MultigraspError

    depth, K, _, _ = mug_frame
    rec = Recaller.load(untrained_model)
    frames = [depth, (depth[:, ::-1].copy(), K), np.zeros_like(depth), depth]
    got = list(rec.stream(frames, K, errors="yield"))
    assert isinstance(got[2], MultigraspError)  # the empty frame, in its place
    for g, f in zip([got[0], got[1], got[3]], [frames[0], frames[1][0], frames[3]]):
        want = rec.recall(f, K)
        assert [m.channel for m in g.methods] == [m.channel for m in want.methods]
        assert [m.uv_frame.tolist() for m in g.methods] == [
            m.uv_frame.tolist() for m in want.methods
        ]
        assert g.timings["total"] >= g.timings["crop"] >= g.timings["crop.objects"]
    before = []
    with pytest.raises(MultigraspError):
        for r in rec.stream(frames, K):
            before.append(r)
    assert len(before) == 2  # the frames before the bad one still came out


def test_shipped_model_recalls_on_shipped_samples():
    from multigrasp.assets import SAMPLES

    rec = Recaller.load()  # the model inside the package
    data = rec.meta["data"]  # one dataset, or a list of those it was trained on as one
    assert rec.meta["commands"] and all(
        len(d["sha256"]) == 64 for d in (data if isinstance(data, list) else [data])
    )
    K = Intrinsics.load(SAMPLES / "intrinsics.json")
    for f in sorted(SAMPLES.glob("*_depth.png")):
        r = rec.recall(load_depth(f), K)
        assert len(r.methods) == 3
        good = [m for m in r.methods if m.graspable]
        assert good, f"{f.name}: no graspable method"
        # the most certain method's centre lies on or right beside the object (the
        # preliminary model also recalls some graspable places off it: see the notes)
        for m in good[:1]:
            u, v = np.rint(m.uv_frame).astype(int)
            assert r.object_mask[max(v - 8, 0) : v + 9, max(u - 8, 0) : u + 9].any()
            assert m.hand_mask.sum() > 10
            assert 0.3 < m.point_m[2] < 2.0


@pytest.mark.parametrize("backend", ["torch", "onnx"])
def test_the_pose_network_beside_psi_gives_the_same_configurations(backend):
    from multigrasp.assets import SAMPLES

    rec = Recaller.load(backend=backend)  # the shipped model: its channels are graspable
    K = Intrinsics.load(SAMPLES / "intrinsics.json")
    crops = [rec.crop_frame(load_depth(f), K).depth_mm for f in sorted(SAMPLES.glob("*.png"))]
    rec.overlap = True
    side, t_side = rec.recall_crops(crops)
    rec.overlap = False
    alone, t_alone = rec.recall_crops(crops)
    got = [m.pose_output for ms in side for m in ms]
    want = [m.pose_output for ms in alone for m in ms]
    assert sum(p is not None for p in want) >= 3  # one or more a frame
    for g, w in zip(got, want, strict=True):
        assert (g is None) == (w is None)
        if w is not None:
            assert all(np.array_equal(a, b) for a, b in zip(g, w))
    # in sequence, the pose network adds all of its own time; beside psi, only a wait
    assert t_alone["pose"] >= t_alone["pose.network"] > 0
    assert t_side["pose.network"] > 0


def test_a_point_seen_through_a_handle_lies_on_the_handle():
    from multigrasp.camera import Crop
    from multigrasp.hand.surface import grasp_point, surface_point

    # a ring handle 20 cm in front of a table 1 m from the camera, seen through its
    # opening; the object's mask holds the opening (it encloses it)
    K = Intrinsics(100.0, 100.0, 32.0, 32.0, 64, 64)
    crop = Crop(0.0, 0.0, 1.0, 1.0, 64)
    vs, us = np.mgrid[:64, :64]
    r = np.hypot(us - 32, vs - 32)
    depth = np.where((r >= 4) & (r <= 7), 800.0, 1000.0).astype(np.float32)
    on = r <= 7
    table = (np.array([0.0, 0.0, -1.0]), -1.0)
    assert grasp_point(depth, (32, 32), crop, K)[2] == pytest.approx(1.0)  # the table
    p = surface_point(depth, (32, 32), crop, K, on, table)
    assert p[2] == pytest.approx(0.8)  # on the ring, at its nearest pixel, 4 px away
    assert np.hypot(*project(p[None], K)[0] - 32) == pytest.approx(4.0)
    # on the ring itself, or without a table, the point stays where the peak is
    on_ring = surface_point(depth, (37, 32), crop, K, on, table)
    assert on_ring == pytest.approx(grasp_point(depth, (37, 32), crop, K))
    no_table = surface_point(depth, (32, 32), crop, K, on, None)
    assert no_table == pytest.approx(grasp_point(depth, (32, 32), crop, K))
    # a peak on the opening's edge, one pixel inside: the ring in front of it, with or
    # without a table (a depth edge takes its front side)
    for plane in (table, None):
        edge = surface_point(depth, (32, 35), crop, K, on, plane)
        assert edge[2] == pytest.approx(0.8)
    # an opening wider than HOLE_RADIUS_PX: no surface near enough, the point as it was
    wide = np.where((r >= 8) & (r <= 10), 800.0, 1000.0).astype(np.float32)
    assert surface_point(wide, (32, 32), crop, K, r <= 10, table)[2] == pytest.approx(1.0)


def test_a_peak_on_a_sensor_hole_takes_the_nearest_valid_pixel_of_the_object():
    from multigrasp.camera import Crop
    from multigrasp.hand.surface import surface_point

    K = Intrinsics(100.0, 100.0, 32.0, 32.0, 64, 64)
    crop = Crop(0.0, 0.0, 1.0, 1.0, 64)
    vs, us = np.mgrid[:64, :64]
    depth = np.full((64, 64), 1000.0, np.float32)  # the table
    on = (np.abs(us - 32) <= 10) & (np.abs(vs - 32) <= 10)
    depth[on] = 700.0 + us[on]  # the object: depth grows with u
    depth[26:39, 22:38] = 0.0  # a hole of the sensor: 7 px to the object's left edge,
    # 6 px down to its valid rows, the table 11 px away to the left
    p = surface_point(depth, (35.5, 32.0), crop, K, on, (np.array([0.0, 0.0, -1.0]), -1.0))
    ((u, v),) = project(p[None], K)
    assert (round(u), round(v)) == (38, 32)  # the nearest valid pixel, 3 px to the right
    assert p[2] == pytest.approx(0.738)  # at its own depth
    # without the object's mask the nearest valid pixel may be any
    far = surface_point(depth, (23.0, 32.0), crop, K, None, None)
    assert far[2] == pytest.approx(1.0) and round(project(far[None], K)[0][0]) == 21


def test_a_point_in_a_rendered_ring_handle_s_opening_lies_on_the_ring():
    """A ring (a handle's loop: 25 mm radius, a 6 mm tube) standing on a foot, ray cast
    from 0.5 m: through its opening the camera sees the table 10 cm behind it. The
    point at the opening's centre is the ring's, on its tube, not the table's."""
    import trimesh

    from multigrasp.camera import PRESETS, look_at, object_crop, resample
    from multigrasp.frames.support import fit_table
    from multigrasp.hand.surface import grasp_point, surface_point
    from multigrasp.recall.results import RecallResult
    from multigrasp.synth.render import SURFACE_OBJECT, Scene, render_depth
    from multigrasp.synth.sensor import SensorConfig

    K = PRESETS["realsense"]
    ring = trimesh.creation.torus(major_radius=0.025, minor_radius=0.006)
    ring.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    ring.apply_translation([0.0, 0.0, 0.05])  # its axis along the world's y, toward the camera
    foot = trimesh.creation.box([0.02, 0.02, 0.025])
    foot.apply_translation([0.0, 0.0, 0.0125])
    T = look_at(np.array([0.0, -0.45, 0.30]), np.array([0.0, 0.0, 0.05]))
    scene = Scene([ring, foot], [SURFACE_OBJECT, SURFACE_OBJECT])
    r = render_depth(
        scene, K, T, (0, 0, K.width, K.height), SensorConfig(), np.random.default_rng(0)
    )
    depth = np.where(np.isfinite(r.clean_mm), r.clean_mm, 0.0).astype(np.float32)
    plane = fit_table(depth, K)
    (mask,) = find_objects(depth, K, plane=plane, split=False)
    crop = object_crop(mask, depth, K)
    img, _ = resample(depth, crop)
    centre = transform(np.linalg.inv(T), np.array([[0.0, 0.0, 0.05]]))[0]
    uv = crop.from_frame(project(centre[None], K)[0])
    on = RecallResult([], crop, img, mask, K).on_object()
    assert on[int(uv[1]), int(uv[0])]  # the opening is in the object's mask (enclosed)
    seen = transform(T, grasp_point(img, uv, crop, K)[None])[0]
    assert abs(seen[2]) < 0.01 and seen[1] > 0.08  # the table, behind the ring
    w = transform(T, surface_point(img, uv, crop, K, on, plane)[None])[0]
    tube = np.hypot(np.hypot(w[0], w[2] - 0.05) - 0.025, w[1])  # from the tube's axis
    assert tube < 0.009  # on the tube (6 mm radius), as rendered


def test_each_graspable_method_is_distinct_and_has_a_hand(untrained_model):
    from scipy.spatial.transform import Rotation

    from multigrasp.camera import Crop
    from multigrasp.hand.configuration import HandConfiguration
    from multigrasp.recall.results import GraspMethod, RecallResult, distinct_methods

    def method(c, cert, uv, point_mm, hand, hand_mm=700.0, turn_deg=None):
        mask = np.zeros((64, 64), bool)
        if hand is not None:
            mask[hand] = True
        point = np.array(point_mm) / 1000.0
        m = GraspMethod(
            channel=c,
            uv_crop=np.array(uv, float),
            uv_frame=np.array(uv, float),
            point_m=point,
            heatmap=np.zeros((64, 64)),
            certainty=cert,
            graspable=True,
            hand_mask=mask,
            hand_depth_mm=np.where(mask, hand_mm, np.nan),
        )
        if turn_deg is not None:  # a configuration whose approach is +z turned about y
            R = Rotation.from_euler("y", turn_deg, degrees=True).as_matrix()
            m.configuration = HandConfiguration(R, point, np.zeros(20), 1.0)
        return m

    hand = np.s_[10:20, 10:20]  # 100 pixels
    ms = [
        method(0, 0.9, (30, 30), (0, 0, 800), hand),
        method(1, 0.8, (31, 30), (10, 0, 800), np.s_[15:25, 12:22]),  # 10 mm, shares 40 %
        # the same hand 40 mm nearer the camera, 60 mm away: another grasp
        method(2, 0.7, (40, 30), (60, 0, 800), hand, hand_mm=660.0),
        method(3, 0.6, (50, 30), (120, 0, 800), np.s_[0:2, 0:3]),  # 6 pixels of hand
        # 60 % of method 0's hand, its point 100 mm behind: hands alike are not enough
        method(4, 0.5, (30, 31), (0, 0, 900), np.s_[14:24, 10:20], hand_mm=710.0),
        method(5, 0.4, (30, 31), (0, 0, 900), np.s_[14:24, 10:20], hand_mm=680.0),
        # one place, three hands: from above, from the side (90 degrees: another kind
        # of grasp, though its hand covers the same pixels), and 30 degrees off the first
        method(6, 0.35, (5, 50), (200, 0, 800), np.s_[40:60, 0:10], turn_deg=0.0),
        method(7, 0.3, (5, 50), (200, 0, 800), np.s_[40:60, 0:10], turn_deg=90.0),
        method(8, 0.25, (5, 51), (205, 0, 800), np.s_[45:60, 0:10], turn_deg=30.0),
    ]
    r = RecallResult(ms, Crop(0, 0, 1, 1, 64), np.zeros((64, 64)), None, None)
    distinct_methods(r.methods, mm_per_px=5.0)
    assert [m.graspable for m in ms] == [True, False, True, False, True, False, True, True, False]
    assert ms[0].channels == [0, 1] and ms[4].channels == [4, 5] and ms[6].channels == [6, 8]
    assert ms[1].reason == "the same grasp as channel 0 (points 10 mm apart, hands sharing 40 %)"
    assert ms[3].reason == "the hand network drew no hand for it"
    assert ms[8].reason == (
        "the same grasp as channel 6 (points 5 mm apart, approaches 30 degrees apart)"
    )
    assert r.to_dict()["graspable"] == [0, 2, 4, 6, 7]


def test_a_hand_unsure_of_its_outline_is_drawn_at_a_share_of_its_peak():
    from multigrasp.recall.networks import HAND_MIN_PEAK, HAND_PEAK_SHARE, hand_region

    yy, xx = np.mgrid[:64, :64]
    blob = np.exp(-((yy - 30) ** 2 + (xx - 20) ** 2) / (2 * 6.0**2))  # peak 1 at (30, 20)
    p = torch.tensor(np.stack([0.9 * blob, 0.45 * blob, 0.2 * blob]), dtype=torch.float32)
    region = hand_region(p, 0.5).numpy()
    # a sure hand: the pixels above 0.5, i.e. blob > 0.5 / 0.9
    assert (region[0] == (0.9 * blob > 0.5)).all()
    # none above 0.5, the peak 0.45 >= HAND_MIN_PEAK: blob >= HAND_PEAK_SHARE, a disc of
    # radius 6 * sqrt(-2 ln 0.6) = 6.1 px, about 117 pixels
    assert 0.45 >= HAND_MIN_PEAK
    assert (region[1] == (blob >= HAND_PEAK_SHARE)).all() and 100 < region[1].sum() < 135
    assert not region[2].any()  # peak 0.2: no hand, so the method is not graspable


def test_batch_recall_equals_one_by_one(mug_frame, untrained_model):
    depth, K, _, _ = mug_frame
    rec = Recaller.load(untrained_model)
    flipped = depth[:, ::-1].copy()
    Kf = Intrinsics(K.fx, K.fy, K.width - 1 - K.cx, K.cy, K.width, K.height)
    many = rec.recall_many([depth, flipped], [K, Kf])
    for r, (d, k) in zip(many, [(depth, K), (flipped, Kf)]):
        one = rec.recall(d, k)
        for a, b in zip(r.methods, one.methods):
            assert a.channel == b.channel and a.certainty == pytest.approx(b.certainty, abs=1e-5)
            assert np.allclose(a.uv_frame, b.uv_frame)


@pytest.mark.realdata
@pytest.mark.skipif(not (REALDATA / "depth").exists(), reason="../shared/realdata absent")
def test_shipped_model_on_real_frames():
    """What the shipped model recalls on real RealSense frames, asserted where we know the
    answer: the red mug's handle is on the left in the image, the bowls have none."""
    root = REALDATA / "depth" / "tabletop_realsense"
    K = Intrinsics.load(root / "intrinsics.json")
    rec = Recaller.load()
    r = rec.recall(load_depth(root / "red_mug_depth.png"), K)
    us = np.nonzero(r.object_mask)[1]
    good = [m for m in r.methods if m.graspable]
    handle = [m for m in good if m.uv_frame[0] < np.percentile(us, 5)]
    assert handle, "no graspable method on the handle side"
    # the hand comes onto a left handle from the left: +x in the camera frame (the
    # handle grasps of synthesis come from above and outside: 0.46 of the approach
    # points at the body)
    assert handle[0].grasp_pose is not None and handle[0].grasp_pose.approach[0] > 0.25
    rim = [m for m in good if np.percentile(us, 30) < m.uv_frame[0] < np.percentile(us, 70)]
    assert rim, "no graspable method over the opening"
    for name in ("white_bowl", "green_bowl"):
        r = rec.recall(load_depth(root / f"{name}_depth.png"), K)
        us = np.nonzero(r.object_mask)[1]
        lo, hi = np.percentile(us, [5, 95])
        for m in r.methods:
            if m.graspable:  # no imaginary handle beside a bowl
                assert lo <= m.uv_frame[0] <= hi, f"{name}: channel {m.channel} off the bowl"


def test_shipped_model_finds_a_tab_bowl_whole_and_recalls_its_tab():
    """Rendered tab-handled bowls from 12 sides: one object each (the tab is not cut off
    as an object of its own), and a graspable method within the evaluation's 3 crop
    pixels of the tab's place wherever the tab faces the camera. The segmenter before
    the shipped one, which had not seen tab bowls, cut the tab off in 11 of 48 such
    views; the model before the tab kind recalled it in 2 % of the images."""
    from multigrasp.conventions import HIT_TOL_PX

    rec = Recaller.load()
    recalled = 0
    for seed in (0, 1):
        for az in (-80, -40, 0, 30, 60, 90):
            depth, K, T_wc, obj = render_frame(
                "tab_bowl", seed=seed, distance_m=0.8, azimuth_deg=az
            )
            results = rec.recall_objects(depth.astype(np.float32), K)
            assert len(results) == 1, f"seed {seed}, azimuth {az}: {len(results)} objects"
            r = results[0]
            tab = r.crop.from_frame(
                project(transform(np.linalg.inv(T_wc), obj.regions["tab"].point[None]), K)
            )[0]
            recalled += any(
                np.linalg.norm(m.uv_crop - tab) <= HIT_TOL_PX for m in r.methods if m.graspable
            )
    assert recalled >= 10, f"the tab recalled in {recalled} of 12 views"


def test_a_method_on_another_object_found_is_not_this_objects():
    from multigrasp.recall.results import GraspMethod, not_on_others

    own = np.zeros((40, 60), bool)
    own[10:30, 5:25] = True
    others = np.zeros_like(own)
    others[10:30, 28:50] = True  # a neighbour found beside it
    others[12:16, 20:24] = True  # the neighbour's mask reaching over this one's: not it

    def method(u, v, graspable=True):
        z = np.zeros((4, 4))
        return GraspMethod(0, np.zeros(2), np.array([u, v], float), None, z, 0.9, graspable)

    ms = [method(10, 20), method(30, 20), method(55, 5), method(22, 14), method(40, 20, False)]
    not_on_others(ms, own, others)
    assert [m.graspable for m in ms] == [True, False, True, True, False]
    assert "another object" in ms[1].reason and ms[4].reason is None


def test_a_method_outside_the_frame_is_not_graspable():
    from multigrasp.recall.results import GraspMethod, not_in_view

    def method(u, v, graspable=True):
        z = np.zeros((4, 4))
        return GraspMethod(0, np.zeros(2), np.array([u, v], float), None, z, 0.9, graspable)

    # a 30 x 40 frame (height, width): pixel centres 0..39 and 0..29
    ms = [method(0.0, 0.0), method(39.4, 29.4), method(12, -0.6), method(40.0, 10), method(5, 31)]
    ms.append(method(-3, 5, graspable=False))
    not_in_view(ms, (30, 40))
    assert [m.graspable for m in ms] == [True, True, False, False, False, False]
    assert "outside the frame" in ms[2].reason and ms[5].reason is None
