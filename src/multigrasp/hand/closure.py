"""Closing the hand onto an object: joint by joint (or as a fist) until its capsules
touch the object's signed distance or the table, with the contacts and why a closure
failed."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from multigrasp.conventions import CONTACT_TOL_M, PENETRATION_TOL_M
from multigrasp.hand.kinematics import (
    DIGITS,
    FINGER_LIMITS,
    THUMB_LIMITS,
    HandPose,
    capsules,
    digit_geometry,
)


def _samples(ends: np.ndarray, spacing: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """Points along capsule axes: (..., S, 3) with S fixed by the longest capsule."""
    length = np.linalg.norm(ends[..., 1, :] - ends[..., 0, :], axis=-1)
    n = max(2, int(np.ceil(np.max(length) / spacing)) + 1)
    t = np.linspace(0.0, 1.0, n)
    pts = ends[..., 0:1, :] + t[:, None] * (ends[..., 1:2, :] - ends[..., 0:1, :])
    return pts, t


def clearance(sdf, ends: np.ndarray, radii: np.ndarray, table: bool = True) -> np.ndarray:
    """Smallest gap (m) between each capsule and the object (and table plane z = 0).

    ``ends`` (..., 2, 3), ``radii`` broadcastable to (...). Negative = penetration.
    """
    pts, _ = _samples(ends)
    d = sdf(pts.reshape(-1, 3)).reshape(pts.shape[:-1])
    if table:
        d = np.minimum(d, pts[..., 2])
    return d.min(axis=-1) - radii


@dataclass
class Closure:
    """The result of closing a hand: final pose, contacts and why it failed (if it did)."""

    pose: HandPose
    contact_links: list[str]
    contact_points: np.ndarray  # (K, 3) object frame
    max_penetration: float  # metres, >= 0
    table_clearance: float  # metres
    failure: str | None
    contact_normals: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # outward


def _digits(pose: HandPose):
    """Stacked geometry of the five digits: base, u, w (5, 3), lengths, radii, angles (5, 3)."""
    geo = [digit_geometry(pose, d) for d in DIGITS]
    base, u, w, lengths, radii = (np.stack([g[i] for g in geo]) for i in range(5))
    angles = np.vstack([pose.thumb_angles[None], pose.finger_angles])
    return base, u, w, lengths, radii, angles


def _digit_clearance(sdf, pose: HandPose, geo, angles: np.ndarray, first: int) -> np.ndarray:
    """Clearance (..., 5) of segments ``first``..2 of each digit at joint ``angles`` (..., 5, 3)."""
    base, u, w, lengths, radii = geo
    cum = np.cumsum(angles, axis=-1)
    d = np.cos(cum)[..., None] * u[:, None] + np.sin(cum)[..., None] * w[:, None]  # (..., 5, 3, 3)
    steps = np.cumsum(lengths[..., None] * d, axis=-2)
    pts = np.concatenate([np.zeros_like(steps[..., :1, :]), steps], axis=-2) + base[:, None]
    ends = np.stack([pts[..., :-1, :], pts[..., 1:, :]], -2)[..., first:, :, :]
    ends = ends @ pose.R.T + pose.t
    return clearance(sdf, ends, radii[:, first:]).min(axis=-1)


def _sweep_to_contact(touches, lo: np.ndarray, hi: np.ndarray, steps) -> np.ndarray:
    """Per digit, the last value in [lo, hi] (5,) before ``touches`` (values (n, 5) ->
    touching (n, 5)) first holds: each pass of ``steps`` samples the interval in
    which the previous pass found the first contact."""
    rows = np.arange(5)
    for n in steps:
        t = np.linspace(0.0, 1.0, n)
        sweep = lo[None] + t[:, None] * (hi - lo)[None]  # (n, 5)
        touch = touches(sweep)
        first = np.where(touch.any(0), touch.argmax(0), n)  # first touching sample
        new_lo = sweep[np.maximum(first - 1, 0), rows]  # last free sample (or the start)
        lo, hi = new_lo, np.where(first < n, sweep[np.minimum(first, n - 1), rows], new_lo)
    return lo


def close_digits(sdf, pose: HandPose, coarse: int = 24, fine: int = 12, curl: bool = False):
    """Close every digit joint by joint (proximal first) until contact or joint limit.

    Joint j of all five digits sweeps at once from its angle to its limit, first in
    ``coarse`` steps, then in ``fine`` steps inside the first coarse interval that
    ends in contact (a link within CONTACT_TOL_M of the object or table); the joint
    stops at the last angle before contact. ``curl``: the digits first close as a fist,
    all three flexions together, each the same share of the way from its angle to its
    limit, until a segment touches (so that they wrap a bar in a gap narrower than a
    proximal phalanx); then joint by joint as above. Updates ``pose`` in place.
    """
    base, u, w, lengths, radii, angles = _digits(pose)
    geo = (base, u, w, lengths, radii)
    limits = np.vstack([THUMB_LIMITS[None], np.tile(FINGER_LIMITS, (4, 1))])
    if curl:
        start, span = angles.copy(), limits - angles

        def fist_touches(share):
            trial = start[None] + share[..., None] * span[None]
            return _digit_clearance(sdf, pose, geo, trial, 0) < CONTACT_TOL_M

        # a fingertip moves ~5x further per step than in one joint's sweep
        share = _sweep_to_contact(fist_touches, np.zeros(5), np.ones(5), (4 * coarse, fine))
        angles = start + share[:, None] * span
    for j in range(3):

        def joint_touches(values, j=j):
            trial = np.repeat(angles[None], len(values), 0)
            trial[..., j] = values
            return _digit_clearance(sdf, pose, geo, trial, j) < CONTACT_TOL_M

        lo, hi = angles[:, j].copy(), np.maximum(limits[:, j], angles[:, j])
        angles[:, j] = _sweep_to_contact(joint_touches, lo, hi, (coarse, fine))
    pose.thumb_angles = angles[0].copy()
    pose.finger_angles = angles[1:].copy()


def contacts(sdf, pose: HandPose, tol: float = 2.0 * CONTACT_TOL_M):
    """Links touching the object, their contact points on its surface, max penetration,
    the object's outward unit normals there."""
    ends, radii, names = capsules(pose)
    pts, _ = _samples(ends)
    d = sdf(pts.reshape(-1, 3)).reshape(pts.shape[:-1]) - radii[:, None]
    touching = np.nonzero(d.min(axis=1) < tol)[0]
    k = np.argmin(d[touching], axis=1)
    p = pts[touching, k]
    h = 1e-4
    e = np.repeat(np.eye(3)[None] * h, len(p), 0)  # central differences for the normal
    g = sdf((p[:, None] + np.concatenate([e, -e], 1)).reshape(-1, 3)).reshape(len(p), 6)
    n = (g[:, :3] - g[:, 3:]) / (2 * h)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    surface = p - n * (d[touching, k] + radii[touching])[:, None]
    return [names[i] for i in touching], surface, float(max(0.0, -d.min())), n


