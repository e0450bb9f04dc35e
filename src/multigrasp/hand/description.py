"""The kinematic hand of synthesis as files other tools read: URDF and MuJoCo MJCF.

Both describe the same tree as ``hand.kinematics``: a palm link (the hand frame: origin at
the palm centre, +x thumb side, +y fingers, +z out of the palm) with four palm capsules,
and per digit an abduction joint, then three flexion joints about each link's +x, each
link a capsule along its +y. Joint names and limits are ``JOINT_NAMES`` and the
ones ``recall.json`` reports; a hand of scale s is the 0.18 m hand scaled by s.
URDF has no capsule, so each is a cylinder with a sphere at either end.
"""

from __future__ import annotations

import functools
import warnings
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from multigrasp.files import atomic_write_bytes
from multigrasp.hand import kinematics

TISSUE_DENSITY = 1060.0  # kg/m^3, soft tissue (ICRP Publication 23)
URDF_NAME, MJCF_NAME = "multigrasp_hand.urdf", "multigrasp_hand.xml"
# Position actuators: torque = kp (target - angle), clipped to the joint's force limit.
# Finger flexors give ~20-40 N at the fingertip, i.e. ~1-2 N m about the MCP joint
# (5-10 cm lever); the distal joints are weaker.
JOINT_KP = 4.0  # N m / rad
FORCE_LIMIT = {"mcp_flex": 1.5, "cmc_flex": 1.5, "pip": 0.8, "mcp": 0.8, "dip": 0.4, "ip": 0.4}
ABD_FORCE_LIMIT = 0.6  # N m, abduction of fingers and thumb
JOINT_DAMPING = 0.1  # N m s / rad
# reflected inertia of the joints (kg m^2): the links alone weigh grams, and kp on them
# would oscillate at ~2,000 rad/s, beyond what a 2 ms step can follow; with this the
# closed loop runs at ~45 rad/s, about critically damped by JOINT_DAMPING
JOINT_ARMATURE = 0.002


WRIST_KP = (2000.0, 50.0)  # N / m for the wrist's slides, N m / rad for its hinges: stiff,
# an arm holding the hand where it is told
WRIST_DAMPING = (100.0, 2.0)  # N s / m, N m s / rad: about critically damped
WRIST_JOINTS = ("wrist_x", "wrist_y", "wrist_z", "wrist_rx", "wrist_ry", "wrist_rz")
ROOT_FRAME_NOTE = (
    " The root link palm is the hand frame: origin at the palm centre, +x toward the "
    "thumb, +y toward the fingertips, +z out of the palm (the fingers flex toward +z); "
    "metres, radians. A recalled configuration (recall.json) places this frame at "
    "wrist_position_m with rotation wrist_rotation. "
)


@dataclass(frozen=True)
class Joint:
    """A revolute joint and the link it moves; ``origin``/``rotation`` place the child
    link's frame in its parent's at zero angle."""

    name: str
    parent: str
    child: str
    origin: np.ndarray
    rotation: np.ndarray
    axis: np.ndarray
    limits: tuple[float, float]
    length: float = 0.0  # the child's capsule along its +y (0: no geometry)
    radius: float = 0.0


def joints(scale: float = 1.0) -> list[Joint]:
    """The hand's joints, parent first (abduction, then the three flexions, per digit)."""
    eye, zero = np.eye(3), np.zeros(3)
    out: list[Joint] = []
    for digit in (*kinematics.FINGERS, "thumb"):
        thumb = digit == "thumb"
        if thumb:
            base, abd_axis = scale * kinematics.THUMB_CMC, kinematics.THUMB_ABD_AXIS
            frame0, abd_lim = kinematics.THUMB_FRAME0, kinematics.THUMB_ABD_LIMITS
            names = ("thumb_cmc_abd", "thumb_cmc_flex", "thumb_mcp", "thumb_ip")
            lengths, radii, flex_lim = (
                kinematics.THUMB_RATIOS,
                kinematics.THUMB_RADII,
                kinematics.THUMB_LIMITS,
            )
        else:
            x, y = kinematics.MCP_XY[digit]
            base, abd_axis = scale * np.array([x, y, 0.0]), kinematics.FINGER_ABD_AXIS
            frame0, abd_lim = eye, kinematics.FINGER_ABD_LIMITS
            names = tuple(f"{digit}_{j}" for j in ("mcp_abd", "mcp_flex", "pip", "dip"))
            lengths, radii = kinematics.FINGER_RATIOS[digit], kinematics.FINGER_RADII[digit]
            flex_lim = kinematics.FINGER_LIMITS
        lengths = scale * kinematics.HAND_LENGTH_M * np.asarray(lengths)
        abd = f"{digit}_abd"
        out.append(Joint(names[0], "palm", abd, base, eye, abd_axis, tuple(abd_lim)))
        parent, origin, rot = abd, zero, frame0
        for k in range(3):
            child = f"{digit}_{k}"
            lim = (0.0, float(flex_lim[k]))
            x_axis = np.array([1.0, 0.0, 0.0])
            out.append(
                Joint(
                    names[k + 1],
                    parent,
                    child,
                    origin,
                    rot,
                    x_axis,
                    lim,
                    lengths[k],
                    scale * radii[k],
                )
            )
            parent, origin, rot = child, np.array([0.0, lengths[k], 0.0]), eye
    return out


