"""The MuJoCo scene of one grasp: the table, the object built from its own parts, and
the synthesis hand with position actuators on its 20 joints, its palm welded to a mocap
body that the protocol moves.

Object parts become MuJoCo geoms with the same geometry: a solid of revolution is cut
into convex pieces (horizontal slabs of its (r, z) profile, each swept over one of
``SECTORS`` azimuth sectors: the convex hull of the piece's corners), a tube is a chain
of capsules, an open box is five boxes, a tab one box. The mass comes from the parts' volumes and a
density per family; a part drawn closed that stands for a hollow body
(``Revolved.shell``) counts only its wall.
"""

from __future__ import annotations

import weakref
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from multigrasp.hand.description import (
    JOINT_ARMATURE,
    JOINT_DAMPING,
    joint_actuators,
    mjcf_body,
    nums,
)
from multigrasp.physics.pieces import cavity, foot, msh, revolved_pieces
from multigrasp.synth.shapes import OpenBox, Revolved, Slab, Tube

SECTORS = 16  # azimuth sectors of a solid of revolution
# collision bits: the hand touches the table and the object's parts, the object's
# footprint touches the table, nothing touches itself
TABLE_BIT, HAND_BIT, FOOT_BIT, OBJECT_BIT = 1, 2, 4, 8
TIMESTEP = 0.004  # s: the joints' armature keeps the hand's loop ~10x slower than this
# Densities (kg/m^3): ceramic and glass tableware ~2,300-2,500 (stoneware, soda-lime
# glass), polypropylene / HDPE ~900-960 (typical handbook values, e.g. the CRC Handbook
# of Chemistry and Physics); watering cans and containers here are plastic.
DENSITY = {
    "cup_with_handle": 2300.0,
    "cup_without_handle": 2300.0,
    "teapot": 2300.0,
    "watering_can": 950.0,
    "container": 950.0,
}
TYPE_DENSITY = {"tab_bowl": 2300.0}  # a lug soup bowl is stoneware, unlike the containers
# Sliding friction of dry skin on smooth hard surfaces lies between about 0.5 and 1
# (Derler and Gerhardt 2012, "Tribology of skin", Tribology Letters 45:1-27): 0.6, on
# the low side; object on a wooden or laminate table: 0.5.
SKIN_FRICTION = 0.6
TABLE_FRICTION = 0.5
TORSION_FRICTION = 0.005  # m: a finger pad's contact patch resists twisting a little


@dataclass
class ObjectGeoms:
    """An object as MJCF mesh assets (name, file, the file's bytes), geoms (XML
    attributes), its mass properties at its family's density and its footprint's mesh
    file."""

    meshes: list[tuple[str, str, bytes]]
    geoms: list[dict]
    mass: tuple
    foot: tuple[str, bytes]


_GEOMS: dict[tuple[int, int], tuple[weakref.ref, ObjectGeoms]] = {}  # the last few objects


def object_geoms(obj, sectors: int = SECTORS) -> ObjectGeoms:
    """Every part of ``obj`` (a ``SynthObject``) as MuJoCo geom attributes; kept for the
    last few objects (synthesis checks every grasp of an object in turn, and the pieces
    cost more than the rest of the scene)."""
    key = (id(obj), sectors)
    hit = _GEOMS.get(key)
    if hit is not None and hit[0]() is obj:
        return hit[1]
    meshes, parts = _part_geoms(obj.parts, sectors)
    geoms = ObjectGeoms(meshes, parts, mass_properties(obj), msh(foot(obj)))
    if len(_GEOMS) >= 4:
        _GEOMS.pop(next(iter(_GEOMS)))
    _GEOMS[key] = (weakref.ref(obj), geoms)
    return geoms


