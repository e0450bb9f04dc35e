"""Does a grasp hold? The protocol, the same for synthesised and recalled grasps:

1. the object rests on the table; the hand, open (every flexion at most
   ``PREGRASP_FLEX_RAD``, the abductions the grasp's), is placed ``PREGRASP_M`` back
   along its approach; a start that already penetrates
   the object by more than 2 mm fails (``penetrates_at_start``);
2. the wrist moves along the approach to the grasp pose (``APPROACH_S``); if the object
   has moved by more than 2 cm or 10 deg it fails (``knocked_over``);
3. the joints are driven from open to the grasp's angles plus ``SQUEEZE_RAD`` on every
   flexion (``CLOSE_S``, then ``SETTLE_S``);
4. the wrist lifts ``LIFT_M`` (``LIFT_S``) and holds ``HOLD_S``, gravity along -z (or,
   for the ``directions`` variant, the hold repeated with gravity along each given
   direction). The hold ends early once the object is at rest in the hand (``REST_S``)
   or has fallen back on the table (``FELL_M``): the rest of it cannot change the
   outcome.

It holds when, at the end, the object's pose relative to the hand differs from the
one at the start of the lift by less than ``HOLD_M`` and ``HOLD_DEG``; otherwise the
failure is ``falls`` (the object is back on the table) or ``slips``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from multigrasp.hand.kinematics import JOINT_NAMES, HandPose
from multigrasp.physics.model import SKIN_FRICTION, scene_model

log = logging.getLogger(__name__)

PREGRASP_M = 0.05
APPROACH_S, CLOSE_S, SETTLE_S, LIFT_S, HOLD_S = 0.25, 0.3, 0.15, 0.4, 1.0
SQUEEZE_RAD = 0.3
# the pre-grasp posture: the hand open. Opening each flexion only 0.3 rad short of the
# grasp's (as before) left a digit that wraps the far side of a body behind it, and the
# move in along the approach dragged it through the body (penetrates_at_start) or
# pushed the object over (knocked_over): 5 of 48 side grasps
PREGRASP_FLEX_RAD = 0.0
LIFT_M = 0.10
HOLD_M, HOLD_DEG = 0.02, 10.0
START_PENETRATION_M = 0.002
FELL_M = 0.05  # an object on the table this far behind the lifting hand has fallen: the
# check stops there (its outcome, falls, is what the full lift and hold would give)
# An object at rest in the hand partway through the hold (it moved less than
# REST_M / REST_DEG over the last REST_S, and less than half the tolerances in all) is
# held: the forces are constant, and even a creep at that rate would move it at most
# 2 mm and 1 degree more over the rest of the hold, inside the tolerances
REST_S, REST_M, REST_DEG = 0.2, 5e-4, 0.25
DIRECTIONS = {
    "down": (0, 0, -1),
    "+x": (1, 0, 0),
    "-x": (-1, 0, 0),
    "+y": (0, 1, 0),
    "-y": (0, -1, 0),
    "up": (0, 0, 1),
}


@dataclass
class PhysicsResult:
    holds: bool
    failure: str | None  # penetrates_at_start, knocked_over, slips, falls
    moved_m: float  # object displacement relative to the hand over the lift and hold
    turned_deg: float
    per_direction: dict = field(default_factory=dict)  # direction -> holds (variant)
    simulated_s: float = 0.0  # how far the protocol ran (it stops at a fall or at rest)


def _pose(d, bid):
    return d.xpos[bid].copy(), d.xmat[bid].reshape(3, 3).copy()


def _angle(Ra, Rb) -> float:
    c = (np.trace(Ra.T @ Rb) - 1) / 2
    return float(np.degrees(np.arccos(np.clip(c, -1, 1))))


def _mat_to_quat(R: np.ndarray) -> np.ndarray:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, R.astype(np.float64).ravel())
    return q


class _Trial:
    """One grasp's MuJoCo scene as it is stepped: the object, the palm, the wrist's
    mocap target and the driven joints."""

    def __init__(self, m):
        import mujoco

        self.m, self.d = m, mujoco.MjData(m)
        self.obj_b, self.palm_b = m.body("object").id, m.body("palm").id
        self.target = m.body("target").mocapid[0]
        self.act = np.array([m.actuator(n).id for n in JOINT_NAMES])

    def run(self, seconds, update=None, until=None) -> None:
        """Step ``seconds``; ``update(fraction done)`` before each step; stop early
        where ``until()`` (asked every 10 steps)."""
        import mujoco

        n = max(1, round(seconds / self.m.opt.timestep))
        for i in range(n):
            if update is not None:
                update((i + 1) / n)
            mujoco.mj_step(self.m, self.d)
            if until is not None and i % 10 == 9 and until():
                return

    def move(self, frac: float, p0, p1) -> None:
        self.d.mocap_pos[self.target] = p0 + frac * (p1 - p0)

    def relative(self):
        return _relative(self.d, self.obj_b, self.palm_b)

    def object_pose(self):
        return _pose(self.d, self.obj_b)


def check_grasp(
    obj,
    pose: HandPose,
    friction: float | None = None,
    density_factor: float = 1.0,
    squeeze: float = SQUEEZE_RAD,
    directions: tuple[str, ...] = (),
) -> PhysicsResult:
    """Run the protocol on ``obj`` (world frame) for the grasp ``pose`` (wrist pose,
    joints and scale in the world frame; its joints are the grasp's, closed)."""
    trial = _Trial(
        scene_model(
            obj, pose.scale, SKIN_FRICTION if friction is None else friction, density_factor
        )
    )
    m, d = trial.m, trial.d
    grasp = pose.joint_vector()
    flex = np.array(["abd" not in n for n in JOINT_NAMES])
    opened = np.where(flex, np.minimum(grasp, PREGRASP_FLEX_RAD), grasp)
    t = np.asarray(pose.t, float)
    start = _place_open(trial, pose, opened)
    if _penetration(m, d, trial.obj_b) > START_PENETRATION_M:
        return PhysicsResult(False, "penetrates_at_start", 0.0, 0.0)
    o0 = trial.object_pose()
    trial.run(APPROACH_S, lambda f: trial.move(f, start, t))
    o1 = trial.object_pose()
    log.debug(
        "approached: object moved %.3f m, %d contacts",
        np.linalg.norm(o1[0] - o0[0]),
        _touching(m, d, trial.obj_b),
    )
    if np.linalg.norm(o1[0] - o0[0]) > HOLD_M or _angle(o1[1], o0[1]) > HOLD_DEG:
        return PhysicsResult(
            False, "knocked_over", float(np.linalg.norm(o1[0] - o0[0])), _angle(o1[1], o0[1])
        )
    act = trial.act
    target_q = np.clip(
        grasp + squeeze * flex, m.actuator_ctrlrange[act, 0], m.actuator_ctrlrange[act, 1]
    )
    trial.run(CLOSE_S, lambda f: d.ctrl.__setitem__(act, opened + f * (target_q - opened)))
    trial.run(SETTLE_S)
    log.debug(
        "closed: object moved %.3f m, %d contacts",
        np.linalg.norm(d.xpos[trial.obj_b] - o0[0]),
        _touching(m, d, trial.obj_b),
    )
    rel0 = trial.relative()
    result = _lift_and_hold(trial, t, o0[0][2], rel0)  # the object's height at rest
    for name in directions if result.holds else ():
        m.opt.gravity[:] = 9.81 * np.asarray(DIRECTIONS[name], float)
        trial.run(HOLD_S)
        mv, tn = _moved(rel0, trial.relative())
        result.per_direction[name] = bool(mv < HOLD_M and tn < HOLD_DEG)
    return result


def _place_open(trial: _Trial, pose: HandPose, opened: np.ndarray) -> np.ndarray:
    """The open hand ``PREGRASP_M`` back along the approach (wrist and target there,
    joints and their drive at ``opened``); -> that start position."""
    import mujoco

    m, d = trial.m, trial.d
    R, t = np.asarray(pose.R, float), np.asarray(pose.t, float)
    start = t - PREGRASP_M * R[:, 2]
    q = _mat_to_quat(R)
    d.mocap_pos[trial.target], d.mocap_quat[trial.target] = start, q
    palm_q = m.joint("palm").qposadr[0]
    d.qpos[palm_q : palm_q + 3], d.qpos[palm_q + 3 : palm_q + 7] = start, q
    d.qpos[np.array([m.joint(n).qposadr[0] for n in JOINT_NAMES])] = opened
    d.ctrl[trial.act] = opened
    mujoco.mj_forward(m, d)
    return start


def _lift_and_hold(trial: _Trial, t: np.ndarray, rest_z: float, rel0) -> PhysicsResult:
    """Step 4: lift from ``t`` and hold, ending early at a fall or at rest; the object's
    pose relative to the hand against ``rel0`` (at the start of the lift) decides.
    ``rest_z``: the object's height standing on the table, which a fallen one is back
    within 2 cm of."""
    d, obj_b = trial.d, trial.obj_b
    up = t + np.array([0.0, 0.0, LIFT_M])

    def fell() -> bool:  # back on the table and left behind: nothing can change that
        on_table = d.xpos[obj_b][2] < rest_z + 0.02
        return on_table and _moved(rel0, trial.relative())[0] > FELL_M

    recent = []  # (time, relative pose) at each look during the hold

    def at_rest() -> bool:
        now = trial.relative()
        recent.append((d.time, now))
        while recent[0][0] < d.time - REST_S - 1e-9:
            recent.pop(0)
        if recent[-1][0] - recent[0][0] < REST_S - 0.05:
            return False
        creep, twist = np.max([_moved(rel, now) for _, rel in recent], axis=0)
        moved, turned = _moved(rel0, now)
        return creep < REST_M and twist < REST_DEG and moved < HOLD_M / 2 and turned < HOLD_DEG / 2

    trial.run(LIFT_S, lambda f: trial.move(f, t, up), until=fell)
    if not fell():
        trial.run(HOLD_S, until=lambda: fell() or at_rest())
    moved, turned = _moved(rel0, trial.relative())
    log.debug(
        "held: object z %.3f, moved %.3f m, %.1f deg, %d contacts",
        d.xpos[obj_b][2],
        moved,
        turned,
        _touching(trial.m, d, obj_b),
    )
    holds = moved < HOLD_M and turned < HOLD_DEG
    failure = None
    if not holds:
        failure = "falls" if d.xpos[obj_b][2] < rest_z + 0.02 else "slips"
    return PhysicsResult(holds, failure, moved, turned, simulated_s=float(d.time))


def _relative(d, obj_b, palm_b):
    po, Ro = _pose(d, obj_b)
    ph, Rh = _pose(d, palm_b)
    return Rh.T @ (po - ph), Rh.T @ Ro


def _moved(rel0, rel1) -> tuple[float, float]:
    return float(np.linalg.norm(rel1[0] - rel0[0])), _angle(rel1[1], rel0[1])


def _hand_contacts(m, d, obj_b):
    """(hand body, contact) of every contact between the hand and the object."""
    for c in d.contact[: d.ncon]:
        b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
        if (b1 == obj_b) != (b2 == obj_b) and 0 not in (b1, b2):
            yield (b2 if b1 == obj_b else b1), c


def _touching(m, d, obj_b) -> int:
    """How many hand links touch the object."""
    return len({body for body, _ in _hand_contacts(m, d, obj_b)})


def _penetration(m, d, obj_b) -> float:
    """The deepest contact between the hand and the object (m, >= 0)."""
    return max([0.0] + [-c.dist for _, c in _hand_contacts(m, d, obj_b)])
