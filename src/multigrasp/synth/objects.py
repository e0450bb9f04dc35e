"""Procedural objects: the families and grasp kinds, an object's grasp regions and
``SynthObject`` (parts, regions, look-alike places), and the regions' constructors.

Every object stands on the table (base at z = 0, axis = z, metres). Handles,
spouts and arch handles lie in the x-z plane: a side handle points to +x, a
spout to -x. ``builders`` makes the objects; ``catalogue`` names the types (builder +
ranges) and makes instances of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from multigrasp.synth.shapes import (
    Shape,
    union_mesh,
    union_sdf,
)

FAMILIES = ("cup_with_handle", "cup_without_handle", "teapot", "watering_can", "container")
GRASP_KINDS = ("rim", "side", "handle", "knob", "top_handle", "tab")
LOOKALIKE_KINDS = (
    "imaginary_handle",
    "handle_inside",
    "side_blocked",
    "air",
    "table",
    "neighbour",  # an afforded place of a neighbouring object (synth: neighbours)
    "blocked_by_neighbour",  # the object's own place, a neighbour too close to grasp it
)
# A rim wider than this is held at its edge, where the hand grips it from the
# camera's side (a hand spans no wider opening); every rim of the catalogue's first 22
# types is narrower (at most 60 mm), so their grasps are what they were.
WIDE_RIM_M = 0.065
# A body wider than this at mid height gets no side (power) wrap: a hand of 0.16-0.2 m
# does not close around it (the first 22 types stay at or below 60 mm).
SIDE_MAX_RADIUS_M = 0.062


@dataclass
class GraspRegion:
    """Where one grasp type takes hold of an object (object frame, metres).

    ``point`` is the nominal grasp centre (the label); a grasp may slide from it by
    ``slide`` metres along ``axis``. ``size`` is the local half-width of the part
    held (body radius for rim/side, tube radius for handles and knobs).
    """

    kind: str
    point: np.ndarray
    axis: np.ndarray
    slide: tuple[float, float]
    size: float
    outward: np.ndarray  # direction from which the hand comes (handle: +x, rim: +z)


@dataclass
class SynthObject:
    """A procedural object: its solid parts, grasp regions and parameters."""

    type_name: str
    family: str
    parts: list[Shape]
    regions: dict[str, GraspRegion]
    lookalikes: dict[str, list[np.ndarray]]  # view-independent look-alike points
    params: dict[str, float]
    height: float  # overall height (m)
    radius: float  # body radius at mid height (m)
    handle_side: bool = False  # has a side handle loop (for imaginary-handle logic)
    placed_as: str = ""  # the type whose searched grasp placements it takes ("": its own)
    _mesh: object = field(default=None, repr=False)

    @property
    def mesh(self):
        if self._mesh is None:
            self._mesh = union_mesh(self.parts)
        return self._mesh

    def sdf(self, p: np.ndarray) -> np.ndarray:
        return union_sdf(self.parts, p)

    @property
    def affords(self) -> tuple[str, ...]:
        return tuple(self.regions)

    def part_near(self, point: np.ndarray) -> Shape:
        """The part whose surface is nearest ``point`` (a handle's grip: its tube)."""
        p = np.asarray(point, dtype=np.float64)[None]
        return min(self.parts, key=lambda part: abs(float(part.sdf(p)[0])))

    def afforded_point(self, kind: str, toward: float) -> np.ndarray:
        """The grasp centre of ``kind`` seen from azimuth ``toward`` (rad, object frame):
        the region's point, except on a wide rim, where it is the rim's edge that
        faces that azimuth (``WIDE_RIM_M``)."""
        region = self.regions[kind]
        if kind == "rim" and region.size > WIDE_RIM_M:
            return region.point + region.size * np.array([np.cos(toward), np.sin(toward), 0.0])
        return region.point


@dataclass
class Body:
    """What a builder makes: the parts and places of one object instance."""

    params: dict[str, float]  # the drawn parameters (m, rad)
    parts: list[Shape]  # solids whose union is the object
    regions: dict[str, GraspRegion]  # afforded grasp kinds
    lookalikes: dict[str, list[np.ndarray]]  # look-alike kind -> points (object frame)
    height: float  # overall height of the body (m)
    radius: float  # body radius at mid height (m)


Z = np.array([0.0, 0.0, 1.0])
X = np.array([1.0, 0.0, 0.0])
Y = np.array([0.0, 1.0, 0.0])


def rim_region(top: float, r_top: float) -> GraspRegion:
    return GraspRegion("rim", np.array([0.0, 0.0, top]), X, (0.0, 0.0), r_top, Z)


SIDE_MIN_Z = 0.055  # a side wrap's centre must be this high for the hand to clear the table


def side_region(height: float, radius: float) -> GraspRegion:
    """Wrap of the body at 45 % of its height (at least SIDE_MIN_Z), +-10 % of it."""
    mid = float(np.clip(0.45 * height, SIDE_MIN_Z, 0.75 * height))
    return GraspRegion(
        "side", np.array([0.0, 0.0, mid]), Z, (-0.1 * height, 0.1 * height), radius, X
    )


def handle_region(grip: np.ndarray, loop_h: float, tube_r: float) -> GraspRegion:
    return GraspRegion("handle", grip, Z, (-0.2 * loop_h, 0.2 * loop_h), tube_r, X)


def knob_region(top: np.ndarray, r: float) -> GraspRegion:
    return GraspRegion("knob", top, Z, (0.0, 0.0), r, Z)


def top_handle_region(apex: np.ndarray, half_span: float, tube_r: float) -> GraspRegion:
    return GraspRegion("top_handle", apex, X, (-0.25 * half_span, 0.25 * half_span), tube_r, Z)


# --------------------------------------------------------------- families