def force_limit(joint: str) -> float:
    if joint.endswith("abd"):
        return ABD_FORCE_LIMIT
    return next(v for k, v in FORCE_LIMIT.items() if joint.endswith(k))


def nums(v) -> str:
    """Numbers as URDF and MJCF attributes take them: space-separated, 9 digits."""
    return " ".join(f"{float(x):.9g}" for x in np.atleast_1d(v))


def _rpy(R: np.ndarray) -> np.ndarray:
    return Rotation.from_matrix(R).as_euler("xyz")  # URDF: fixed-axis roll, pitch, yaw


def _capsule_mass(length: float, radius: float) -> float:
    return TISSUE_DENSITY * np.pi * radius**2 * (length + 4.0 / 3.0 * radius)


def _urdf_capsule(link: ET.Element, a: np.ndarray, b: np.ndarray, radius: float) -> None:
    """A cylinder from a to b and two end spheres, as visual and collision."""
    d = b - a
    z = d / np.linalg.norm(d)
    R = Rotation.align_vectors([z], [[0.0, 0.0, 1.0]])[0].as_matrix()
    parts = [((a + b) / 2, _rpy(R), ("cylinder", {"radius": radius, "length": np.linalg.norm(d)}))]
    parts += [(p, np.zeros(3), ("sphere", {"radius": radius})) for p in (a, b)]
    for tag in ("visual", "collision"):
        for xyz, rpy, (shape, attrs) in parts:
            el = ET.SubElement(link, tag)
            ET.SubElement(el, "origin", xyz=nums(xyz), rpy=nums(rpy))
            geo = ET.SubElement(el, "geometry")
            ET.SubElement(geo, shape, {k: nums(v) for k, v in attrs.items()})


def _urdf_inertial(link: ET.Element, mass: float, centre: np.ndarray, size: float) -> None:
    """A solid sphere's inertia of the link's mass: enough for simulators that need one."""
    el = ET.SubElement(link, "inertial")
    ET.SubElement(el, "origin", xyz=nums(centre), rpy="0 0 0")
    ET.SubElement(el, "mass", value=nums(mass))
    i = 0.4 * mass * size**2
    ET.SubElement(
        el,
        "inertia",
        ixx=nums(i),
        iyy=nums(i),
        izz=nums(i),
        ixy="0",
        ixz="0",
        iyz="0",
    )


def urdf(scale: float = 1.0) -> str:
    """The hand as a URDF robot named ``multigrasp_hand``, root link ``palm``."""
    robot = ET.Element("robot", name="multigrasp_hand")
    robot.append(ET.Comment(ROOT_FRAME_NOTE))
    palm = ET.SubElement(robot, "link", name="palm")
    ends, radii = kinematics.palm_capsules(scale)
    mass = sum(_capsule_mass(np.linalg.norm(e[1] - e[0]), r) for e, r in zip(ends, radii))
    _urdf_inertial(palm, mass, np.zeros(3), scale * 0.04)
    for (a, b), r in zip(ends, radii):
        _urdf_capsule(palm, a, b, r)
    for j in joints(scale):
        link = ET.SubElement(robot, "link", name=j.child)
        if j.length > 0:
            tip = np.array([0.0, j.length, 0.0])
            _urdf_inertial(link, _capsule_mass(j.length, j.radius), tip / 2, j.length / 2)
            _urdf_capsule(link, np.zeros(3), tip, j.radius)
        else:  # the abduction link: a point, with a token mass simulators accept
            _urdf_inertial(link, 1e-4, np.zeros(3), 1e-3)
        el = ET.SubElement(robot, "joint", name=j.name, type="revolute")
        ET.SubElement(el, "parent", link=j.parent)
        ET.SubElement(el, "child", link=j.child)
        ET.SubElement(el, "origin", xyz=nums(j.origin), rpy=nums(_rpy(j.rotation)))
        ET.SubElement(el, "axis", xyz=nums(j.axis))
        ET.SubElement(
            el,
            "limit",
            lower=nums(j.limits[0]),
            upper=nums(j.limits[1]),
            effort="5",
            velocity="3",
        )
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


@functools.lru_cache(maxsize=8)
def _quat(rotation: bytes) -> str:
    """A joint frame's rotation (3, 3) float64, as bytes, as an MJCF ``quat``: the hand has
    two (the identity and the thumb's), and a grasp check builds the hand anew."""
    R = np.frombuffer(rotation).reshape(3, 3)
    return nums(Rotation.from_matrix(R).as_quat(scalar_first=True))


