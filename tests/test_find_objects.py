"""Finding the objects that stand on the support, and telling touching ones apart
(frames.objects, frames.split, frames.masks)."""

import numpy as np
import pytest

from multigrasp.camera import Intrinsics, project, transform
from multigrasp.frames.objects import find_objects


def _whole_frame_objects(depth, K, plane):
    """find_objects' steps on the whole frame, by scipy: the reference for its window."""
    from scipy import ndimage

    from multigrasp.frames.masks import MIN_OBJECT_PX
    from multigrasp.frames.objects import MAX_HOLE_HEIGHT_M
    from multigrasp.frames.support import MAX_HEIGHT_M, TABLE_TOL_MM, height_map

    valid = depth > 0
    along, c = height_map(depth, K, plane), plane[1]
    above = valid & (along >= c + 1.5 * TABLE_TOL_MM / 1000) & (along <= c + MAX_HEIGHT_M)
    dil = ndimage.binary_dilation(above, iterations=2)
    above |= valid & ndimage.binary_fill_holes(dil) & ~dil & (along < c + MAX_HOLE_HEIGHT_M)
    core, n = ndimage.label(ndimage.binary_opening(above, iterations=2))
    full, _ = ndimage.label(ndimage.binary_dilation(above, iterations=2))
    keep = {int(full[core == i][0]) for i in range(1, n + 1) if (core == i).sum() >= MIN_OBJECT_PX}
    return sorted(((full == f) & above).tobytes() for f in keep)


def _scenes():
    from multigrasp.bench.timing import sample_frames
    from multigrasp.synth.scene import render_group

    yield from sample_frames()
    for i, placements in enumerate(
        [
            [
                ("cylinder_mug", (0.0, 0.0), 0.0),
                ("bowl", (0.2, 0.05), 1.0),
                ("kettle", (-0.25, 0.1), 2.0),
            ],
            [("round_can", (0.0, 0.0), 0.5), ("straight_cup", (0.09, 0.0), 0.0)],  # touching
            [("tumbler", (0.0, 0.0), 0.0), ("barrel_mug", (0.9, 0.3), 0.0)],  # one cut by the frame
        ]
    ):
        depth, K, _, _, _ = render_group(placements, seed=i, distance_m=0.8)
        yield depth.astype(np.float32), K


def test_object_found_where_it_stands(mug_frame):
    depth, K, T_wc, obj = mug_frame
    masks = find_objects(depth.astype(np.float32), K)
    assert masks
    vs, us = np.nonzero(masks[0])
    centre = project(transform(np.linalg.inv(T_wc), obj.mesh.bounds.mean(0)[None]), K)[0]
    assert abs(us.mean() - centre[0]) < 15 and abs(vs.mean() - centre[1]) < 15
    # the table is not part of the object
    assert masks[0].sum() < 0.1 * depth.size


@pytest.mark.parametrize(
    "name, seed", [("bowl", 3), ("cylinder_mug", 3), ("wide_cup", 1), ("round_container", 2)]
)
def test_an_open_vessel_is_found_whole(name, seed):
    # a bowl's floor lies within the table's tolerance, and a rim seen edge-on is thin:
    # both once cut open vessels in two; the mask must cover the object as one
    from multigrasp.synth.scene import render_group

    depth, K, _, _, inst = render_group([(name, (0.0, 0.0), 0.0)], seed, distance_m=0.9)
    masks = find_objects(depth.astype(np.float32), K)
    assert len(masks) == 1
    truth = inst == 1
    iou = (masks[0] & truth).sum() / (masks[0] | truth).sum()
    assert iou > 0.8, iou  # the finder before this rule failed all four


def test_objects_found_exactly_even_at_the_frame_border():
    # a camera looking straight down at a table 1 m away; two boxes 5 cm tall, one cut
    # by the frame's corner: each mask is exactly its box, nearest the centre first
    K = Intrinsics(365.0, 365.0, 256.0, 212.0, 512, 424)
    depth = np.full((424, 512), 1000.0, np.float32)
    depth[0:30, 0:40] = 950.0
    depth[200:240, 250:280] = 950.0
    depth[100, 100] = 0.0  # a hole in the table is not an object
    masks = find_objects(depth, K)
    assert len(masks) == 2
    want = np.zeros_like(masks[0])
    want[200:240, 250:280] = True
    assert np.array_equal(masks[0], want)
    want[:] = False
    want[0:30, 0:40] = True
    assert np.array_equal(masks[1], want)
    assert find_objects(np.full((424, 512), 1000.0, np.float32), K) == []