def _part_geoms(parts, sectors: int) -> tuple[list, list[dict]]:
    meshes, geoms = [], []
    for i, part in enumerate(parts):
        if isinstance(part, Revolved):
            for k, pts in enumerate(revolved_pieces(part.profile, sectors)):
                if len(pts) < 4:
                    continue
                name = f"part{i}_piece{k}"
                meshes.append((name, *msh(pts)))
                geoms.append({"type": "mesh", "mesh": name})
        elif isinstance(part, Tube):
            for a, b, r in zip(
                part.path[:-1], part.path[1:], 0.5 * (part.radius[:-1] + part.radius[1:])
            ):
                geoms.append(
                    {
                        "type": "capsule",
                        "fromto": nums(np.concatenate([a, b])),
                        "size": nums(r),
                    }
                )
        elif isinstance(part, OpenBox):
            hx, hy, h, w, bt = part.half_x, part.half_y, part.height, part.wall, part.bottom
            boxes = [
                ((0, 0, bt / 2), (hx, hy, bt / 2)),
                ((hx - w / 2, 0, h / 2), (w / 2, hy, h / 2)),
                ((-hx + w / 2, 0, h / 2), (w / 2, hy, h / 2)),
                ((0, hy - w / 2, h / 2), (hx, w / 2, h / 2)),
                ((0, -hy + w / 2, h / 2), (hx, w / 2, h / 2)),
            ]
            for c, half in boxes:
                geoms.append({"type": "box", "pos": nums(c), "size": nums(half)})
        elif isinstance(part, Slab):
            geoms.append({"type": "box", "pos": nums(part.centre), "size": nums(part.half)})
        else:
            raise TypeError(f"no MuJoCo geometry for a {type(part).__name__}")
    return meshes, geoms


def _part_mass(part, rho: float):
    """(mass, centre of mass, inertia about it (3, 3)) of one part: its solid, less the
    cavity of a ``Revolved.shell``."""
    mesh = part.mesh()
    m, c, inertia = abs(mesh.volume) * rho, mesh.center_mass, mesh.moment_inertia * rho
    hollow = isinstance(part, Revolved) and part.shell > 0
    inside = cavity(part.profile, part.shell) if hollow else None
    if inside is None:
        return m, c, inertia
    hole = Revolved(inside, sections=part.sections).mesh()
    mh, ch = abs(hole.volume) * rho, hole.center_mass
    mass = m - mh
    com = (m * c - mh * ch) / mass
    return mass, com, _shift(inertia, m, c - com) - _shift(hole.moment_inertia * rho, mh, ch - com)


def _shift(inertia: np.ndarray, mass: float, d: np.ndarray) -> np.ndarray:
    """An inertia about a body's centre of mass moved to a point ``-d`` from it."""
    return inertia + mass * (d @ d * np.eye(3) - np.outer(d, d))


def mass_properties(obj, density_factor: float = 1.0):
    """Mass (kg), centre of mass and inertia (ixx iyy izz ixy ixz iyz) of the object's
    parts at its type's density where it has one (``TYPE_DENSITY``), else its family's
    (the overlapping geoms would count twice; the parts overlap only where joined), a
    hollow body's counting only its wall."""
    rho = TYPE_DENSITY.get(obj.type_name, DENSITY.get(obj.family, 1000.0)) * density_factor
    parts = [_part_mass(p, rho) for p in obj.parts]
    mass = sum(m for m, _, _ in parts)
    com = sum(m * c for m, c, _ in parts) / mass
    inertia = sum(_shift(i, m, c - com) for m, c, i in parts)
    return mass, com, inertia[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]


def scene_model(obj, scale: float, friction: float = SKIN_FRICTION, density_factor: float = 1.0):
    """The compiled ``mujoco.MjModel`` of ``scene_xml``."""
    import mujoco

    xml, assets = scene_xml(obj, scale, friction, density_factor)
    return mujoco.MjModel.from_xml_string(xml, assets)


