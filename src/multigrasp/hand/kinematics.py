"""An anthropomorphic kinematic right hand made of capsules: its joints, links and pose.

Palm: four metacarpal capsules. Five digits of three segments each (the thumb's
are metacarpal, proximal, distal). 20 joints: per finger MCP flexion, MCP
abduction, PIP, DIP; thumb CMC flexion, CMC abduction, MCP, IP.

Segment lengths are the proportions of hand length of Buchholz, Armstrong and
Goldstein (1992), "Anthropometric data for describing the kinematics of the
human hand", Ergonomics 35(3):261-273; the mean adult hand length (0.18 m) and
finger breadths follow the ANSUR survey (Gordon et al. 1989). The same capsules
are used for collision (against the object's signed distance) and rendering.

Hand frame: origin at the palm centre, +x toward the thumb (radial), +y toward
the fingertips (distal), +z out of the palm (palmar; fingers flex toward +z).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multigrasp.camera import rotation

HAND_LENGTH_M = 0.18
# Buchholz et al. 1992, segment length / hand length (proximal, middle, distal)
FINGER_RATIOS = {
    "index": (0.245, 0.143, 0.097),
    "middle": (0.266, 0.170, 0.108),
    "ring": (0.244, 0.165, 0.107),
    "little": (0.204, 0.117, 0.093),
}
THUMB_RATIOS = (0.251, 0.196, 0.158)  # metacarpal, proximal, distal
# capsule radii (m) per segment, from finger breadths (~19 mm proximal, index)
FINGER_RADII = {
    "index": (0.0095, 0.0085, 0.0075),
    "middle": (0.0095, 0.0085, 0.0075),
    "ring": (0.009, 0.008, 0.007),
    "little": (0.008, 0.007, 0.0065),
}
THUMB_RADII = (0.0115, 0.0105, 0.0095)
PALM_RADIUS = 0.0125  # half palm thickness (~25 mm)
# MCP joint positions (x, y) in the hand frame for hand length 0.18 m; wrist ends
MCP_XY = {
    "index": (0.027, 0.045),
    "middle": (0.008, 0.048),
    "ring": (-0.011, 0.045),
    "little": (-0.028, 0.039),
}
WRIST_XY = {
    "index": (0.016, -0.035),
    "middle": (0.005, -0.037),
    "ring": (-0.006, -0.036),
    "little": (-0.016, -0.033),
}
THUMB_CMC = np.array([0.022, -0.028, 0.004])
FINGERS = ("index", "middle", "ring", "little")
DIGITS = ("thumb", *FINGERS)
# joint limits (rad): MCP, PIP, DIP flexion; thumb CMC, MCP, IP flexion
FINGER_LIMITS = np.deg2rad([90.0, 110.0, 80.0])
THUMB_LIMITS = np.deg2rad([60.0, 60.0, 80.0])
# abduction ranges (rad): the pre-shapes use up to 0.3 for a finger and 0.5-1.0 for the thumb
FINGER_ABD_LIMITS = np.deg2rad([-25.0, 25.0])
THUMB_ABD_LIMITS = np.deg2rad([0.0, 90.0])
JOINT_NAMES = tuple(
    [f"{f}_{j}" for f in FINGERS for j in ("mcp_flex", "mcp_abd", "pip", "dip")]
    + ["thumb_cmc_flex", "thumb_cmc_abd", "thumb_mcp", "thumb_ip"]
)


@dataclass
class Preshape:
    """Starting joint angles (rad) before closure."""

    finger_flex: tuple[float, float, float] = (0.0, 0.1, 0.05)
    spread: float = 0.1  # abduction between neighbouring fingers
    thumb_abd: float = 0.6  # thumb rotation away from the palm plane
    thumb_flex: tuple[float, float, float] = (0.0, 0.1, 0.1)


@dataclass
class HandPose:
    """A hand placed in the object frame: rotation (3, 3), columns = hand axes."""

    R: np.ndarray
    t: np.ndarray  # palm centre (m)
    scale: float
    finger_angles: np.ndarray  # (4, 3) flexion MCP, PIP, DIP
    finger_abd: np.ndarray  # (4,)
    thumb_angles: np.ndarray  # (3,) CMC, MCP, IP flexion
    thumb_abd: float

    @classmethod
    def from_joint_vector(cls, joints, scale: float, R=None, t=None) -> HandPose:
        """A pose from the 20 angles in ``JOINT_NAMES`` order (the dataset's ``joints``)."""
        j = np.asarray(joints, dtype=np.float64).reshape(20)
        f = j[:16].reshape(4, 4)  # mcp_flex, mcp_abd, pip, dip per finger
        return cls(
            np.eye(3) if R is None else np.asarray(R, float),
            np.zeros(3) if t is None else np.asarray(t, float),
            float(scale),
            f[:, [0, 2, 3]].copy(),
            f[:, 1].copy(),
            j[[16, 18, 19]].copy(),
            float(j[17]),
        )

    def aperture(self) -> float:
        """Thumb tip to index fingertip distance (m): the grasp width."""
        return float(np.linalg.norm(self.tip("thumb") - self.tip("index")))

    def tip(self, digit: str) -> np.ndarray:
        """A digit's tip (the end of its last capsule's axis), object frame."""
        base, u, w, lengths, _ = digit_geometry(self, digit)
        ang = self.thumb_angles if digit == "thumb" else self.finger_angles[FINGERS.index(digit)]
        cum = np.cumsum(ang)  # the last point of _chain, without the others (recall's width)
        return self.R @ (base + (lengths @ np.cos(cum)) * u + (lengths @ np.sin(cum)) * w) + self.t

    def joints(self) -> dict[str, float]:
        """All 20 joint angles by name (radians), in ``JOINT_NAMES`` order."""
        out = {}
        for i, f in enumerate(FINGERS):
            out[f"{f}_mcp_flex"] = float(self.finger_angles[i, 0])
            out[f"{f}_mcp_abd"] = float(self.finger_abd[i])
            out[f"{f}_pip"] = float(self.finger_angles[i, 1])
            out[f"{f}_dip"] = float(self.finger_angles[i, 2])
        out["thumb_cmc_flex"] = float(self.thumb_angles[0])
        out["thumb_cmc_abd"] = float(self.thumb_abd)
        out["thumb_mcp"], out["thumb_ip"] = map(float, self.thumb_angles[1:])
        return out

    def joint_vector(self) -> np.ndarray:
        """The 20 angles in ``JOINT_NAMES`` order (the inverse of ``from_joint_vector``)."""
        return np.array([self.joints()[n] for n in JOINT_NAMES])


def _finger_base(name: str, scale: float, abd: float):
    """MCP position, rest direction u and flexion direction w (hand frame)."""
    x, y = MCP_XY[name]
    u = np.array([np.sin(abd), np.cos(abd), 0.0])  # abd > 0 tilts toward the thumb
    return scale * np.array([x, y, 0.0]), u, np.array([0.0, 0.0, 1.0])


def _thumb_frame0() -> np.ndarray:
    """Columns (flexion axis, rest direction, flexion direction) at zero abduction.

    At rest the thumb points radially and distally in the palm plane. Its flexion
    plane is the one that, at abduction THUMB_ABD_REF, turns the thumb toward the
    index fingertip region across the palm; abduction carries the plane rigidly
    (a revolute joint about THUMB_ABD_AXIS), so the thumb is an exact kinematic chain.
    """
    rest = _thumb_rest @ rotation(THUMB_ABD_AXIS, THUMB_ABD_REF).T
    target = np.array([0.0, 0.07, 0.05]) - THUMB_CMC
    w = target - rest * (target @ rest)
    w /= np.linalg.norm(w)
    frame = np.stack([np.cross(rest, w), rest, w], axis=1)
    return rotation(THUMB_ABD_AXIS, -THUMB_ABD_REF) @ frame


_thumb_rest = np.array([0.75, 0.66, 0.0]) / np.linalg.norm([0.75, 0.66, 0.0])
THUMB_ABD_AXIS = np.cross(_thumb_rest, [0.0, 0.0, 1.0]) / np.linalg.norm(
    np.cross(_thumb_rest, [0.0, 0.0, 1.0])
)  # abduction turns the thumb out of the palm plane (opposition)
THUMB_ABD_REF = 0.9  # rad: the rim pre-shape (knob grasps at 1.0 close only with this plane)
THUMB_FRAME0 = _thumb_frame0()
FINGER_ABD_AXIS = np.array([0.0, 0.0, -1.0])  # abduction > 0 tilts a finger toward the thumb


def _thumb_base(scale: float, abd: float):
    """CMC position, rest direction and flexion direction of the thumb (hand frame)."""
    frame = rotation(THUMB_ABD_AXIS, abd) @ THUMB_FRAME0
    return scale * THUMB_CMC, frame[:, 1], frame[:, 2]


def _chain(base, u, w, lengths, cum_angles):
    """Joint points of a planar chain: (..., 4, 3) for cumulative angles (..., 3)."""
    d = np.cos(cum_angles)[..., None] * u + np.sin(cum_angles)[..., None] * w  # (..., 3, 3)
    steps = np.asarray(lengths)[:, None] * d
    pts = base + np.concatenate([np.zeros_like(steps[..., :1, :]), np.cumsum(steps, axis=-2)], -2)
    return pts


def digit_geometry(pose: HandPose, digit: str):
    """base, u, w, lengths, radii of one digit (hand frame)."""
    s = pose.scale
    if digit == "thumb":
        base, u, w = _thumb_base(s, pose.thumb_abd)
        return base, u, w, s * HAND_LENGTH_M * np.array(THUMB_RATIOS), s * np.array(THUMB_RADII)
    i = FINGERS.index(digit)
    base, u, w = _finger_base(digit, s, pose.finger_abd[i])
    lengths = s * HAND_LENGTH_M * np.array(FINGER_RATIOS[digit])
    return base, u, w, lengths, s * np.array(FINGER_RADII[digit])


def palm_capsules(scale: float):
    """(4, 2, 3) endpoints and (4,) radii of the palm capsules, hand frame."""
    ends = np.array([[[*WRIST_XY[f], 0.0], [*MCP_XY[f], 0.0]] for f in FINGERS]) * scale
    return ends, np.full(4, PALM_RADIUS * scale)


def capsules(pose: HandPose) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """All hand capsules in the object frame: endpoints (N, 2, 3), radii (N,), link names."""
    ends, radii = palm_capsules(pose.scale)
    all_ends, all_r, names = [ends], [radii], [f"palm_{f}" for f in FINGERS]
    for digit in DIGITS:
        base, u, w, lengths, rad = digit_geometry(pose, digit)
        ang = pose.thumb_angles if digit == "thumb" else pose.finger_angles[FINGERS.index(digit)]
        pts = _chain(base, u, w, lengths, np.cumsum(ang))
        all_ends.append(np.stack([pts[:-1], pts[1:]], 1))
        all_r.append(rad)
        names += [f"{digit}_{k}" for k in range(3)]
    ends = np.concatenate(all_ends) @ pose.R.T + pose.t
    return ends, np.concatenate(all_r), names


def joint_points_torch(joints, scale):
    """The hand's joint points in its own frame, differentiably: (B, 28, 3) for joints
    (B, 20) rad in ``JOINT_NAMES`` order and scale (B,). The palm's 8 capsule ends, then
    each digit's base and the ends of its 3 segments (``capsules``' endpoints, thumb
    first): the points a pose loss weighs a configuration by. In float32 at least,
    whatever the inputs' precision (under bf16 autocast, joint angles of 2-3
    significant digits would move a fingertip by millimetres)."""
    import torch  # noqa: PLC0415 (synthesis and --help use the NumPy kinematics; torch costs 1.6 s)

    dtype = torch.promote_types(joints.dtype, torch.float32)
    joints, scale = joints.to(dtype), scale.to(dtype)

    def const(a):
        if isinstance(a, torch.Tensor):
            return a.to(dtype=joints.dtype, device=joints.device)
        return torch.as_tensor(np.asarray(a), dtype=joints.dtype, device=joints.device)

    B = joints.shape[0]
    s = scale.reshape(B, 1, 1)
    palm, _ = palm_capsules(1.0)
    pts = [const(palm.reshape(8, 3)).expand(B, 8, 3) * s]
    j = joints.reshape(B, 20)
    # the thumb: abduction turns its base frame about a fixed axis (Rodrigues, batched)
    a = const(THUMB_ABD_AXIS)
    K = const([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    ab = j[:, 17].reshape(B, 1, 1)
    rot = (
        torch.eye(3, dtype=j.dtype, device=j.device)
        + torch.sin(ab) * K
        + (1 - torch.cos(ab)) * (K @ K)
    )
    frame = rot @ const(THUMB_FRAME0)
    chains = [
        (
            const(THUMB_CMC).expand(B, 3),
            frame[:, :, 1],
            frame[:, :, 2],
            HAND_LENGTH_M * const(THUMB_RATIOS),
            j[:, [16, 18, 19]],
        )
    ]
    z = const([0.0, 0.0, 1.0]).expand(B, 3)
    for i, f in enumerate(FINGERS):
        abd = j[:, 4 * i + 1]
        u = torch.stack([torch.sin(abd), torch.cos(abd), torch.zeros_like(abd)], 1)
        base = const([*MCP_XY[f], 0.0]).expand(B, 3)
        chains.append(
            (
                base,
                u,
                z,
                HAND_LENGTH_M * const(FINGER_RATIOS[f]),
                j[:, [4 * i, 4 * i + 2, 4 * i + 3]],
            )
        )
    for base, u, w, lengths, ang in chains:
        cum = torch.cumsum(ang, 1)[..., None]  # (B, 3, 1)
        steps = lengths[None, :, None] * (torch.cos(cum) * u[:, None] + torch.sin(cum) * w[:, None])
        digit = torch.cat([base[:, None], base[:, None] + torch.cumsum(steps, 1)], 1)
        pts.append(digit * s)
    return torch.cat(pts, 1)