def test_objects_found_in_their_window_equal_those_of_the_whole_frame():
    # the finder works in a window around the cleaned mask; the same steps on the whole
    # frame (by scipy) must give the same masks, objects at the frame's edge included
    from multigrasp.frames.support import fit_table

    counts = []
    for depth, K in _scenes():
        plane = fit_table(depth, K)
        got = find_objects(depth, K, plane=plane, split=False)
        assert sorted(m.tobytes() for m in got) == _whole_frame_objects(depth, K, plane)
        counts.append(len(got))
    assert max(counts) >= 2 and min(counts) >= 1, counts


def test_touching_objects_are_told_apart_and_a_mug_stays_whole():
    # two cups side by side, bodies 2 mm apart, seen from the front: one connected
    # region in the image; the circles their points make seen from above split it
    from multigrasp.synth.catalogue import make_object
    from multigrasp.synth.scene import render_group

    for a, b, seed in [("straight_cup", "tumbler", 0), ("cylinder_mug", "round_can", 1)]:
        rng = np.random.default_rng([seed, 104729])  # render_group's: the same objects
        ra, rb = make_object(a, rng).radius, make_object(b, rng).radius
        gap = ra + rb + 0.002
        depth, K, _, _, inst = render_group(
            [(a, (0.0, 0.0), 0.0), (b, (0.0, gap), 0.0)], seed, azimuth_deg=0.0
        )
        depth = depth.astype(np.float32)
        assert len(find_objects(depth, K, split=False)) == 1  # merged without the split
        masks = find_objects(depth, K)
        assert len(masks) == 2
        for i in (1, 2):
            iou = max((m & (inst == i)).sum() / (m | (inst == i)).sum() for m in masks)
            assert iou > 0.8, (a, b, i, iou)
    for name in ("cylinder_mug", "large_loop_mug", "kettle", "round_can"):
        depth, K, _, _, inst = render_group([(name, (0.0, 0.0), 0.5)], 3)
        assert len(find_objects(depth.astype(np.float32), K)) == 1, name  # a handle is no body


@pytest.mark.parametrize("seed", range(6))
def test_opencv_morphology_and_labelling_equal_scipys(seed):
    from scipy import ndimage

    from multigrasp.frames.masks import dilated, label4, opened

    rng = np.random.default_rng(seed)
    m = rng.random((61, 83)) < (0.3 + 0.1 * seed)  # noisy blobs touching every border
    m[:, :3] = seed % 2 == 0
    assert np.array_equal(opened(m), ndimage.binary_opening(m, iterations=2))
    assert np.array_equal(dilated(m), ndimage.binary_dilation(m, iterations=2))
    labels, n = label4(m)
    ref, n_ref = ndimage.label(m)
    assert n == n_ref
    # the same regions, whatever their numbers: a one-to-one map between the labels
    pairs = np.unique(np.stack([labels[m], ref[m]], 1), axis=0)
    assert len(pairs) == n and len(np.unique(pairs[:, 0])) == n == len(np.unique(pairs[:, 1]))


def test_objects_apart_but_one_region_in_the_image_are_told_apart():
    # one object 3 cm in front of another (handles and spouts included), seen along the
    # line between them: the front one hides part of the other, so the image shows one
    # region; split_apart alone (no circles) cuts it at the depth jump of the front
    # one's outline, and the 3 cm gap seen from above keeps the two pieces apart
    from multigrasp.frames.split import split_apart
    from multigrasp.frames.support import fit_table
    from multigrasp.synth.catalogue import make_object
    from multigrasp.synth.scene import render_group

    for a, b, seed in [
        ("kettle", "bucket", 0),
        ("back_handle_can", "cylinder_mug", 1),
        ("rect_container", "round_teapot", 1),
    ]:
        rng = np.random.default_rng([seed, 104729])
        oa, ob = make_object(a, rng), make_object(b, rng)
        reach = [np.hypot(*o.mesh.vertices[:, :2].T).max() for o in (oa, ob)]
        behind = -(sum(reach) + 0.03)
        depth, K, _, _, inst = render_group(
            [(a, (0.0, 0.0), 0.0), (b, (behind, 0.01), 1.0)], seed, azimuth_deg=0.0
        )
        depth = depth.astype(np.float32)
        (region,) = find_objects(depth, K, split=False)
        parts = split_apart(region, depth, K, fit_table(depth, K))
        assert len(parts) == 2, (a, b)
        for i in (1, 2):
            iou = max((m & (inst == i)).sum() / (m | (inst == i)).sum() for m in parts)
            assert iou > 0.8, (a, b, i, iou)
        masks = find_objects(depth, K)  # and with the circles after it
        assert len(masks) == 2, (a, b)


