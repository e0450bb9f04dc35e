"""The real-frame benchmark: its scorer worked out by hand, its 3-D checks on a flat
frame, and the shipped model on the real frames of ../shared/realdata."""

import json

import cv2
import numpy as np
import pytest

from conftest import REALDATA
from multigrasp.camera import Crop, Intrinsics
from multigrasp.evaluation.real import (
    LabelledObject,
    LabelsError,
    behind_front_mm,
    behind_surface_mm,
    read_labels,
    score_frame,
)
from multigrasp.hand.configuration import HandConfiguration, below_support_mm
from multigrasp.recall.results import GraspMethod, RecallResult


def _method(channel, uv, graspable=True):
    uv = np.array(uv, float)
    return GraspMethod(channel, uv, uv, None, np.zeros((4, 4)), 0.9, graspable)


def _result(box, methods):
    mask = np.zeros((100, 100), bool)
    u0, v0, u1, v1 = box
    mask[v0:v1, u0:u1] = True
    return RecallResult(methods, Crop(0, 0, 1, 1, 4), np.zeros((4, 4)), mask, None)


def test_objects_are_matched_and_scored_as_worked_out_by_hand():
    a = LabelledObject("mug", ["rim", "handle"], (10, 10, 40, 40), (40, 20, 50, 30))
    b = LabelledObject("bowl", ["rim"], (60, 60, 90, 90), None)
    on_a = [_method(0, (25, 25)), _method(1, (45, 25)), _method(2, (70, 20))]
    on_b = [_method(0, (75, 75)), _method(1, (99, 50)), _method(2, (20, 20), False)]
    got = score_frame([_result((10, 10, 50, 40), on_a), _result((55, 55, 95, 95), on_b)], [a, b])
    # the mug: its mask box is its labelled extent (body and handle); the handle method
    # lies in the handle box, channel 2 at (70, 20) in neither box (8 px slack)
    assert got[0]["object_id"] == 0 and got[0]["box_iou"] == pytest.approx(1.0)
    assert got[0]["whole"] and got[0]["handle_recalled"] and got[0]["off_object"] == [2]
    assert not got[0]["invented_handle"]
    # the bowl: box 40 x 40 around a 30 x 30 label, IoU 900 / 1600; channel 1 at u = 99
    # is past the body box's 90 + 8: off the object, a handle where it has none
    assert got[1]["box_iou"] == pytest.approx(900 / 1600) and got[1]["box_cover"] == 1.0
    assert got[1]["whole"] and got[1]["off_object"] == [1] and got[1]["invented_handle"]
    # both labelled objects in one found object: merged
    merged = score_frame([_result((5, 5, 95, 95), on_a)], [a, b])
    assert merged[0]["merged_with"] == ["bowl"] and merged[1]["merged_with"] == ["mug"]
    assert not merged[1]["whole"]  # box cover 1 but IoU 900 / 8100
    # the mug's two methods lie on the mug: for the bowl merged with it they are not off
    # any object (the merge is the fault); channel 2 at (70, 20) is off both
    assert merged[0]["off_object"] == [2] and merged[1]["off_object"] == [2]


def test_the_3d_checks_on_a_flat_frame_at_one_metre():
    K = Intrinsics(500.0, 500.0, 50.0, 50.0, 100, 100)
    depth = np.full((100, 100), 1000.0, np.float32)
    centre = (50.0, 50.0)
    depth[48:53, 52:60] = 900.0  # a handle 10 cm in front, 2 px right of the centre
    assert behind_front_mm([0, 0, 1.0], centre, depth, K) == pytest.approx(100.0)
    assert behind_front_mm([0, 0, 1.0], (30.0, 30.0), depth, K) == pytest.approx(0.0)
    assert behind_front_mm([0, 0, 1.0], (300, 300), depth, K) is None  # off the frame
    depth[48:53, 52:60] = 1000.0
    assert behind_surface_mm([0, 0, 1.01], depth, K) == pytest.approx(10.0, abs=1e-3)
    assert behind_surface_mm([0, 0, 0.9], depth, K) == pytest.approx(-100.0, abs=1e-3)
    assert behind_surface_mm([5.0, 0, 1.0], depth, K) is None  # its ray leaves the frame
    # a hand whose palm faces the table (the camera's +z): its capsules reach down a
    # few cm below the palm; 10 cm above the table it stays clear, on it it does not
    up = np.array([0.0, 0.0, -1.0])
    for palm_z, below in ((0.9, False), (0.995, True)):
        cfg = HandConfiguration(np.eye(3), np.array([0, 0, palm_z]), np.zeros(20), 1.0)
        assert (below_support_mm(cfg, (up, -1.0)) > 0) == below


