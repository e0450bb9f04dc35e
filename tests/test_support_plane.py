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
