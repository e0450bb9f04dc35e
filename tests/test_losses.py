"""Eq. 1-4 against the independent reference values and hand-worked tensors."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from multigrasp.losses import (
    certainty_loss,
    channel_scores,
    hand_loss,
    logit,
    position_loss,
    position_terms,
    select_channel,
)

VECTORS = Path(__file__).resolve().parents[2] / "shared" / "vectors" / "losses.json"
CASES = json.loads(VECTORS.read_text())["cases"] if VECTORS.exists() else []


def t(x):
    return torch.tensor(x, dtype=torch.float64)


@pytest.mark.skipif(not CASES, reason="../shared/vectors absent")
@pytest.mark.parametrize("i", range(len(CASES)))
def test_reference_vectors(i):
    c = CASES[i]
    phi, y = t(c["phi"])[None], t(c["y_pos"])[None]
    scores = channel_scores(phi, y, c["binary_threshold"])[0]
    assert scores.tolist() == pytest.approx(c["eq2_scores"], rel=1e-6)
    k = select_channel(phi, y, c["binary_threshold"])
    assert int(k) == c["eq2_k"]
    loss, _, t1, t2 = position_loss(phi, y, c["w"], c["eps"], c["binary_threshold"])
    assert float(t1) == pytest.approx(c["eq1_term1"], rel=1e-6)
    assert float(t2) == pytest.approx(c["eq1_term2"], rel=1e-6)
    assert float(loss) == pytest.approx(c["eq1_loss"], rel=1e-6)
    h, region, depth = hand_loss(
        logit(t(c["psi_region_prob"]))[None],
        t(c["psi_depth_mm"])[None],
        t(c["y_hand_region"])[None],
        t(c["y_hand_depth_mm"])[None],
    )
    assert float(region) == pytest.approx(c["eq3_region"], rel=1e-6)
    assert float(depth) == pytest.approx(c["eq3_depth"], rel=1e-6)
    assert float(h) == pytest.approx(c["eq3_loss"], rel=1e-6)
    e4 = certainty_loss(logit(t(c["cert_prob"]))[None], t(c["cert_label"])[None])
    assert float(e4) == pytest.approx(c["eq4_loss"], rel=1e-6)
    # float32 to about 1e-4
    loss32, *_ = position_loss(phi.float(), y.float(), c["w"], c["eps"], c["binary_threshold"])
    assert float(loss32) == pytest.approx(c["eq1_loss"], rel=1e-4)


def test_eq1_eq2_on_a_4x4_worked_by_hand():
    # y: a single pixel of 1 at (row 1, col 1); channel 0 covers it, channel 1 elsewhere
    y = torch.zeros(1, 4, 4, dtype=torch.float64)
    y[0, 1, 1] = 1.0
    phi = torch.zeros(1, 2, 4, 4, dtype=torch.float64)
    phi[0, 0, 1, 1] = 0.5  # channel 0: half at the target
    phi[0, 0, 1, 2] = 0.5
    phi[0, 1, 3, 3] = 1.0  # channel 1: far away
    # Eq. 2 scores: channel 0 has mass 1.0, 0.5 of it on the target -> 0.5; channel 1 -> 0
    assert channel_scores(phi, y).tolist() == [[0.5, 0.0]]
    k = select_channel(phi, y)
    assert int(k) == 0
    t1, t2 = position_terms(phi, y, k, eps=0.0)
    # ||phi0 - y||^2 = 0.5^2 + 0.5^2 = 0.5; ||phi0 + y||^2 = 1.5^2 + 0.5^2 = 2.5 -> 0.2
    assert float(t1) == pytest.approx(0.2)
    # disjoint channels: ||a+b||^2 = ||a-b||^2 = 0.5 + 1 -> ratio 1, ordered pairs: 2
    assert float(t2) == pytest.approx(2.0)


def test_hand_loss_depth_only_over_true_hand_and_empty_hand():
    y_region = torch.tensor([[[1.0, 0.0], [0.0, 0.0]]])
    y_depth = torch.tensor([[[500.0, 5000.0], [5000.0, 5000.0]]])
    pred = torch.tensor([[[550.0, 0.0], [0.0, 0.0]]])  # wrong outside the hand: ignored
    _, _, depth = hand_loss(torch.zeros(1, 2, 2), pred, y_region, y_depth)
    assert float(depth) == pytest.approx((50.0 / 500.0) ** 2)
    _, region, depth = hand_loss(torch.zeros(1, 2, 2), pred, torch.zeros(1, 2, 2), y_depth)
    assert float(depth) == 0.0 and float(region) == pytest.approx(
        float(torch.log(torch.tensor(2.0)))
    )


def test_l1_hand_depth_term_worked_by_hand_and_its_optimum_is_the_median():
    y_region = torch.tensor([[[1.0, 1.0], [0.0, 0.0]]])
    y_depth = torch.tensor([[[500.0, 1000.0], [5000.0, 5000.0]]])
    pred = torch.tensor([[[550.0, 900.0], [0.0, 0.0]]])
    _, _, depth = hand_loss(torch.zeros(1, 2, 2), pred, y_region, y_depth, "l1")
    assert float(depth) == pytest.approx((50 / 500 + 100 / 1000) / 2)
    # one pixel seen with three hands at 900, 1000 and 1300 mm: Eq. 3 is least near
    # their weighted mean, the L1 term at the median (1000)
    ys = torch.tensor([900.0, 1000.0, 1300.0]).view(3, 1, 1)
    cands = torch.arange(850.0, 1350.0, 1.0)
    one = torch.ones(3, 1, 1)

    def best(kind):
        loss = [
            float(hand_loss(torch.zeros(3, 1, 1), c * one, one, ys, kind)[2].mean()) for c in cands
        ]
        return float(cands[int(torch.tensor(loss).argmin())])

    assert best("l1") == 1000.0
    # sum (c - y) / y^2 = 0 -> c = sum(1/y) / sum(1/y^2)
    eq3 = float((1 / ys).sum() / (1 / ys**2).sum())
    assert best("eq3") == pytest.approx(eq3, abs=1.0) and eq3 > 1015


def test_gradients_flow_only_through_selected_channel_in_term1():
    phi = torch.rand(1, 3, 8, 8, dtype=torch.float64, requires_grad=True)
    y = torch.zeros(1, 8, 8, dtype=torch.float64)
    y[0, 2, 2] = 1.0
    k = select_channel(phi, y)
    t1, _ = position_terms(phi, y, k)
    t1.sum().backward()
    grads = phi.grad.flatten(2).abs().sum(-1)[0]
    assert grads[int(k)] > 0 and all(grads[i] == 0 for i in range(3) if i != int(k))


def test_pose_loss_matches_its_terms_worked_by_hand():
    from multigrasp.losses import pose_loss

    c, s = np.cos(np.pi / 2), np.sin(np.pi / 2)
    R = torch.eye(3)[None]
    R_true = torch.tensor([[[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]], dtype=torch.float32)
    off = torch.tensor([[0.03, 0.005, 0.0]])  # 3 cm and 5 mm off: 2 cm units, smooth L1
    joints = torch.full((1, 20), 0.05)
    loss, terms = pose_loss(
        R,
        off,
        joints,
        torch.tensor([1.01]),
        R_true,
        torch.zeros(1, 3),
        torch.zeros(1, 20),
        torch.tensor([1.0]),
    )
    # 4 x 8 sin^2(45 deg) = 16; (1.5 - 0.5) + 0.5 x 0.25^2 = 1.03125; 0.05 / 0.1; 0.01 / 0.05
    assert loss.item() == pytest.approx(16.0 + 1.03125 + 0.5 + 0.2, rel=1e-5)
    assert terms["rotation_deg"].item() == pytest.approx(90.0, abs=1e-3)
    assert terms["offset_mm"].item() == pytest.approx(1000 * np.hypot(0.03, 0.005), rel=1e-5)


def test_the_hand_points_are_the_capsules_ends():
    # the differentiable kinematics against the numpy hand that synthesis closes
    from multigrasp.hand.kinematics import HandPose, capsules, joint_points_torch

    rng = np.random.default_rng(0)
    for _ in range(4):
        j, s = rng.uniform(-0.5, 1.2, 20), rng.uniform(0.8, 1.2)
        ends, _, _ = capsules(HandPose.from_joint_vector(j, s))
        digits = [np.concatenate([ends[i : i + 1, 0], ends[i : i + 3, 1]]) for i in range(4, 19, 3)]
        want = np.concatenate([ends[:4].reshape(8, 3), *digits])
        got = joint_points_torch(torch.tensor(j)[None], torch.tensor([s]))[0].numpy()
        np.testing.assert_allclose(got, want, atol=1e-9)


def test_the_pose_points_term_worked_by_hand():
    from multigrasp.losses import pose_loss

    R, joints, scale = torch.eye(3)[None], torch.full((1, 20), 0.3), torch.ones(1)
    off = torch.tensor([[0.03, 0.0, 0.0]])  # every point 3 cm off along x
    args = (R, off, joints, scale, R, torch.zeros(1, 3), joints, scale)
    without, terms = pose_loss(*args)
    with_points, _ = pose_loss(*args, points=2.0)
    # each point: smooth L1 of 1.5 offset units = 1.0; the mean over points 1.0, x 2
    assert (with_points - without).item() == pytest.approx(2.0, rel=1e-5)
    assert terms["points_mm"].item() == pytest.approx(30.0, rel=1e-5)
