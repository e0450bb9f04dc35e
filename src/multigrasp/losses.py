"""The paper's losses, Eq. 1-4, exactly as written, plus documented options.

Shapes: heatmaps ``phi`` (B, C, H, W) in [0, 1]; targets ``y`` (B, H, W). Norms
are sums over all pixels. Batch losses are the mean of the per-sample losses.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from multigrasp.conventions import BINARY_THRESHOLD
from multigrasp.hand.kinematics import joint_points_torch

EQ1_EPS = 1e-6  # epsilon of Eq. 1's second term


def channel_scores(phi: torch.Tensor, y: torch.Tensor, threshold: float = BINARY_THRESHOLD):
    """Eq. 2 scores (B, C): sum_q (phi_q^i / sum_p phi_p^i) * Binary(y)_q.

    The share of each channel's mass that falls on the binarised target.
    """
    mass = phi.flatten(2).sum(-1).clamp_min(1e-12)  # (B, C)
    target = (y > threshold).to(phi.dtype).flatten(1)  # (B, HW)
    return torch.einsum("bcp,bp->bc", phi.flatten(2), target) / mass


def select_channel(phi: torch.Tensor, y: torch.Tensor, threshold: float = BINARY_THRESHOLD):
    """Eq. 2: k = argmax_i sum_q (phi_q^i / sum_p phi_p^i) * Binary(y_pos)_q. Returns (B,)."""
    return channel_scores(phi.detach(), y, threshold).argmax(dim=1)


def position_terms(phi: torch.Tensor, y: torch.Tensor, k: torch.Tensor, eps: float = EQ1_EPS):
    """The two terms of Eq. 1 per sample, (B,) each.

    term1 = ||phi^k - y||^2 / ||phi^k + y||^2
    term2 = sum over ordered pairs i != j of ||phi^i + phi^j||^2 / (||phi^i - phi^j||^2 + eps)
    (each unordered pair counted twice; 0 when C = 1).
    """
    B, C = phi.shape[:2]
    pk = phi[torch.arange(B, device=phi.device), k]  # (B, H, W)
    t1 = (pk - y).pow(2).flatten(1).sum(1) / (pk + y).pow(2).flatten(1).sum(1).clamp_min(1e-12)
    if C == 1:
        return t1, torch.zeros_like(t1)
    a = phi.unsqueeze(2)  # (B, C, 1, H, W)
    b = phi.unsqueeze(1)  # (B, 1, C, H, W)
    plus = (a + b).pow(2).flatten(3).sum(-1)  # (B, C, C)
    minus = (a - b).pow(2).flatten(3).sum(-1)
    off = ~torch.eye(C, dtype=torch.bool, device=phi.device)
    t2 = (plus / (minus + eps))[:, off].sum(-1)
    return t1, t2


def position_loss(
    phi: torch.Tensor,
    y: torch.Tensor,
    w: float = 1.0,
    eps: float = EQ1_EPS,
    threshold: float = BINARY_THRESHOLD,
    k: torch.Tensor | None = None,
):
    """Eq. 1 with the channel k of Eq. 2: term1 + w * term2, batch mean.

    Returns ``(loss, k, term1, term2)`` with per-sample terms.
    """
    if k is None:
        k = select_channel(phi, y, threshold)
    t1, t2 = position_terms(phi, y, k, eps)
    return (t1 + w * t2).mean(), k, t1, t2


def relaxed_wta_weights(k: torch.Tensor, C: int, epsilon: float) -> torch.Tensor:
    """Relaxed winner-take-all (Rupprecht et al. 2017): the winner gets 1 - epsilon, the
    losers epsilon / (C - 1). NOT the paper's rule; an option against dead channels."""
    wts = torch.full((len(k), C), epsilon / max(C - 1, 1), device=k.device)
    wts[torch.arange(len(k)), k] = 1.0 - epsilon if C > 1 else 1.0
    return wts


