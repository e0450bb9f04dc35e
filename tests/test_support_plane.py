"""The support plane: the plane the objects stand on, not the largest one in view."""

import numpy as np
import pytest

from multigrasp.camera import Intrinsics
from multigrasp.frames.objects import find_objects
from multigrasp.frames.support import fit_table

K = Intrinsics(500.0, 500.0, 319.5, 239.5, 640, 480)


def _disc(depth, u, v, r, z_mm):
    vs, us = np.mgrid[: depth.shape[0], : depth.shape[1]]
    depth[(us - u) ** 2 + (vs - v) ** 2 <= r * r] = z_mm


def _cups(depth, z_mm, centres):
    for u, v in centres:  # cups seen from straight above: their tops, 8-10 cm high
        _disc(depth, u, v, 28, z_mm)


def test_a_table_smaller_than_the_floor_around_it_is_the_support():
    # top-down at 1.0 m over the floor; a table 0.3 m high fills 40 % of the frame
    depth = np.full((480, 640), 1000.0, np.float32)
    depth[:, :256] = 700.0
    _cups(depth, 620.0, [(80, 120), (170, 300), (90, 400)])
    plane = fit_table(depth, K)
    assert plane[0] == pytest.approx([0, 0, -1], abs=1e-3)
    assert plane[1] == pytest.approx(-0.7, abs=1e-3)  # the table, not the floor (-1.0)
    assert len(find_objects(depth, K, plane=plane)) == 3


def test_a_board_on_the_table_is_the_support_of_what_stands_on_it():
    # a 6 cm board covering a third of the table; a cup on the board
    depth = np.full((480, 640), 1000.0, np.float32)
    depth[100:380, 120:480] = 940.0
    _cups(depth, 860.0, [(300, 240)])
    plane = fit_table(depth, K)
    assert plane[1] == pytest.approx(-0.94, abs=1e-3)
    masks = find_objects(depth, K, plane=plane)
    assert len(masks) == 1 and abs(masks[0].sum() - np.pi * 28**2) < 0.05 * np.pi * 28**2


def test_box_tops_at_one_height_are_no_support_for_the_cups_beside_them():
    # the tops of three 8 cm boxes make a plane of 14 % of the frame; the cups beside
    # them, 10 cm tall, stand on the table
    depth = np.full((480, 640), 1000.0, np.float32)
    for u0 in (40, 260, 480):
        depth[40:180, u0 : u0 + 120] = 920.0
    _cups(depth, 900.0, [(100, 330), (320, 330), (540, 330)])
    plane = fit_table(depth, K)
    assert plane[1] == pytest.approx(-1.0, abs=1e-3)
    assert len(find_objects(depth, K, plane=plane)) == 6  # three boxes, three cups


def test_a_flat_region_the_segmenter_cut_is_split_by_geometry_and_a_tall_one_is_not():
    from multigrasp.frames.objects import FLAT_M, flat_by_geometry
    from multigrasp.frames.support import height_map

    # a spoon lying on a table 1 m below the camera: 2 cm high, one piece; a can 8 cm high
    depth = np.full((480, 640), 1000.0, np.float32)
    depth[200:220, 100:400] = 980.0
    depth[300:380, 450:530] = 920.0
    plane = fit_table(depth, K)
    along = height_map(depth, K, plane)
    spoon, can = np.zeros((480, 640), bool), np.zeros((480, 640), bool)
    spoon[200:220, 100:400] = True
    can[300:380, 450:530] = True
    halves = []
    for region, mid in ((spoon, 250), (can, 490)):
        left, right = region.copy(), region.copy()
        left[:, mid:], right[:, :mid] = False, False
        halves += [left, right]  # what a segmenter that learnt upright vessels might do
    out = flat_by_geometry([spoon, can], halves, depth, K, plane, along)
    assert 0.02 < FLAT_M
    assert any((m == spoon).all() for m in out)  # the spoon whole again
    assert sum((m & can).any() for m in out) == 2  # the can's cut is the segmenter's


def test_the_table_is_kept_while_the_camera_has_not_moved():
    from multigrasp.frames.support import fit_table, table_share

    K = Intrinsics(365.0, 365.0, 256.0, 212.0, 512, 424)
    depth = np.full((424, 512), 1000.0, np.float32)  # a table 1 m below a camera facing it
    depth[200:240, 250:280] = 950.0
    plane = fit_table(depth, K)
    assert plane[0] == pytest.approx([0, 0, -1], abs=1e-6) and plane[1] == pytest.approx(-1.0)
    kept = fit_table(depth, K, previous=(plane, table_share(depth, K, plane)))
    assert kept[1] == pytest.approx(plane[1], abs=1e-6)
    # the camera moved 10 cm: the old plane holds none of the points; a new one is fitted
    moved = depth + 100.0
    refit = fit_table(moved, K, previous=(plane, table_share(depth, K, plane)))
    assert table_share(moved, K, plane) == 0.0 and refit[1] == pytest.approx(-1.1, abs=1e-4)