def _table_and_object(asset, world, obj, density_factor: float) -> dict[str, bytes]:
    """The table plane and the object (free body ``object``: its geoms, its inertia, its
    foot) into ``world``, its meshes into ``asset``; -> the mesh files."""
    geoms = object_geoms(obj)
    foot_file, foot_data = geoms.foot
    assets = {foot_file: foot_data}
    ET.SubElement(asset, "mesh", name="foot", file=foot_file)
    for mesh, file, data in geoms.meshes:
        ET.SubElement(asset, "mesh", name=mesh, file=file)
        assets[file] = data
    ET.SubElement(
        world,
        "geom",
        name="table",
        type="plane",
        size="1 1 0.01",
        contype=str(TABLE_BIT),
        conaffinity=str(HAND_BIT | FOOT_BIT),
        friction=f"{TABLE_FRICTION} {TORSION_FRICTION} 0.0001",
    )
    body = ET.SubElement(world, "body", name="object")
    ET.SubElement(body, "freejoint", name="object")
    mass, com, inertia = geoms.mass
    ET.SubElement(
        body,
        "inertial",
        pos=nums(com),
        mass=nums(mass * density_factor),
        fullinertia=nums(inertia * density_factor),
    )
    for g in geoms.geoms:
        ET.SubElement(body, "geom", g)
    ET.SubElement(
        body,
        "geom",
        name="foot",
        type="mesh",
        mesh="foot",
        contype=str(FOOT_BIT),
        conaffinity=str(TABLE_BIT),
    )
    return assets


def _hand(root, world, scale: float) -> None:
    """The hand into ``world`` and its actuators into ``root``."""
    # the palm is a free body welded to the mocap body ``target``, which the protocol
    # moves: a mocap body itself has no velocity, so its contacts could not carry the
    # object by friction. Gravity is compensated on the hand (a robot arm holds it).
    ET.SubElement(world, "body", name="target", mocap="true")
    palm = mjcf_body(world, scale)
    ET.SubElement(palm, "freejoint", name="palm")
    for b in palm.iter("body"):
        b.set("gravcomp", "1")
    eq = ET.SubElement(root, "equality")
    ET.SubElement(eq, "weld", body1="target", body2="palm", solref=nums([2 * TIMESTEP, 1]))
    for g in palm.iter("geom"):  # the hand touches the object and table, not itself
        g.set("contype", str(HAND_BIT))
        g.set("conaffinity", str(TABLE_BIT | OBJECT_BIT))
    joint_actuators(ET.SubElement(root, "actuator"), scale)
    for j in root.iter("joint"):
        if j.get("type") == "hinge":
            j.set("damping", nums(JOINT_DAMPING))
            j.set("armature", nums(JOINT_ARMATURE))


def scene_xml(
    obj, scale: float, friction: float = SKIN_FRICTION, density_factor: float = 1.0
) -> tuple[str, dict[str, bytes]]:
    """The MJCF of table + object (free body ``object``) + hand (palm welded to the
    mocap body ``target``), gravity along -z, and its mesh files."""
    root = ET.Element("mujoco", model="multigrasp_grasp")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true")
    ET.SubElement(
        root,
        "option",
        timestep=nums(TIMESTEP),
        integrator="implicitfast",
        cone="elliptic",
        impratio="10",
        gravity="0 0 -9.81",
        noslip_iterations="4",
        jacobian="sparse",  # the same outcomes, and ~25 % faster than dense at 32 dofs
    )
    default = ET.SubElement(root, "default")
    ET.SubElement(
        default,
        "geom",
        condim="4",
        friction=f"{friction} {TORSION_FRICTION} 0.0001",
        contype=str(OBJECT_BIT),
        conaffinity=str(HAND_BIT),
    )
    asset = ET.SubElement(root, "asset")
    world = ET.SubElement(root, "worldbody")
    assets = _table_and_object(asset, world, obj, density_factor)
    _hand(root, world, scale)
    ET.indent(root)
    return ET.tostring(root, encoding="unicode"), assets
