"""Force closure from contacts: cases whose answer is known without the code."""

import numpy as np
import pytest

from multigrasp.physics.wrench import contact_wrenches, epsilon


def _ring(n: int, radius: float = 0.04, z: float = 0.0):
    """n contacts evenly around a vertical cylinder, outward normals."""
    a = 2 * np.pi * np.arange(n) / n
    normals = np.stack([np.cos(a), np.sin(a), np.zeros(n)], 1)
    return radius * normals + [0.0, 0.0, z], normals


def test_contacts_on_one_side_or_without_friction_are_not_in_force_closure():
    p, n = _ring(6)
    one_side = n[:, 0] > 0  # three contacts on the +x half: nothing pushes back
    assert epsilon(p[one_side], n[one_side], np.zeros(3), 0.5, 0.05) == 0.0
    # frictionless contacts on a ring cannot resist a vertical force
    assert epsilon(p, n, np.zeros(3), 0.0, 0.05) == 0.0
    # two antipodal point contacts cannot resist a torque about the line through them
    assert epsilon(p[[0, 3]], n[[0, 3]], np.zeros(3), 0.5, 0.05) == 0.0


def test_a_ring_of_frictional_contacts_is_in_force_closure_and_epsilon_is_the_inner_radius():
    p, n = _ring(3)
    centre = np.zeros(3)
    eps = epsilon(p, n, centre, 0.5, 0.04)
    assert eps > 0.0
    # epsilon is the distance to the hull's nearest facet: no direction's support
    # value (the farthest wrench along it) is smaller, and some come close
    w = contact_wrenches(p, n, centre, 0.5, 0.04)
    u = np.random.default_rng(0).normal(size=(20000, 6))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    support = (u @ w.T).max(axis=1)
    assert eps <= support.min() + 1e-12
    assert eps > 0.5 * support.min()
    # more friction, more closure; the same grasp scaled with its length, the same
    assert epsilon(p, n, centre, 0.8, 0.04) > eps
    assert epsilon(3 * p, n, centre, 0.5, 0.12) == pytest.approx(eps, rel=1e-9)


def test_edge_wrenches_are_unit_normal_pushes_inside_the_cone():
    p, n = _ring(4)
    w = contact_wrenches(p, n, np.zeros(3), 0.3, 0.04, edges=8).reshape(4, 8, 6)
    f, tau = w[..., :3], w[..., 3:]
    normal = -np.einsum("kej,kj->ke", f, n)  # the push into the object: 1 for every edge
    np.testing.assert_allclose(normal, 1.0, atol=1e-12)
    tangent = np.linalg.norm(f + n[:, None] * normal[..., None], axis=-1)
    np.testing.assert_allclose(tangent, 0.3, atol=1e-12)
    np.testing.assert_allclose(tau, np.cross(p[:, None], f) / 0.04, atol=1e-12)


def test_generator_force_closure_rule_places_contacts_on_both_sides():
    from multigrasp.synth.catalogue import make_object
    from multigrasp.synth.grasp import EPS_MIN, synthesise

    obj = make_object("straight_cup", np.random.default_rng(1))
    rng = np.random.default_rng(2)
    grasps = [synthesise(obj, "rim", rng, force_closure=True) for _ in range(8)]
    ok = [g for g in grasps if g.ok]
    assert ok, [g.closure.failure for g in grasps]
    for g in ok:
        assert g.epsilon >= EPS_MIN
        n = g.closure.contact_normals
        assert (n @ n.T).min() < -0.5  # some contacts push from opposite sides
    refused = [g for g in grasps if g.closure.failure == "no_force_closure"]
    assert all(g.epsilon < EPS_MIN for g in refused)
