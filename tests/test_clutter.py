"""The clutter evaluation: its tables are what it says, and its measures respond to what
the finder does."""

import numpy as np

from multigrasp.evaluation import clutter
from multigrasp.synth import scene as synth_scene
from multigrasp.synth.scene import clutter_table


def test_tables_have_two_to_six_objects_that_do_not_overlap_and_some_touch():
    rng = np.random.default_rng(0)
    gaps, counts = [], []
    for _ in range(20):
        objects, poses, view = clutter_table(rng)
        counts.append(len(objects))
        xy = [T[:2, 3] for T in poses]
        for i in range(len(xy)):
            near = min(
                np.linalg.norm(xy[i] - xy[j]) - objects[i].radius - objects[j].radius
                for j in range(len(xy))
                if j != i
            )
            gaps.append(near)
        assert 0.8 <= view[0] <= 1.3 and 30 <= view[1] <= 60
    assert min(counts) >= 2 and max(counts) <= 6 and len(set(counts)) >= 4
    gaps = np.array(gaps)
    assert gaps.min() >= 0.0  # bodies never overlap
    assert (gaps < 0.005).mean() > 0.3 and (gaps > 0.01).mean() > 0.2  # touching and apart


def test_objects_set_apart_are_segmented_and_touching_ones_are_counted_as_merged(monkeypatch):
    from multigrasp.recall.recaller import Recaller

    # the shipped networks (the measures need methods to count), the geometric split
    geometric = Recaller.load(segmenter="off")
    monkeypatch.setattr(synth_scene, "CLUTTER_TOUCH_SHARE", 0.0)
    monkeypatch.setattr(synth_scene, "CLUTTER_GAP_M", (0.1, 0.12))
    apart = clutter.evaluate_clutter(geometric, scenes=3, seed=1, progress=False)
    assert apart["objects_seen"] >= 6
    # apart, most are found whole (those seen in front of another merge with it)
    assert apart["segmented_iou_0.8"] >= 60.0, apart
    monkeypatch.setattr(synth_scene, "CLUTTER_TOUCH_SHARE", 1.0)
    touching = clutter.evaluate_clutter(geometric, scenes=3, seed=1, progress=False)
    assert touching["segmented_iou_0.8"] < apart["segmented_iou_0.8"]
    assert 0.0 <= touching["coverage"] <= touching["coverage_alone"] <= 100.0
    assert "segmented with IoU" in clutter.clutter_text(touching)
    # the objects found whole are either partly hidden or in view, never both
    n_h, n_v = touching["kinds_partly_hidden"], touching["kinds_in_view"]
    assert n_h + n_v > 0
    parts = [
        (touching[f"coverage_{k}"] or 0.0) * n
        for k, n in (("partly_hidden", n_h), ("in_view", n_v))
    ]
    assert np.isclose(sum(parts) / (n_h + n_v), touching["coverage_segmented"])
    lost = touching["lost_in_clutter"]
    assert sum(lost["kinds"].values()) == sum(lost["causes"].values()) >= lost["place_on_neighbour"]
    # the segmenter finds more of the touching objects whole than the geometric split
    learned = clutter.evaluate_clutter(Recaller.load(), scenes=3, seed=1, progress=False)
    assert learned["segmented_iou_0.8"] > touching["segmented_iou_0.8"], (learned, touching)


def test_a_handle_with_a_neighbour_at_it_is_not_afforded_in_the_clutter():
    from multigrasp.synth.catalogue import make_object
    from multigrasp.synth.labels import BLOCK_M, camera_azimuth

    mug = make_object("cylinder_mug", np.random.default_rng(3))
    glass = make_object("tall_glass", np.random.default_rng(4))
    T_cw = np.eye(4)
    T_cw[:3, 3] = [0.0, 0.0, 1.0]  # a camera 1 m above, looking down
    handle = mug.afforded_point("handle", camera_azimuth(T_cw, np.eye(4)))
    out = handle[:2] / np.linalg.norm(handle[:2])

    def free(gap_m):  # the glass's body this far beyond the handle's place, outward
        T = np.eye(4)
        T[:2, 3] = handle[:2] + out * (glass.radius + gap_m)
        return dict(zip(mug.regions, clutter._free_kinds([mug, glass], [np.eye(4), T], 0, T_cw)))

    assert free(0.005)["handle"] is False and free(0.005)["rim"] is True
    assert free(BLOCK_M + 0.02)["handle"] is True


def test_coverage_is_counted_per_kind_whatever_the_order_of_an_objects_regions():
    """A teapot lists its knob before its handle, the evaluation's kinds go the other
    way: a channel on the handle covers the handle, not the knob."""
    from types import SimpleNamespace

    from multigrasp.camera import PRESETS, look_at, metric_crop
    from multigrasp.synth.catalogue import make_object

    pot = make_object("round_teapot", np.random.default_rng(0))
    assert list(pot.regions) == ["knob", "handle"]
    K = PRESETS["kinect_v2"]
    T_cw = np.linalg.inv(look_at(np.array([0.9, 0.3, 0.5]), np.array([0.0, 0.0, 0.08])))
    uv = clutter._places(pot, np.eye(4), T_cw, K)
    crop = metric_crop(uv.mean(axis=0), 0.9, K)
    on_handle = SimpleNamespace(channel=0, uv_crop=crop.from_frame(uv[1]), certainty=0.9)
    r = SimpleNamespace(crop=crop, methods=[on_handle])
    got = clutter._measured(r, pot, uv, 0.5, 3.0, 2.0)
    assert [c for c, _, _ in got] == [False, True]
    assert got[1][1] < 1e-6 and got[0][1] > 3.0  # the nearest channel's distances