def test_a_point_is_checked_where_it_lies_not_at_its_methods_pixel():
    """A peak on a hole of the sensor: recall moved its point onto the surface 6 px
    away; the check looks near the point's own pixel, where the surface is seen."""
    from multigrasp.evaluation.real import method_checks

    K = Intrinsics(500.0, 500.0, 50.0, 50.0, 100, 100)
    depth = np.full((100, 100), 1000.0, np.float32)
    depth[40:61, 40:55] = 0.0  # a hole around the method's pixel (50, 50)
    m = _method(0, (50, 50))
    m.point_m = np.array([0.012, 0.0, 1.0])  # frame pixel (56, 50): seen, at 1 m
    got = method_checks(m, depth, K, None)
    assert got["point_behind_mm"] == pytest.approx(0.0) and not got["point_off"]
    m.point_m = np.array([0.0, 0.0, 1.0])  # at the hole itself: nothing seen to check
    assert method_checks(m, depth, K, None)["point_off"]


def test_labels_files_are_checked(tmp_path):
    bad = tmp_path / "labels.json"
    for text, says in [
        ("{", "not valid JSON"),
        ('{"frames": []}', "at least one frame"),
        ('{"frames": [{"file": "a.png"}]}', "missing or malformed"),
        (
            '{"frames": [{"file": "a", "intrinsics": "k", "objects": '
            '[{"name": "x", "kinds": ["lid"], "body": [0, 0, 5, 5]}]}]}',
            "unknown grasp kinds",
        ),
        (
            '{"frames": [{"file": "a", "intrinsics": "k", "objects": '
            '[{"name": "x", "kinds": [], "body": [5, 0, 1, 5]}]}]}',
            "u0 < u1",
        ),
    ]:
        bad.write_text(text)
        with pytest.raises(LabelsError, match=says):
            read_labels(bad)
    with pytest.raises(LabelsError, match="no such labels file"):
        read_labels(tmp_path / "none.json")


@pytest.mark.realdata
@pytest.mark.skipif(not (REALDATA / "depth").exists(), reason="../shared/realdata absent")
def test_shipped_model_on_the_labelled_real_frames():
    """What holds for any good model: every frame is recalled; an object that stands alone
    on its support (one-object and raised-board frames) is found whole and has a
    graspable method on its body, and none off it."""
    from multigrasp.evaluation.real import evaluate_real
    from multigrasp.recall.recaller import Recaller

    res, _ = evaluate_real(Recaller.load(), REALDATA / "depth", progress=False)
    labels = json.loads((REALDATA / "depth" / "labels.json").read_text())
    assert res["totals"]["frames"] == len(labels["frames"]) and res["totals"]["frames_failed"] == 0
    alone = [f for f in res["frames"] if len(f["objects"]) == 1 and f["scene"] != "clutter"]
    assert len(alone) >= 10
    for f in alone:
        (o,) = f["objects"]
        if o["whole_expected"]:
            assert o["whole"], (f["file"], o["box_cover"], o["box_iou"])
            assert o["body_recalled"] and not o["off_object"], f["file"]
    for f in res["frames"]:  # no graspable method where the camera saw nothing
        h, w = cv2.imread(str(REALDATA / "depth" / f["file"]), cv2.IMREAD_UNCHANGED).shape[:2]
        for m in f["methods"]:
            u, v = m["uv_frame"]
            assert -0.5 <= u < w - 0.5 and -0.5 <= v < h - 0.5, (f["file"], u, v)


