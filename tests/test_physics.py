"""Physics validation in MuJoCo: a power grasp that holds, and the changes that must
make it fail; the object's MuJoCo pieces are its own geometry."""

import copy

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from multigrasp.physics import check_grasp
from multigrasp.physics.model import OVERLAP_M, _revolved_pieces, mass_properties
from multigrasp.synth import hand
from multigrasp.synth.catalogue import make_object
from multigrasp.synth.grasp import synthesise
from multigrasp.synth.shapes import Revolved


@pytest.fixture(scope="module")
def power_grasp():
    """A side (power) grasp of synthesis around a straight cup: the hand wraps the wall.
    The first generator's placement, joint by joint: a fist (the "holding" placements)
    has its three joints at a third of their range each, and the protocol's squeeze of
    0.3 rad on each closes it back onto the object from 2 cm open."""
    rng = np.random.default_rng(2)
    obj = make_object("straight_cup", rng)
    g = synthesise(obj, "side", rng, placements="contact")
    assert g.ok and len(g.closure.contact_links) >= 8
    return obj, g.closure.pose


def test_a_power_grasp_around_a_cylinder_holds(power_grasp):
    obj, pose = power_grasp
    r = check_grasp(obj, pose)
    assert r.holds and r.failure is None
    assert r.moved_m < 0.01 and r.turned_deg < 5.0


def test_without_friction_it_falls(power_grasp):
    obj, pose = power_grasp
    r = check_grasp(obj, pose, friction=0.0)
    assert not r.holds and r.failure in ("falls", "slips")


def test_the_hand_opened_2_cm_does_not_hold(power_grasp):
    obj, pose = power_grasp
    opened = copy.deepcopy(pose)
    tips = [f"{d}_2" for d in hand.DIGITS]
    for _ in range(40):  # open every flexion until each fingertip is 2 cm off the object
        ends, radii, names = hand.capsules(opened)
        idx = [names.index(t) for t in tips]
        if hand.clearance(obj.sdf, ends[idx], radii[idx], table=False).min() >= 0.02:
            break
        opened.finger_angles = np.maximum(opened.finger_angles - 0.05, 0.0)
        opened.thumb_angles = np.maximum(opened.thumb_angles - 0.05, 0.0)
    r = check_grasp(obj, opened)
    assert not r.holds


def test_an_object_beyond_the_hands_force_slips(power_grasp):
    obj, pose = power_grasp
    mass, _, _ = mass_properties(obj)
    # ~16 kg: five digits squeezing at their force limits carry 6 kg, just
    r = check_grasp(obj, pose, density_factor=100.0)
    assert mass * 100 > 10.0 and not r.holds and r.failure in ("falls", "slips")


def test_the_pieces_are_the_solid_of_revolution():
    obj = make_object("cylinder_mug", np.random.default_rng(1))
    body = next(p for p in obj.parts if isinstance(p, Revolved))
    hulls = [ConvexHull(p) for p in _revolved_pieces(body.profile, 16)]

    def covered(q):
        return np.array(
            [any((h.equations @ np.r_[x, 1.0] <= 1e-9).all() for h in hulls) for x in q]
        )

    rng = np.random.default_rng(0)
    lo, hi = obj.mesh.bounds
    q = rng.uniform(lo - 0.01, hi + 0.01, size=(3000, 3))
    d = body.sdf(q)
    inside, outside = q[d < -0.001], q[d > OVERLAP_M + 0.002]
    assert covered(inside).mean() > 0.97  # chords of 16 sectors cut a sliver off the wall
    assert not covered(outside).any()


def test_mass_is_the_mesh_volume_at_the_family_density():
    obj = make_object("straight_cup", np.random.default_rng(0))
    mass, com, _ = mass_properties(obj)
    assert mass == pytest.approx(2300.0 * obj.mesh.volume, rel=0.02)
    assert abs(com[0]) < 1e-3 and abs(com[1]) < 1e-3 and 0 < com[2] < obj.height


@pytest.mark.parametrize("name", ["straight_cup", "tumbler"])
def test_holding_rim_grasps_hold_where_the_first_generators_fall(name):
    """Rim grasps placed with the palm over the opening's centre rest the fingers on the
    rim and nothing grips the wall; placed over the near rim, fingers and thumb grip the
    wall from both sides."""
    held = {}
    for placements in ("holding", "contact"):
        obj = make_object(name, np.random.default_rng(3))
        rng = np.random.default_rng(4)
        grasps = [synthesise(obj, "rim", rng, placements=placements) for _ in range(6)]
        held[placements] = sum(check_grasp(obj, g.closure.pose).holds for g in grasps if g.ok)
    assert held["holding"] >= 5 and held["contact"] <= 1, held


def test_searched_handle_grasps_hold_where_the_first_generators_fall():
    """The first generator's palm presses on the outside of the handle and its fingers
    stop on the body behind: nothing pulls the mug up. The searched placements come from
    above the handle and wrap it (a tapered mug: a type the search did not use)."""
    held = {}
    for placements in ("holding", "contact"):
        obj = make_object("tapered_mug", np.random.default_rng(3))
        rng = np.random.default_rng(4)
        grasps = [synthesise(obj, "handle", rng, placements=placements) for _ in range(8)]
        assert sum(g.ok for g in grasps) >= 6
        held[placements] = sum(check_grasp(obj, g.closure.pose).holds for g in grasps if g.ok)
    assert held["holding"] >= 3 and held["contact"] <= 1, held