@pytest.mark.parametrize(
    "name, seed, elevation, distance",
    [
        ("serving_bowl", 0, 45.0, 1.2),  # these two are cut at the rim into two pieces
        ("serving_bowl", 5, 35.0, 1.0),
        ("wide_cup", 2, 60.0, 0.9),
        ("bowl", 2, 35.0, 0.9),
        ("large_pitcher", 2, 35.0, 0.9),
        ("kettle", 2, 60.0, 0.9),
    ],
)
def test_an_open_vessel_seen_into_stays_one_object(name, seed, elevation, distance):
    # seen from above its rim, a vessel's inside and outside can be cut apart by the
    # depth jump at the near rim; they are one object again (the inside lies in the
    # circle of the outside): the mask is the one found without splitting
    from multigrasp.synth.scene import render_group

    depth, K, _, _, inst = render_group(
        [(name, (0.0, 0.0), 0.3)], seed, elevation_deg=elevation, distance_m=distance
    )
    depth = depth.astype(np.float32)
    masks = find_objects(depth, K)
    assert len(masks) == 1, name
    assert np.array_equal(masks[0], find_objects(depth, K, split=False)[0])
    t = inst == 1
    assert (masks[0] & t).sum() / (masks[0] | t).sum() > 0.65


def test_an_object_beside_a_body_that_makes_no_circle_of_its_own_is_found(monkeypatch):
    # the 26th table of the clutter benchmark (seed 0): six objects, a box beside a large
    # pitcher among them; the box makes no circle, so the pitcher's mask took it too;
    # the pixels well outside every body's disc that stand on the table and are wider
    # than a handle are another object, and the pitcher is found whole
    from multigrasp.frames import split
    from multigrasp.synth.catalogue import FIXED_TYPES
    from multigrasp.synth.scene import clutter_table, render_placed

    rng = np.random.default_rng([0, 31337])
    before_tabs = [t for t in FIXED_TYPES if t != "tab_bowl"]  # the types when it was found
    for _ in range(26):
        objects, poses, view = clutter_table(rng, before_tabs)
        render_seed = int(rng.integers(1 << 30))
    depth, K, _, _, inst = render_placed(
        objects, poses, np.random.default_rng(render_seed), "kinect_v2", True, *view
    )
    depth = depth.astype(np.float32)
    i = [o.type_name for o in objects].index("large_pitcher")
    truth = inst == i + 1

    def best():
        return max((m & truth).sum() / (m | truth).sum() for m in find_objects(depth, K))

    assert best() > 0.9
    monkeypatch.setattr(split, "REST_M", 99.0)  # without the rule it stays merged
    assert best() < 0.7


def test_a_part_seen_beyond_its_bodys_shadow_is_joined_to_it():
    from multigrasp.frames.objects import join_parts

    # a body (60 x 60 px at 500 mm) and a handle (20 x 10 px) 8 px to its left; between
    # them the shadow the body casts: no depth
    depth = np.full((120, 160), 900.0)  # the table behind
    body = np.zeros(depth.shape, bool)
    body[30:90, 60:120] = True
    part = np.zeros_like(body)
    part[50:70, 42:52] = True
    depth[body], depth[part] = 500.0, 520.0
    depth[40:80, 52:60] = 0.0
    joined = join_parts([body, part], depth)
    assert len(joined) == 1 and np.array_equal(joined[0], body | part)
    # the table seen between them: two objects
    seen = depth.copy()
    seen[40:80, 52:60] = 900.0
    assert len(join_parts([body, part], seen)) == 2
    # far behind the body's edge (a shadow on the table behind it): two objects
    behind = depth.copy()
    behind[part] = 600.0
    assert len(join_parts([body, part], behind)) == 2
    # as large as a body of its own: two objects
    big = np.zeros_like(body)
    big[20:100, 2:52] = True
    other = depth.copy()
    other[big] = 510.0
    assert len(join_parts([body, big], other)) == 2