def test_recall_backs_a_hand_out_of_the_seen_surface_along_its_approach():
    from dataclasses import replace

    from multigrasp.hand.configuration import (
        BACK_OFF_STEP_M,
        BEHIND_MM,
        THROUGH_TABLE_MM,
        back_off,
        below_support_mm,
    )
    from multigrasp.hand.surface import behind_mm

    # the crop shows a table 1 m away, straight ahead; the hand's palm faces it (+z)
    K = Intrinsics(100.0, 100.0, 32.0, 32.0, 64, 64)
    crop, depth = Crop(0.0, 0.0, 1.0, 1.0, 64), np.full((64, 64), 1000.0, np.float32)
    table = (np.array([0.0, 0.0, -1.0]), -1.0)
    into = HandConfiguration(np.eye(3), np.array([0.0, 0.0, 1.02]), np.zeros(20), 1.0)
    assert behind_mm(into.position_m, depth, crop, K) == pytest.approx(20.0)

    def clear(c):
        return behind_mm(c.position_m, depth, crop, K) <= BEHIND_MM and (
            below_support_mm(c, table) <= THROUGH_TABLE_MM
        )

    out = back_off(into, depth, crop, K, table)
    assert into.clear is None  # not checked yet
    assert clear(out) and out.backed_off_m > 0 and out.clear
    assert out.position_m == pytest.approx(into.position_m - [0, 0, out.backed_off_m])
    one_less = out.backed_off_m - BACK_OFF_STEP_M
    assert not clear(replace(into, position_m=into.position_m - [0, 0, one_less]))
    # a grasp of the far side: its approach points at the camera, backing off goes deeper
    far = HandConfiguration(
        np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 1.02]), np.zeros(20), 1.0
    )
    stays = back_off(far, depth, crop, K, table)
    assert stays.clear is False and not clear(stays)
    assert stays.backed_off_m == 0.0 and np.array_equal(stays.position_m, far.position_m)
    # a hand already clear is not moved
    free = HandConfiguration(np.eye(3), np.array([0.0, 0.0, 0.9]), np.zeros(20), 1.0)
    kept = back_off(free, depth, crop, K, table)
    assert kept.backed_off_m == 0.0 and kept.clear


def test_recall_clears_its_hands_against_the_whole_frame(monkeypatch):
    # the hand check sees the frame, not only the network's crop: a wrist or pre-grasp
    # beyond the crop's edge is still checked
    from multigrasp.assets import SAMPLES
    from multigrasp.frames.depth import load_depth
    from multigrasp.recall import recaller as R

    seen = []
    real = R.back_off

    def spy(cfg, depth_mm, crop, K, plane=None, hole_px=0):
        seen.append((depth_mm.shape, crop.size, hole_px))
        return real(cfg, depth_mm, crop, K, plane, hole_px)

    monkeypatch.setattr(R, "back_off", spy)
    depth = load_depth(sorted(SAMPLES.glob("*_depth.png"))[0])
    r = R.Recaller.load().recall(depth, Intrinsics.load(SAMPLES / "intrinsics.json"))
    assert seen and all(s == (depth.shape, depth.shape[0], 2) for s in seen)
    assert all(m.configuration.clear is not None for m in r.methods if m.configuration)


def test_a_pregrasp_beyond_the_crops_edge_is_checked_against_the_frame():
    from multigrasp.hand.configuration import back_off

    # a table 1 m away and, at the right of the frame, a box top 0.6 m away; the crop is
    # the frame's centre (u, v 68-131)
    K = Intrinsics(200.0, 200.0, 100.0, 100.0, 200, 200)
    frame = np.full((200, 200), 1000.0, np.float32)
    frame[:, 170:] = 600.0
    crop = Crop(68.0, 68.0, 1.0, 1.0, 64)
    crop_image = frame[68:132, 68:132].copy()
    # the wrist 10 cm in front of the table, off the crop; its pre-grasp 10 cm back
    # along the approach lands behind the box top (u 176, 0.82 m deep)
    R = np.array([[0.8, 0.0, -0.6], [0.0, 1.0, 0.0], [0.6, 0.0, 0.8]])
    cfg = HandConfiguration(R, np.array([0.25, 0.0, 0.9]), np.zeros(20), 1.0)
    assert K.fx * cfg.pregrasp_position()[0] / cfg.pregrasp_position()[2] + K.cx > 170
    # the crop sees neither point: nothing to clear
    assert back_off(cfg, crop_image, crop, K).clear
    # the frame sees the pre-grasp inside the box: backing off (away from the table,
    # toward the box) never clears it
    whole = Crop(0.0, 0.0, 1.0, 1.0, 200)
    assert back_off(cfg, frame, whole, K, hole_px=2).clear is False