def approach(sdf, pose: HandPose, direction: np.ndarray, travel: float, max_iter: int = 60):
    """Move the hand along ``direction`` until a link touches (GraspIt-style approach).

    Conservative advancement: each step is the current clearance, so no link can
    pass through the object. If the start penetrates, the hand first backs off
    along -``direction``. Returns False when no collision-free start lies within
    ``travel``.
    """
    ends, radii, _ = capsules(pose)
    direction = direction / np.linalg.norm(direction)

    def gap(offset: float) -> float:
        return float(clearance(sdf, ends + offset * direction, radii).min())

    offset, g = 0.0, gap(0.0)
    while g < CONTACT_TOL_M:  # back off until free
        offset -= max(CONTACT_TOL_M - g, 0.002)
        if offset < -travel:
            return False
        g = gap(offset)
    for _ in range(max_iter):
        if g < 2.0 * CONTACT_TOL_M or offset >= travel:
            break
        offset = min(offset + max(g - CONTACT_TOL_M, 0.0005), travel)
        g = gap(offset)
    pose.t = pose.t + offset * direction
    return True


def close_hand(
    sdf, pose: HandPose, min_links: int = 3, min_digits: int = 2, curl: bool = False
) -> Closure:
    """Close every digit onto the object and check the result.

    Fails with ``no_contact`` when fewer than ``min_links`` links from fewer than
    ``min_digits`` digits (palm counts as one) touch, ``penetration`` when a link
    sinks deeper than PENETRATION_TOL_M, ``table`` when the hand touches the table.
    """
    close_digits(sdf, pose, curl=curl)
    links, points, pen, normals = contacts(sdf, pose)
    ends, radii, _ = capsules(pose)
    table_gap = float((ends[..., 2].min(axis=1) - radii).min())
    digits = {name.split("_")[0] for name in links}
    failure = None
    if pen > PENETRATION_TOL_M:
        failure = "penetration"
    elif table_gap < 0.0:
        failure = "table"
    elif len(links) < min_links or len(digits) < min_digits:
        failure = "no_contact"
    return Closure(pose, links, points, pen, table_gap, failure, normals)
