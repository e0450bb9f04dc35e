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

import hashlib
import itertools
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
from multigrasp.synth.shapes import OpenBox, Revolved, Slab, Tube

SECTORS = 16  # azimuth sectors of a solid of revolution
# collision bits: the hand touches the table and the object's parts, the object's
# footprint touches the table, nothing touches itself
TABLE_BIT, HAND_BIT, FOOT_BIT, OBJECT_BIT = 1, 2, 4, 8
TIMESTEP = 0.004  # s: the joints' armature keeps the hand's loop ~10x slower than this
OVERLAP_M = 0.004  # pieces overlap by this (more than a squeezed finger sinks in)
# slabs of a profile are merged while their faces stay this near the profile: a straight
# wall is one slab, not one per vertex height of its outer and inner lines (a palm on
# such a wall touched 30 pieces, and the contacts cost most of the step)
SLAB_TOL_M = 0.0005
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


def _line_r(edge: np.ndarray, z: float) -> float:
    """r at height z on the line through a profile edge ((r, z), (r, z))."""
    (r0, z0), (r1, z1) = edge
    return float(r0 + (z - z0) * (r1 - r0) / (z1 - z0))


def _crossing(edges: np.ndarray, z: float) -> list[np.ndarray]:
    """The non-horizontal edges that cross height z, ordered by r there."""
    out = [e for e in edges if min(e[0, 1], e[1, 1]) < z < max(e[0, 1], e[1, 1])]
    return sorted(out, key=lambda e: _line_r(e, z))


def _intervals(edges: np.ndarray, z: float) -> list[tuple[float, float]]:
    """The solid's r-intervals at height z (the axis closes an odd crossing)."""
    rs = [_line_r(e, z) for e in _crossing(edges, z)]
    if len(rs) % 2:
        rs = [0.0, *rs]
    return list(zip(rs[0::2], rs[1::2]))


def _inside(intervals, a: float, b: float, tol: float = 5e-4) -> bool:
    return any(lo - tol <= a and b <= hi + tol for lo, hi in intervals)


def _slabs(profile: np.ndarray, tol: float):
    """The profile's non-horizontal edges, and the profile cut at its vertices' heights
    into slabs, consecutive slabs merged while every r-interval stays within ``tol`` of
    a straight line between the merged slab's ends (the pieces' faces are those lines):
    a list of (z0, z1, below, above), ``below`` the (inner, outer) edges of the first
    slab (inner None: the axis), ``above`` those of the last (the intervals between
    are their lines' interpolation)."""
    zs = np.unique(np.round(profile[:, 1], 7))
    edges = np.stack([profile, np.roll(profile, -1, axis=0)], 1)
    edges = edges[np.abs(edges[:, 0, 1] - edges[:, 1, 1]) > 1e-9]
    slabs = []
    for z0, z1 in itertools.pairwise(zs):
        cross = _crossing(edges, 0.5 * (z0 + z1))
        pairs = list(zip(cross[0::2], cross[1::2]))
        if len(cross) % 2:
            pairs = [(None, cross[0]), *zip(cross[1::2], cross[2::2])]
        slabs.append((z0, z1, pairs))

    def ends(pairs, z):
        return np.array([(_r(inner, z), _line_r(outer, z)) for inner, outer in pairs])

    def straight(j, k):  # slabs j..k as one: every interval near the line between ends
        if any(len(slabs[m][2]) != len(slabs[j][2]) for m in range(j, k + 1)):
            return False
        za, zb = slabs[j][0], slabs[k][1]
        a, b = ends(slabs[j][2], za), ends(slabs[k][2], zb)
        for z, _, pairs in slabs[j + 1 : k + 1]:
            line = a + (z - za) / (zb - za) * (b - a)
            if np.abs(ends(pairs, z) - line).max() > tol:
                return False
        return True

    merged, j = [], 0
    while j < len(slabs):
        k = j
        while k + 1 < len(slabs) and straight(j, k + 1):
            k += 1
        merged.append((slabs[j][0], slabs[k][1], slabs[j][2], slabs[k][2]))
        j = k + 1
    return edges, merged


def _r(inner, z: float) -> float:
    return 0.0 if inner is None else max(_line_r(inner, z), 0.0)


