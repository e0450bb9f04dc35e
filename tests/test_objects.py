"""Procedural objects: parameter ranges, real hollow geometry, grasp regions."""

import numpy as np
import pytest

from multigrasp.synth.catalogue import TYPES, make_object
from multigrasp.synth.objects import FAMILIES, GRASP_KINDS
from multigrasp.synth.shapes import OpenBox, Revolved, Slab, Tube

OPEN_TOP = {n for n, t in TYPES.items() if t.family in ("cup_with_handle", "cup_without_handle")}
OPEN_TOP |= {"round_container", "rect_container", "bowl", "serving_bowl", "bucket", "tab_bowl"}


def test_catalogue_covers_the_papers_categories():
    assert len(TYPES) >= 19
    assert {t.family for t in TYPES.values()} == set(FAMILIES)


@pytest.mark.parametrize("name", list(TYPES))
def test_type_within_ranges_and_watertight(name):
    for seed in range(3):
        obj = make_object(name, np.random.default_rng(seed))
        assert 0.025 <= obj.radius <= 0.125, obj.radius  # a 25 cm serving bowl at most
        assert 0.03 <= obj.height <= 0.29, obj.height  # a 3 cm tray, a 28 cm pitcher
        if "wall" in obj.params:
            assert 0.002 <= obj.params["wall"] <= 0.006
        assert obj.mesh.is_watertight
        assert set(obj.affords) <= set(GRASP_KINDS) and obj.affords
        # grasp centres lie within the object's bounds (the rim centre is in the opening)
        pts = np.array([r.point for r in obj.regions.values()])
        lo, hi = obj.mesh.bounds
        assert np.all((pts >= lo - 1e-3) & (pts <= hi + 1e-3))


@pytest.mark.parametrize("name", sorted(OPEN_TOP))
def test_open_vessels_are_hollow_with_an_inner_bottom(name):
    obj = make_object(name, np.random.default_rng(0))
    H = obj.height
    bottom = obj.params["bottom"]
    # the cavity above the inner bottom is air; the base below it is solid
    assert obj.sdf(np.array([[0.0, 0.0, 0.5 * (bottom + H)]]))[0] > 0.005
    assert obj.sdf(np.array([[0.0, 0.0, 0.5 * bottom]]))[0] < 0
    # a ray straight down the axis lands on the inner bottom, not at the base
    hit, _, _ = obj.mesh.ray.intersects_location([[0, 0, H - 1e-3]], [[0, 0, -1.0]])
    assert hit[:, 2].max() == pytest.approx(bottom, abs=1e-4)


@pytest.mark.parametrize(
    "name", [n for n in TYPES if "handle" in make_object(n, np.random.default_rng(0)).regions]
)
def test_handle_loop_lets_a_finger_through(name):
    # the middle of the loop opening is at least a finger's radius (8 mm) from all surfaces
    for seed in range(3):
        obj = make_object(name, np.random.default_rng(seed))
        inside = obj.lookalikes["handle_inside"][0]
        assert obj.sdf(inside[None])[0] >= 0.008


def test_a_tab_is_one_solid_with_the_bowl_and_leaves_room_for_fingers_below():
    for seed in range(3):
        obj = make_object("tab_bowl", np.random.default_rng(seed))
        tab = obj.regions["tab"]
        t = obj.params["tab_half_thickness"]
        assert tab.size == t and np.allclose(tab.outward, [1, 0, 0])
        # the grip point is inside the tab, its middle layer; just above and below is air
        assert obj.sdf(tab.point[None])[0] == pytest.approx(-t, abs=1e-6)
        up = np.array([0.0, 0.0, t + 0.002])
        above, below = tab.point + up, tab.point - up
        assert obj.sdf(np.array([above, below])).min() > 0.001
        # the tab reaches from inside the wall: no gap between it and the bowl
        joint = np.array([[obj.params["r_top"] - 0.5 * obj.params["wall"], 0.0, tab.point[2]]])
        assert obj.sdf(joint)[0] < 0
        # flush with the rim: its top at the bowl's height
        assert obj.mesh.bounds[1, 2] == pytest.approx(obj.height, abs=1e-9)


def test_unknown_type_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown object type 'saucepan'"):
        make_object("saucepan", np.random.default_rng(0))


def test_revolved_sdf_matches_analytic_cylinder():
    # a solid cylinder of radius 0.04 and height 0.1 as a revolved profile
    cyl = Revolved(np.array([[0, 0], [0.04, 0], [0.04, 0.1], [0, 0.1]]))
    p = np.array([[0.06, 0, 0.05], [0.0, 0, 0.05], [0.02, 0.0, 0.13], [0.05, 0.0, 0.12]])
    expect = [0.02, -0.04, 0.03, np.hypot(0.01, 0.02)]
    assert cyl.sdf(p) == pytest.approx(expect, abs=2e-4)


def test_tube_and_box_sdf():
    tube = Tube(np.array([[0, 0, 0], [0.1, 0, 0]]), 0.01)
    assert tube.sdf(np.array([[0.05, 0.03, 0.0], [0.05, 0, 0]])) == pytest.approx([0.02, -0.01])
    box = OpenBox(0.05, 0.04, 0.06, 0.004, 0.01)
    assert box.sdf(np.array([[0, 0, 0.03]]))[0] > 0  # the inside is air
    assert box.sdf(np.array([[0.048, 0, 0.03]]))[0] < 0  # inside the wall
    assert box.mesh().volume == pytest.approx(0.1 * 0.08 * 0.06 - 0.092 * 0.072 * 0.05, rel=1e-6)
    slab = Slab(np.array([0.1, 0.0, 0.05]), np.array([0.02, 0.01, 0.004]))
    p = np.array([[0.1, 0.0, 0.05], [0.1, 0.0, 0.06], [0.13, 0.0, 0.05]])
    assert slab.sdf(p) == pytest.approx([-0.004, 0.006, 0.01])
    assert slab.mesh().volume == pytest.approx(0.04 * 0.02 * 0.008)