def relaxed_term1(phi: torch.Tensor, y: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """Eq. 1's first term for every channel, mixed by ``weights`` (B, C) -> (B,)."""
    yy = y.unsqueeze(1)
    num = (phi - yy).pow(2).flatten(2).sum(-1)
    den = (phi + yy).pow(2).flatten(2).sum(-1).clamp_min(1e-12)
    return (weights * num / den).sum(1)


HAND_DEPTH_LOSSES = ("eq3", "l1")


def hand_loss(
    region_logit: torch.Tensor,
    depth_mm: torch.Tensor,
    y_region: torch.Tensor,
    y_depth_mm: torch.Tensor,
    depth_loss: str = "eq3",
):
    """Eq. 3: Loss_region + Loss_depth, batch mean. Inputs (B, H, W).

    Loss_region = 1/n(P) sum_p BCE(psi_handR_p, y_handR_p) over all pixels;
    Loss_depth = 1/n(Q_hand) sum_{q in Q_hand} (psi_handD_q - y_handD_q)^2 / y_handD_q^2
    over the true hand pixels only (0 for a sample without hand pixels).
    ``depth_loss="l1"`` takes |psi_handD_q - y_handD_q| / y_handD_q instead: its optimum
    is the median depth of the hands a place was seen with, not their mean.
    Returns ``(loss, region, depth)`` with per-sample terms.
    """
    region = (
        F.binary_cross_entropy_with_logits(
            region_logit, y_region.to(region_logit.dtype), reduction="none"
        )
        .flatten(1)
        .mean(1)
    )
    q = (y_region > 0.5).flatten(1).to(depth_mm.dtype)
    rel = ((depth_mm - y_depth_mm) / y_depth_mm.clamp_min(1.0)).flatten(1)
    rel = rel.abs() if depth_loss == "l1" else rel.pow(2)
    depth = (rel * q).sum(1) / q.sum(1).clamp_min(1.0)
    return (region + depth).mean(), region, depth


def certainty_loss(logit: torch.Tensor, label: torch.Tensor) -> torch.Tensor:
    """Eq. 4: (1/c) sum_i BCE(Phi(x, phi(x)^i), y_cert^i), batch mean. Inputs (B, C)."""
    return F.binary_cross_entropy_with_logits(logit, label.to(logit.dtype))


def logit(p: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Inverse sigmoid, for feeding probabilities to the logit-based losses."""
    p = p.clamp(eps, 1 - eps)
    return torch.log(p) - torch.log1p(-p)


# The pose network's loss (ours: the paper recalls no configuration). Each term is in
# units where 1 is a clearly wrong grasp: ~20 deg, 2 cm, 0.1 rad per joint, 0.05 scale.
ROTATION_WEIGHT = 4.0  # |R - R*|_F^2 = 8 sin^2(angle / 2): 0.24 at 20 deg, x 4 ~ 1
OFFSET_UNIT_M = 0.02
JOINT_UNIT_RAD = 0.1
SCALE_UNIT = 0.05


def hand_points(R, offset_m, joints, scale):
    """The hand's 28 joint points (B, 28, 3) in m, relative to the grasp point: where a
    configuration puts the palm and every digit (``hand.kinematics.joint_points_torch``)."""

    return joint_points_torch(joints, scale) @ R.transpose(1, 2) + offset_m[:, None]


def pose_loss(
    R, offset_m, joints, scale, R_true, offset_true, joints_true, scale_true, points: float = 0.0
):
    """Per-sample loss (B,) of a predicted hand configuration: squared Frobenius distance
    of the rotations (Zhou et al. 2019), smooth L1 of the wrist offset, mean absolute
    joint error, absolute scale error, plus ``points`` x the smooth L1 of the hand's joint
    points (``hand_points``, mean over the points, in the offset's units), which weighs
    rotation, offset and joints by where they put the fingers; and the terms (B,) to
    log, in degrees and mm."""
    rot = (R - R_true).pow(2).sum((1, 2))
    off = torch.nn.functional.smooth_l1_loss(
        offset_m / OFFSET_UNIT_M, offset_true / OFFSET_UNIT_M, reduction="none"
    ).sum(1)
    jnt = (joints - joints_true).abs().mean(1)
    sc = (scale - scale_true).abs()
    loss = ROTATION_WEIGHT * rot + off + jnt / JOINT_UNIT_RAD + sc / SCALE_UNIT
    pts = hand_points(R, offset_m, joints, scale)
    pts_true = hand_points(R_true, offset_true, joints_true, scale_true)
    if points > 0:
        loss = loss + points * torch.nn.functional.smooth_l1_loss(
            pts / OFFSET_UNIT_M, pts_true / OFFSET_UNIT_M, reduction="none"
        ).sum(2).mean(1)
    cos = ((R * R_true).sum((1, 2)) - 1) / 2
    terms = {
        "rotation_deg": torch.rad2deg(torch.acos(cos.clamp(-1, 1))).detach(),
        "offset_mm": 1000.0 * (offset_m - offset_true).norm(dim=1).detach(),
        "joint_deg": torch.rad2deg(jnt).detach(),
        "scale": sc.detach(),
        "points_mm": 1000.0 * (pts - pts_true).norm(dim=2).mean(1).detach(),
    }
    return loss, terms