def mjcf_body(parent: ET.Element, scale: float = 1.0, name: str = "palm") -> ET.Element:
    """Add the hand under ``parent`` (a MJCF ``worldbody`` or body): returns the palm body.
    Geoms are capsules with the hand's radii; masses come from TISSUE_DENSITY."""
    palm = ET.SubElement(parent, "body", name=name)
    ends, radii = kinematics.palm_capsules(scale)
    for i, ((a, b), r) in enumerate(zip(ends, radii)):
        ET.SubElement(
            palm,
            "geom",
            name=f"palm_{kinematics.FINGERS[i]}",
            type="capsule",
            fromto=nums(np.concatenate([a, b])),
            size=nums(r),
            density=nums(TISSUE_DENSITY),
        )
    bodies = {"palm": palm}
    for j in joints(scale):
        body = ET.SubElement(
            bodies[j.parent],
            "body",
            name=j.child,
            pos=nums(j.origin),
            quat=_quat(np.ascontiguousarray(j.rotation, float).tobytes()),
        )
        ET.SubElement(
            body,
            "joint",
            name=j.name,
            type="hinge",
            axis=nums(j.axis),
            range=nums(j.limits),
            limited="true",
        )
        if j.length > 0:
            ET.SubElement(
                body,
                "geom",
                name=j.child,
                type="capsule",
                fromto=nums([0.0, 0.0, 0.0, 0.0, j.length, 0.0]),
                size=nums(j.radius),
                density=nums(TISSUE_DENSITY),
            )
        else:
            ET.SubElement(
                body, "inertial", pos="0 0 0", mass="0.0001", diaginertia="1e-9 1e-9 1e-9"
            )
        bodies[j.child] = body
    return palm


def mjcf(scale: float = 1.0) -> str:
    """The hand as a MuJoCo model that can be simulated as it is: a 6-DoF wrist (slides
    along x, y, z of the world, then hinges about x, y' and z'': the palm at position p
    with rotation R is ``wrist_controls``) with position actuators, and a position
    actuator on each of the 20 joints (the gains and force limits of the grasp check),
    the hand's gravity compensated (an arm holds it)."""
    root = ET.Element("mujoco", model="multigrasp_hand")
    root.append(ET.Comment(ROOT_FRAME_NOTE))
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(root, "option", timestep="0.002", integrator="implicitfast")
    world = ET.SubElement(root, "worldbody")
    parent = world
    axes = np.eye(3)
    for k, name in enumerate(WRIST_JOINTS):
        parent = ET.SubElement(parent, "body", name=name)
        ET.SubElement(
            parent,
            "joint",
            name=name,
            type="slide" if k < 3 else "hinge",
            axis=nums(axes[k % 3]),
            damping=nums(WRIST_DAMPING[k >= 3]),
        )
        ET.SubElement(parent, "inertial", pos="0 0 0", mass="0.01", diaginertia="1e-5 1e-5 1e-5")
    palm = mjcf_body(parent, scale)
    for b in root.iter("body"):
        b.set("gravcomp", "1")
    for g in palm.iter("geom"):  # the hand touches what a scene adds (MuJoCo's default
        g.set("contype", "2")  # contype and conaffinity 1), not itself
        g.set("conaffinity", "1")
    for j in palm.iter("joint"):
        j.set("damping", nums(JOINT_DAMPING))
        j.set("armature", nums(JOINT_ARMATURE))
    act = ET.SubElement(root, "actuator")
    for k, name in enumerate(WRIST_JOINTS):
        ET.SubElement(act, "position", name=name, joint=name, kp=nums(WRIST_KP[k >= 3]))
    joint_actuators(act, scale)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode") + "\n"


def joint_actuators(act: ET.Element, scale: float = 1.0) -> None:
    """A position actuator on each of the 20 joints under the MJCF ``actuator`` element
    ``act``: ``JOINT_KP``, the joint's force limit, its range as the control range."""
    for j in joints(scale):
        lim = force_limit(j.name)
        ET.SubElement(
            act,
            "position",
            name=j.name,
            joint=j.name,
            kp=nums(JOINT_KP),
            forcerange=nums([-lim, lim]),
            ctrlrange=nums(j.limits),
        )


def wrist_controls(position_m, rotation) -> dict[str, float]:
    """The exported MJCF's wrist targets that put the palm at ``position_m`` (3,) with
    ``rotation`` (3, 3), both in the model's world frame."""
    with warnings.catch_warnings():  # at gimbal lock the angles still give ``rotation``
        warnings.simplefilter("ignore", UserWarning)
        rx, ry, rz = Rotation.from_matrix(np.asarray(rotation, float)).as_euler("XYZ")
    return dict(zip(WRIST_JOINTS, [*map(float, position_m), float(rx), float(ry), float(rz)]))


def write_hand_files(
    urdf_dir: Path | None, mjcf_dir: Path | None, scale: float = 1.0
) -> list[Path]:
    """Write the URDF and/or MJCF files (atomically); returns their paths."""
    if not 0.5 <= scale <= 2.0:
        raise ValueError(f"hand scale {scale} is outside 0.5-2.0 (1.0 is the 0.18 m hand)")
    out = []
    for folder, name, text in ((urdf_dir, URDF_NAME, urdf), (mjcf_dir, MJCF_NAME, mjcf)):
        if folder is None:
            continue
        path = Path(folder) / name
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(path, text(scale).encode())
        out.append(path)
    return out
