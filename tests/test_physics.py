"""Physics validation in MuJoCo: a power grasp that holds, and the changes that must
make it fail; the object's MuJoCo pieces are its own geometry."""

import copy
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from multigrasp.hand import closure, kinematics
from multigrasp.physics import check, check_grasp
from multigrasp.physics.model import DENSITY, mass_properties
from multigrasp.physics.pieces import OVERLAP_M, msh, revolved_pieces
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
    tips = [f"{d}_2" for d in kinematics.DIGITS]
    for _ in range(40):  # open every flexion until each fingertip is 2 cm off the object
        ends, radii, names = kinematics.capsules(opened)
        idx = [names.index(t) for t in tips]
        if closure.clearance(obj.sdf, ends[idx], radii[idx], table=False).min() >= 0.02:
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


@pytest.mark.parametrize("name", ["cylinder_mug", "barrel_mug", "round_teapot", "bowl"])
def test_the_pieces_are_the_solid_of_revolution(name):
    obj = make_object(name, np.random.default_rng(1))
    body = next(p for p in obj.parts if isinstance(p, Revolved))
    hulls = [ConvexHull(p) for p in revolved_pieces(body.profile, 16)]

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


def test_a_straight_wall_is_one_slab_and_a_curved_one_is_cut_to_tolerance():
    # a cup: a disc (bottom) under a ring (wall), the wall's lines with vertices along them
    wall = [(0.0, 0.0), (0.04, 0.0), (0.04, 0.03), (0.04, 0.06), (0.04, 0.09)]
    inner = [(0.036, 0.09), (0.036, 0.05), (0.036, 0.02), (0.036, 0.005), (0.0, 0.005)]
    assert len(revolved_pieces(np.array(wall + inner), 16)) == 2 * 16
    # a ball's profile (half circle, 40 segments): one slab per segment at tolerance 0;
    # merged, fewer, and the ball covered to within the tolerance (plus the chords)
    t = np.linspace(-np.pi / 2, np.pi / 2, 41)
    circle = np.c_[0.05 * np.cos(t), 0.05 * np.sin(t)]
    circle[[0, -1], 0] = 0.0
    assert len(revolved_pieces(circle, 32, overlap=0.0, tol=0.0)) == 40 * 32
    merged = revolved_pieces(circle, 32, overlap=0.0, tol=5e-4)
    assert len(merged) < 20 * 32
    hulls = [ConvexHull(p) for p in merged]
    u = np.random.default_rng(0).normal(size=(400, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)

    def covered(x):
        return any((h.equations @ np.r_[x, 1.0] <= 1e-9).all() for h in hulls)

    assert all(covered(x) for x in u * (0.05 - 0.0008))
    assert not any(covered(x) for x in u * 0.0501)


def test_mesh_files_are_the_inline_meshes():
    import mujoco

    pts = revolved_pieces(np.array([(0, 0), (0.04, 0), (0.04, 0.05), (0, 0.05)]), 8)[3]
    name, data = msh(pts)
    inline = f'<mujoco><asset><mesh name="p" vertex="{" ".join(map(str, pts.ravel()))}"/>'
    body = '</asset><worldbody><geom type="mesh" mesh="p"/></worldbody></mujoco>'
    a = mujoco.MjModel.from_xml_string(inline + body)
    b = mujoco.MjModel.from_xml_string(
        f'<mujoco><asset><mesh name="p" file="{name}"/>' + body, {name: data}
    )
    assert a.mesh_vertnum[0] == b.mesh_vertnum[0] == len(pts)
    np.testing.assert_allclose(a.mesh_vert, b.mesh_vert, atol=1e-7)
    assert msh(pts + 1e-4)[0] != name  # named by content: the cache never mixes pieces


def test_a_hollow_body_weighs_its_wall():
    """A ball drawn solid with a 4 mm shell: the mass and inertia of a hollow ball,
    rho 4/3 pi (R^3 - r^3) and 2/5 rho 4/3 pi (R^5 - r^5)."""
    R, w, rho = 0.05, 0.004, DENSITY["teapot"]
    t = np.linspace(-np.pi / 2, np.pi / 2, 61)
    profile = np.c_[R * np.cos(t), R * np.sin(t)]
    profile[[0, -1], 0] = 0.0
    ball = SimpleNamespace(
        parts=[Revolved(profile, sections=128, shell=w)], family="teapot", type_name="ball"
    )
    mass, com, inertia = mass_properties(ball)
    r = R - w
    np.testing.assert_allclose(mass, rho * 4 / 3 * np.pi * (R**3 - r**3), rtol=0.02)
    np.testing.assert_allclose(com, 0.0, atol=1e-4)
    i = 2 / 5 * rho * 4 / 3 * np.pi * (R**5 - r**5)
    np.testing.assert_allclose(inertia[:3], i, rtol=0.02)
    np.testing.assert_allclose(inertia[3:], 0.0, atol=1e-3 * i)
    solid = SimpleNamespace(
        parts=[Revolved(profile, sections=128)], family="teapot", type_name="ball"
    )
    assert mass_properties(solid)[0] > 3 * mass


def test_mass_is_the_mesh_volume_at_the_family_density():
    obj = make_object("straight_cup", np.random.default_rng(0))
    mass, com, _ = mass_properties(obj)
    assert mass == pytest.approx(2300.0 * obj.mesh.volume, rel=0.02)
    assert abs(com[0]) < 1e-3 and abs(com[1]) < 1e-3 and 0 < com[2] < obj.height


def _held(name: str, kind: str, sets, n: int = 8, min_ok: int = 0) -> dict:
    """How many of ``n`` grasps of ``kind`` synthesised on object ``name`` (seed 3) hold,
    per set of placements; each set closes at least ``min_ok`` of them."""
    held = {}
    for placements in sets:
        obj = make_object(name, np.random.default_rng(3))
        rng = np.random.default_rng(4)
        grasps = [synthesise(obj, kind, rng, placements=placements) for _ in range(n)]
        assert sum(g.ok for g in grasps) >= min_ok
        held[placements] = sum(check_grasp(obj, g.closure.pose).holds for g in grasps if g.ok)
    return held


@pytest.mark.parametrize("name", ["straight_cup", "tumbler"])
def test_holding_rim_grasps_hold_where_the_first_generators_fall(name):
    """Rim grasps placed with the palm over the opening's centre rest the fingers on the
    rim and nothing grips the wall; placed over the near rim, fingers and thumb grip the
    wall from both sides."""
    held = _held(name, "rim", ("holding", "contact"), n=6)
    assert held["holding"] >= 5 and held["contact"] <= 1, held


def test_searched_handle_grasps_hold_where_the_first_generators_fall():
    """The first generator's palm presses on the outside of the handle and its fingers
    stop on the body behind: nothing pulls the mug up. The searched placements come from
    above the handle and wrap it (a tapered mug: a type the search did not use)."""
    held = _held("tapered_mug", "handle", ("holding", "contact"), min_ok=6)
    assert held["holding"] >= 3 and held["contact"] <= 1, held


@pytest.mark.parametrize("name", ["top_handle_can", "kettle"])
def test_searched_top_handle_grasps_hold_where_the_first_generators_fall(name):
    """The first generator's palm comes straight down on the arch and its fingers stop
    on the lid or body below; the searched placement comes from above and to one side
    and hooks the fingers round the bar (objects the search did not use)."""
    held = _held(name, "top_handle", ("searched", "contact"), min_ok=6)
    assert held["searched"] >= 4 and held["contact"] <= 1, held


@pytest.mark.parametrize("name", ["round_teapot", "squat_teapot"])
def test_searched_knob_grasps_hold_where_the_first_generators_fall(name):
    """The first generator's pinch from straight above lifts the whole pot by the knob and
    loses it; the searched placement (palm down over the lid, thumb far across) holds, on
    a teapot the search never used and on a type it never saw."""
    held = _held(name, "knob", ("searched_knobs", "searched"), min_ok=4)
    assert held["searched_knobs"] >= 6 and held["searched"] <= 1, held


@pytest.mark.parametrize(
    "name,kind", [("pitcher", "rim"), ("espresso_cup", "handle"), ("tab_bowl", "tab")]
)
def test_per_type_placements_hold_where_the_per_kind_ones_fall(name, kind):
    """One distribution per kind fits a pitcher's wide rim and an espresso cup's low
    handle badly, and a tab held like a top handle (palm straight down) slips off; the
    distributions searched on each type alone hold there (on an object the searches did
    not use; 7 against 3, 6 against 2 and 8 against 0 of 8 when written)."""
    held = _held(name, kind, ("per_type", "searched_knobs"))
    assert held["per_type"] >= 5 and held["per_type"] - held["searched_knobs"] >= 3, held


def test_a_hold_that_ends_at_rest_gives_the_full_holds_outcome(monkeypatch):
    """The hold stops once the object is at rest in the hand; run to its end instead
    (no creep counts as rest), every outcome and displacement is the same."""
    obj = make_object("straight_cup", np.random.default_rng(3))
    rng = np.random.default_rng(4)
    grasps = [synthesise(obj, kind, rng) for kind in ("rim", "side") for _ in range(2)]
    early = [check_grasp(obj, g.closure.pose) for g in grasps if g.ok]
    monkeypatch.setattr(check, "REST_M", 0.0)
    full = [check_grasp(obj, g.closure.pose) for g in grasps if g.ok]
    assert len(early) >= 3 and any(r.holds for r in full)
    for a, b in zip(early, full):
        assert a.holds == b.holds and a.failure == b.failure
        assert abs(a.moved_m - b.moved_m) < 2e-3 and abs(a.turned_deg - b.turned_deg) < 1.0
        if b.holds:
            assert a.simulated_s < b.simulated_s - 0.3  # it did stop early