def _revolved_pieces(
    profile: np.ndarray, sectors: int, overlap: float = OVERLAP_M, tol: float = SLAB_TOL_M
):
    """Convex pieces (corner points, (k, 3)) of a solid of revolution: the profile cut
    into slabs (``_slabs``), each slab's r-intervals swept over a sector.

    Neighbouring pieces overlap by ``overlap`` where the solid continues (never out of
    it): a finger pressing into the wall near a seam would otherwise find the seam's
    internal face nearer than the wall's and be pushed along it."""
    pieces = []
    edges, slabs = _slabs(profile, tol)
    zmin, zmax = slabs[0][0], slabs[-1][1]
    for z0, z1, below, above in slabs:
        for (in0, out0), (in1, out1) in zip(below, above):

            def interval(z, in0=in0, out0=out0, in1=in1, out1=out1, z0=z0, z1=z1):
                if z <= z0 or z >= z1:  # beyond the slab: its end edges' lines
                    inner, outer = (in0, out0) if z <= z0 else (in1, out1)
                    return _r(inner, z), _line_r(outer, z)
                f = (z - z0) / (z1 - z0)
                a = (1 - f) * _r(in0, z0) + f * _r(in1, z1)
                return a, (1 - f) * _line_r(out0, z0) + f * _line_r(out1, z1)

            lo, hi = z0 - overlap, z1 + overlap
            if lo < zmin or not _inside(_intervals(edges, lo), *interval(lo)):
                lo = z0
            if hi > zmax or not _inside(_intervals(edges, hi), *interval(hi)):
                hi = z1
            (a0, b0), (a1, b1) = interval(lo), interval(hi)
            pad = overlap / max(b0, b1, 0.01)  # radians, each side
            ang = np.linspace(0.0, 2 * np.pi, sectors + 1)
            for t0, t1 in zip(ang[:-1] - pad, ang[1:] + pad):
                # the outer arc sampled (a convex hull follows it); the inner corners
                # pushed out so that their chord only touches the inner surface
                grow = 1.0 / np.cos(0.5 * (t1 - t0))
                pts = [
                    (r * np.cos(t), r * np.sin(t), z)
                    for t in np.linspace(t0, t1, 4)
                    for r, z in ((b0, lo), (b1, hi))
                ] + [
                    (r * grow * np.cos(t), r * grow * np.sin(t), z)
                    for t in (t0, t1)
                    for r, z in ((a0, lo), (a1, hi))
                ]
                pieces.append(np.unique(np.round(np.array(pts), 9), axis=0))
    return pieces


def msh(points: np.ndarray) -> tuple[str, bytes]:
    """A convex piece as MuJoCo's binary mesh file (vertices only; MuJoCo takes their
    hull): its name, from its content, and its bytes. Meshes given as files are kept
    in MuJoCo's asset cache, so the next scene of the same object compiles ~3x faster
    (inline vertices are processed again every time)."""
    pts = np.ascontiguousarray(points, np.float32)
    data = np.array([len(pts), 0, 0, 0], np.int32).tobytes() + pts.tobytes()
    return hashlib.sha1(data).hexdigest() + ".msh", data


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
            for k, pts in enumerate(_revolved_pieces(part.profile, sectors)):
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


def foot(obj, height: float = 0.002) -> np.ndarray:
    """Corner points of the object's footprint: its mesh below ``height``, as a slab.
    The object stands on the table by this one convex geom; its parts touch only the
    hand (hundreds of pieces resting on the table would cost most of the step)."""
    v = obj.mesh.vertices
    base = v[v[:, 2] < height][:, :2]
    if len(base) < 3:
        base = v[v[:, 2] < v[:, 2].min() + height][:, :2]
    return np.vstack([np.c_[base, np.zeros(len(base))], np.c_[base, np.full(len(base), height)]])


def cavity(profile: np.ndarray, wall: float) -> np.ndarray | None:
    """The hollow inside a solid of revolution drawn closed, with a ``wall`` thick shell:
    its (r, z) section eroded by the wall (mirrored about the axis first, which is no
    surface), as a profile from axis to axis; None where nothing is left."""
    from shapely.geometry import Polygon, box

    half = np.array(profile, dtype=np.float64)
    half[[0, -1], 0] = 0.0  # the profile runs from the axis to the axis
    full = Polygon(np.vstack([half, half[::-1] * [-1.0, 1.0]])).buffer(0)
    inner = full.buffer(-wall, join_style="mitre").intersection(box(0.0, -1.0, 1.0, 1.0))
    polys = getattr(inner, "geoms", [inner])
    inner = max(polys, key=lambda g: g.area, default=None)
    if inner is None or inner.is_empty or inner.area < wall**2:
        return None
    return _axis_profile(inner)


def _axis_profile(section) -> np.ndarray | None:
    """A shapely polygon that rests on the axis (r = 0) as a profile from the axis to
    the axis: its ring started after the edge that runs along the axis (None if no
    edge does)."""
    ring = np.asarray(section.exterior.coords)[:-1]
    on_axis = np.abs(ring[:, 0]) < 1e-9
    k = next((i for i in range(len(ring)) if on_axis[i] and on_axis[i - 1]), None)
    return None if k is None else np.roll(ring, -k, axis=0)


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
    geoms = object_geoms(obj)
    foot_file, foot_data = geoms.foot
    assets = {foot_file: foot_data}
    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "mesh", name="foot", file=foot_file)
    for mesh, file, data in geoms.meshes:
        ET.SubElement(asset, "mesh", name=mesh, file=file)
        assets[file] = data
    world = ET.SubElement(root, "worldbody")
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
    ET.indent(root)
    return ET.tostring(root, encoding="unicode"), assets
