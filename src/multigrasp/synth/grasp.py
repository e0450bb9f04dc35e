"""Grasp synthesis per grasp kind: place the palm by a grasp region, approach, close.

Each kind chooses the palm orientation (its normal = approach direction), a
pre-shape and where the grasp centre should sit in front of the palm; the
palm then moves along the approach until a link touches and every digit
closes onto the object (``closing.close_hand``). Where the palm goes is drawn from
the set of placements the dataset names (``placements``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multigrasp.camera import rotation, unit
from multigrasp.hand import closure as closing
from multigrasp.hand import kinematics
from multigrasp.hand.kinematics import PALM_RADIUS, HandPose
from multigrasp.physics.wrench import epsilon
from multigrasp.synth.objects import WIDE_RIM_M, GraspRegion, SynthObject
from multigrasp.synth.placements import (
    CURL_KINDS,
    HOLD_RIM_BACK_M,
    HOLD_SIDE_Y_M,
    HOLDING_PRESHAPES,
    PLACEMENTS,
    PRESHAPES,
    SEARCH_TRIES,
    SEARCHED,
    SEARCHED_RIM_M,
    draw_params,
    type_search,
)

FINGER_SPREAD = np.array([1.5, 0.5, -0.5, -1.5])  # abduction of each finger, in units of spread
HAND_SCALE = (0.9, 1.1)
APPROACH_JITTER = np.deg2rad(10.0)
ROLL_JITTER = np.deg2rad(15.0)
Z = np.array([0.0, 0.0, 1.0])
TABLE_MARGIN = 0.004  # the pre-shaped hand starts at least this far above the table
# Force closure (physics/wrench.py) with friction FC_MU, below the skin's 0.6 that the
# physics check uses (a margin); a grasp whose epsilon is below EPS_MIN is refused
FC_MU = 0.5
EPS_MIN = 0.05
# rim: the palm is moved back from the opening's centre, against the fingers, by this
# share of the rim radius, so the fingers drape over the far rim and the thumb closes
# on the near one (centred, every contact lay on the far side: no force closure)
RIM_BACK = (0.5, 1.0)
# a wide rim (objects.WIDE_RIM_M) is gripped at its edge facing the camera, within this
# azimuth, the palm this far outside the rim so that the thumb closes on the outer wall
WIDE_RIM_JITTER = np.deg2rad(6.0)
WIDE_RIM_OUT_M = (0.0, 0.015)

# an arch looks the same turned half a turn about its apex's vertical: its grasps are
# drawn on either side
HALF_TURN_KINDS = ("top_handle",)
ON_PART_M = 0.003  # a contact this near a handle's tube is on the handle


@dataclass
class Grasp:
    """One synthesised grasp (object frame, metres)."""

    kind: str
    centre: np.ndarray  # grasp centre: the label point
    approach: np.ndarray  # unit direction in which the hand moved onto the object
    closure: closing.Closure
    epsilon: float | None = None  # force-closure quality of the contacts (physics.wrench),
    # computed under the force-closure rule

    @property
    def ok(self) -> bool:
        return self.closure.failure is None

    @property
    def contact_centroid(self) -> np.ndarray:
        pts = self.closure.contact_points
        return pts.mean(axis=0) if len(pts) else self.centre


def _jitter(R: np.ndarray, rng: np.random.Generator, roll: float) -> np.ndarray:
    """Tilt the approach by up to APPROACH_JITTER and roll the wrist by +-roll."""
    z = R[:, 2]
    tilt_axis = np.cross(z, rng.normal(size=3))
    R = rotation(unit(tilt_axis), rng.uniform(0, APPROACH_JITTER)) @ R
    return rotation(unit(R[:, 2]), rng.uniform(-roll, roll)) @ R


def _frame(approach: np.ndarray, fingers: np.ndarray) -> np.ndarray:
    z = unit(approach)
    y = unit(fingers - z * (fingers @ z))
    return np.stack([np.cross(y, z), y, z], axis=1)


def _placement(kind: str, region: GraspRegion, rng: np.random.Generator, holding: bool):
    """(hand axes R, grasp centre in hand frame, roll jitter) for one kind."""
    if kind in ("rim", "knob"):
        az = rng.uniform(0, 2 * np.pi)
        R = _frame(-Z, np.array([np.cos(az), np.sin(az), 0.0]))
        if kind == "rim" and holding:
            return R, np.array([0.0, region.size + HOLD_RIM_BACK_M, PALM_RADIUS + 0.005]), 0.0
        if kind == "rim":  # flat hand over the opening, fingers draped over the far rim
            return R, np.array([0.0, 0.0, PALM_RADIUS + 0.005]), 0.0
        return R, np.array([0.01, 0.06, PALM_RADIUS + 0.025]), 0.0
    if kind == "side":
        az = rng.uniform(0, 2 * np.pi)
        r_hat = np.array([np.cos(az), np.sin(az), 0.0])
        R = _frame(-r_hat, np.cross(-r_hat, Z))  # thumb up
        y = HOLD_SIDE_Y_M if holding else 0.035
        return R, np.array([0.0, y, PALM_RADIUS + region.size]), ROLL_JITTER
    if kind == "handle":
        out = region.outward
        R = _frame(-out, np.cross(-out, Z))  # palm faces the body, thumb up
        return R, np.array([0.0, 0.06, PALM_RADIUS + region.size + 0.004]), ROLL_JITTER
    if kind in ("top_handle", "tab"):  # palm down, the fingers across the bar or tab
        side = 1.0 if rng.random() < 0.5 else -1.0
        bar = region.axis
        R = _frame(-Z, side * np.cross(Z, bar))
        return R, np.array([0.0, 0.06, PALM_RADIUS + region.size + 0.004]), ROLL_JITTER
    raise ValueError(f"unknown grasp kind {kind!r}")


def _wide_rim_placement(az: float):
    """A wide rim's edge at azimuth ``az``: palm down over the edge, the fingers pointing
    into the opening (away from the camera), the thumb closing on the outer wall."""
    R = _frame(-Z, -np.array([np.cos(az), np.sin(az), 0.0]))
    return R, np.array([0.0, 0.0, PALM_RADIUS + 0.005]), 0.0


def synthesise(
    obj: SynthObject,
    kind: str,
    rng: np.random.Generator,
    standoff: float = 0.04,
    travel: float = 0.12,
    force_closure: bool = False,
    toward: float | None = None,
    placements: str = "per_type",
) -> Grasp:
    """Draw one grasp of ``kind`` on ``obj`` with random approach, position and roll.
    ``force_closure``: a closure whose contacts are not in force closure refused
    (``closure_quality``), and "contact" rim grasps placed off-centre (``RIM_BACK``).
    ``toward``: the camera's azimuth (rad, object frame), where a wide rim is gripped
    (random if None). ``placements``: one of ``PLACEMENTS``."""
    if kind not in obj.regions:
        raise ValueError(f"{obj.type_name} affords {obj.affords}, not {kind!r}")
    if placements not in PLACEMENTS:
        raise ValueError(f"placements must be one of {PLACEMENTS}, not {placements!r}")
    holding = placements != "contact"
    region = obj.regions[kind]
    wide = kind == "rim" and region.size > WIDE_RIM_M
    narrow = kind == "rim" and region.size < SEARCHED_RIM_M
    searched = type_search().get(obj.placed_as or obj.type_name, {})
    typed = searched.get(kind) if placements == "per_type" else None
    search = typed or SEARCHED[placements].get(kind)
    if search is not None and (typed or not (wide or narrow)):
        for _ in range(SEARCH_TRIES.get(kind, 1)):
            params = draw_params(rng, search)
            g = part_grasp(obj, kind, params, rng, standoff, travel, force_closure, toward)
            if g.ok or g.closure.failure == "no_force_closure":
                return g
        if kind == "knob":  # the first generator's knob grasps never hold
            return g
        # where the searched placement finds no closure (the espresso cup's handle, 3
        # cm above the table), a rim or side gets the "holding" placement, a handle the
        # first generator's
        holding = kind in ("rim", "side")
    if wide:
        az = rng.uniform(0, 2 * np.pi) if toward is None else toward
        az += rng.uniform(-WIDE_RIM_JITTER, WIDE_RIM_JITTER)
        centre = obj.afforded_point(kind, az)
        R, grip, roll = _wide_rim_placement(az)
    else:
        centre = region.point + rng.uniform(*region.slide) * region.axis
        if kind == "rim":
            centre = centre + np.append(rng.uniform(-0.006, 0.006, 2), 0.0)
        R, grip, roll = _placement(kind, region, rng, holding)
    R = _jitter(R, rng, roll)
    scale = rng.uniform(*HAND_SCALE)
    pre = (HOLDING_PRESHAPES if holding and not wide else PRESHAPES).get(kind, PRESHAPES[kind])
    held = centre  # where the hand aims
    if wide:
        out = np.array([np.cos(az), np.sin(az), 0.0])
        held = centre + rng.uniform(*WIDE_RIM_OUT_M) * out
    elif kind == "rim" and force_closure and not holding:
        back = R[:, 1] - Z * R[2, 1]
        held = centre - rng.uniform(*RIM_BACK) * region.size * back / np.linalg.norm(back)
    pose = HandPose(
        R=R,
        t=held - R @ (grip * scale) - R[:, 2] * standoff,
        scale=scale,
        finger_angles=np.tile(np.asarray(pre.finger_flex, dtype=np.float64), (4, 1)),
        finger_abd=FINGER_SPREAD * pre.spread,
        thumb_angles=np.asarray(pre.thumb_flex, dtype=np.float64).copy(),
        thumb_abd=pre.thumb_abd,
    )
    lift = _lift_above_table(pose)
    if kind == "side":  # a side grasp's centre rises with the hand
        centre = centre + lift * Z
    curl = holding and not wide and kind in CURL_KINDS
    return _approach_and_close(obj, kind, centre, pose, R[:, 2].copy(), travel, curl, force_closure)


def _lift_above_table(pose: HandPose) -> float:
    """Raise ``pose`` until every capsule clears the table by TABLE_MARGIN; -> the lift."""
    ends, radii, _ = kinematics.capsules(pose)
    lift = max(0.0, TABLE_MARGIN - float((ends[..., 2].min(axis=1) - radii).min()))
    pose.t = pose.t + lift * Z
    return lift


def _approach_and_close(
    obj: SynthObject,
    kind: str,
    centre: np.ndarray,
    pose: HandPose,
    a: np.ndarray,
    travel: float,
    curl: bool,
    force_closure: bool,
    part=None,
) -> Grasp:
    """Move the hand along ``a`` until a link touches, close it and check the closure;
    with ``part``, fewer than two contacts on that part fail ``off_KIND``."""
    if not closing.approach(obj.sdf, pose, a, travel):
        closure = closing.Closure(pose, [], np.zeros((0, 3)), 0.0, 0.0, "start_collision")
        return Grasp(kind, centre, a, closure)
    closure = closing.close_hand(obj.sdf, pose, curl=curl)
    if closure.failure is None and part is not None:
        if (part.sdf(closure.contact_points) < ON_PART_M).sum() < 2:
            closure.failure = f"off_{kind}"
    eps = closure_quality(obj, closure) if force_closure else None
    return Grasp(kind, centre, a, closure, eps)


def part_grasp(
    obj: SynthObject,
    kind: str,
    params: dict,
    rng: np.random.Generator,
    standoff: float = 0.04,
    travel: float = 0.12,
    force_closure: bool = False,
    toward: float | None = None,
) -> Grasp:
    """A rim, side, handle, top-handle or knob grasp placed by ``params`` (a
    ``SEARCHED`` entry's names), kept above the table, approached and closed as every
    kind is. A handle or knob grasp is refused when fewer than two contacts lie on that
    part (``off_KIND``). ``toward``: the camera's azimuth, where a wide rim is held. A rim,
    knob or side placement with an ``azimuth`` parameter (rad from +x, 0-pi) sits at that
    azimuth or its mirror image through the x-z plane, otherwise at a random one."""
    region = obj.regions[kind]
    wide = kind == "rim" and region.size > WIDE_RIM_M
    if kind in ("rim", "knob", "side"):  # the part's frame at an azimuth about the axis
        if "azimuth" in params:  # searched: handles, spouts and arches lie in the x-z
            # plane, so the azimuth and its mirror image through that plane are alike
            az = params["azimuth"] * rng.choice((-1.0, 1.0))
        else:
            az = rng.uniform(0, 2 * np.pi)
        if wide and toward is not None:
            az = toward + rng.uniform(-WIDE_RIM_JITTER, WIDE_RIM_JITTER)
        out, along = np.array([np.cos(az), np.sin(az), 0.0]), Z
        centre = held = region.point
        if kind == "rim":  # held at the near rim; the label is the opening's centre
            centre = region.point + np.append(rng.uniform(-0.006, 0.006, 2), 0.0)
            held = centre + region.size * out
            if wide:  # or, on a wide rim, the edge held (objects.afforded_point)
                centre = held = obj.afforded_point(kind, az)
        if kind == "side":  # held on the body's surface, up or down its slide
            centre = region.point + params["slide"] * region.slide[1] * region.axis
            held = centre + region.size * out
    else:
        out, along = region.outward, region.axis
        centre = region.point + params["slide"] * region.slide[1] * region.axis
        held = centre
    tangent = np.cross(along, out)
    if kind in HALF_TURN_KINDS and rng.random() < 0.5:
        tangent, along = -tangent, -along
    a = unit(
        -params["approach_out"] * out
        + params["approach_tangent"] * tangent
        + params["approach_along"] * along
    )
    if kind in ("rim", "knob"):  # the fingers across the opening, or over the lid
        ref = -out
    else:
        ref = np.cross(a, Z) if abs(a @ Z) < 0.95 else tangent
    R = rotation(unit(a), params["roll"]) @ _frame(a, unit(ref))
    scale = rng.uniform(*HAND_SCALE)
    grip = np.array([params["grip_x"], params["grip_y"], params["grip_z"]])
    pose = HandPose(
        R=R,
        t=held - R @ (grip * scale) - a * standoff,
        scale=scale,
        finger_angles=np.tile([0.0, params["pip"], params["dip"]], (4, 1)),
        finger_abd=FINGER_SPREAD * params.get("spread", 0.05),
        thumb_angles=np.array([0.0, params["thumb_flex"], params["thumb_flex"]]),
        thumb_abd=params["thumb_abd"],
    )
    lift = _lift_above_table(pose)
    if kind == "side":  # a side grasp's centre rises with the hand
        centre = centre + lift * Z
    curl = params["curl"] > 0.5
    tube = None if kind in ("rim", "side") else obj.part_near(region.point)
    return _approach_and_close(obj, kind, centre, pose, a, travel, curl, force_closure, tube)


def closure_quality(obj: SynthObject, closure: closing.Closure) -> float:
    """The contacts' epsilon quality about the object's centre of mass (torques over half
    its diagonal); a closure otherwise accepted fails ``no_force_closure`` below
    ``EPS_MIN``."""
    if closure.failure is not None:
        return 0.0
    length = 0.5 * float(np.linalg.norm(obj.mesh.extents))
    eps = epsilon(
        closure.contact_points, closure.contact_normals, obj.mesh.center_mass, FC_MU, length
    )
    if eps < EPS_MIN:
        closure.failure = "no_force_closure"
    return eps


def execute(
    obj: SynthObject,
    pose: HandPose,
    standoff: float = 0.04,
    travel: float = 0.12,
    force_closure: bool = False,
):
    """The generator's own approach and closure from a given wrist pose and pre-shape
    (a recalled configuration): the hand starts ``standoff`` back along its palm
    normal, moves on until a link touches (at most ``travel``) and closes every digit.
    -> ``closing.Closure``, accepted when its ``failure`` is None (the synthesis rules;
    ``force_closure`` as in ``synthesise``)."""
    a = pose.R[:, 2] / np.linalg.norm(pose.R[:, 2])
    pose.t = pose.t - standoff * a
    if not closing.approach(obj.sdf, pose, a, travel):
        return closing.Closure(pose, [], np.zeros((0, 3)), 0.0, 0.0, "start_collision")
    closure = closing.close_hand(obj.sdf, pose)
    if force_closure:
        closure_quality(obj, closure)
    return closure
