"""The object types: each a family, a builder of ``builders`` and the parameter ranges
it is drawn from (metres). 25 fixed types (the paper used 19), the paper's split of
held-out validation types (4, one per family that has enough), and 4 varied types.

A varied type spans its family's shapes with continuous parameters (tapered and
flared bodies, squat and tall, thick and thin handles placed high and low) and never
draws inside a fixed type: every draw lies outside each fixed type's ranges of the
same builder, widened by ``VARIED_MARGIN`` of the varied span. So a held-out type
lies inside the hull of the training shapes without being among them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from multigrasp.errors import MultigraspError
from multigrasp.synth.builders import BUILDERS, default_ranges
from multigrasp.synth.objects import SIDE_MAX_RADIUS_M, SynthObject

VARIED_MARGIN = 0.1  # a varied draw stays this share of its span outside fixed types
VARIED_TRIES = 1000
FINGER_M = 0.008  # the room a finger needs through a handle loop (a finger's radius)


@dataclass(frozen=True)
class TypeSpec:
    """One named object type: its family, its builder and the builder's arguments."""

    name: str
    family: str
    builder: str  # a key of builders.BUILDERS
    args: dict = field(default_factory=dict)  # ranges (lo, hi) and switches for it
    varied: bool = False  # a continuous family: draws outside every fixed type
    weight: int = 1  # turns it takes in its family's cycle (synth.config.type_cycle)
    placed_as: str = ""  # a training type whose searched grasp placements it takes


TYPES: dict[str, TypeSpec] = {
    t.name: t
    for t in (
        # cups with a handle
        TypeSpec("cylinder_mug", "cup_with_handle", "mug"),
        TypeSpec("tapered_mug", "cup_with_handle", "mug", {"taper": (0.15, 0.3)}),
        TypeSpec(
            "small_loop_mug",
            "cup_with_handle",
            "mug",
            {"loop": (0.03, 0.04), "reach": (0.025, 0.03), "hr": (0.004, 0.005)},
        ),
        TypeSpec(
            "large_loop_mug",
            "cup_with_handle",
            "mug",
            {"r": (0.04, 0.05), "h": (0.09, 0.12), "loop": (0.06, 0.08), "reach": (0.034, 0.045)},
        ),
        TypeSpec(
            "espresso_cup",
            "cup_with_handle",
            "mug",
            {
                "r": (0.026, 0.032),
                "h": (0.05, 0.065),
                "loop": (0.033, 0.038),
                "reach": (0.026, 0.03),
                "hr": (0.004, 0.005),
            },
        ),
        TypeSpec("barrel_mug", "cup_with_handle", "mug", {"bulge": (0.004, 0.008)}),
        TypeSpec(
            "pitcher",
            "cup_with_handle",
            "mug",
            {
                "r": (0.045, 0.058),
                "h": (0.12, 0.14),
                "taper": (-0.15, 0.0),
                "loop": (0.07, 0.09),
                "reach": (0.035, 0.045),
                "spout": True,
            },
        ),
        # cups without a handle
        TypeSpec("straight_cup", "cup_without_handle", "cup"),
        TypeSpec(
            "tapered_cup", "cup_without_handle", "cup", {"r": (0.035, 0.045), "taper": (0.2, 0.35)}
        ),
        TypeSpec(
            "tumbler", "cup_without_handle", "cup", {"h": (0.08, 0.11), "bottom": (0.01, 0.02)}
        ),
        TypeSpec(
            "tall_glass", "cup_without_handle", "cup", {"r": (0.025, 0.032), "h": (0.11, 0.14)}
        ),
        TypeSpec("wide_cup", "cup_without_handle", "cup", {"r": (0.045, 0.055), "h": (0.05, 0.07)}),
        # teapots
        TypeSpec("round_teapot", "teapot", "teapot"),
        TypeSpec("squat_teapot", "teapot", "teapot", {"h": (0.065, 0.08), "r_max": (0.052, 0.06)}),
        TypeSpec("kettle", "teapot", "teapot", {"top_handle": True}),
        # watering cans
        TypeSpec("back_handle_can", "watering_can", "watering_can"),
        TypeSpec("top_handle_can", "watering_can", "watering_can", {"top_handle": True}),
        TypeSpec("round_can", "watering_can", "watering_can", {"round_body": True}),
        # containers
        TypeSpec("round_container", "container", "cup", {"r": (0.05, 0.06), "h": (0.05, 0.08)}),
        TypeSpec("rect_container", "container", "rect_container"),
        TypeSpec(
            "bowl",
            "container",
            "cup",
            {"r": (0.05, 0.06), "h": (0.045, 0.07), "taper": (0.35, 0.5)},
        ),
        TypeSpec("bucket", "container", "bucket"),
        # Larger than the types above (added after them, so older datasets keep their
        # type indices): a 17 cm cereal bowl and a 28 cm pitcher are common (the scans
        # of Google Scanned Objects measure 0.170 x 0.166 x 0.071 m and 0.239 x 0.169 x
        # 0.278 m), serving bowls reach 25 cm. Wide rims are held at their edge.
        TypeSpec(
            "serving_bowl",
            "container",
            "cup",
            {"r": (0.07, 0.125), "h": (0.05, 0.1), "taper": (0.3, 0.5)},
        ),
        TypeSpec(
            "large_pitcher",
            "cup_with_handle",
            "mug",
            {
                "r": (0.055, 0.085),
                "h": (0.17, 0.28),
                "taper": (-0.2, 0.0),
                "loop": (0.09, 0.13),
                "reach": (0.038, 0.05),
                "hr": (0.006, 0.009),
                "spout": True,
            },
        ),
        # A bowl with a flat tab handle (a lug soup bowl, a porringer): 11-14 cm across,
        # the tab 3-4.5 cm beyond the rim, 3.4-5 cm wide and 5-8 mm thick.
        TypeSpec("tab_bowl", "container", "tab_bowl"),
        # The varied types: the families' continuous spans (the named types above lie
        # inside them and are never drawn by them).
        TypeSpec(
            "varied_mug",
            "cup_with_handle",
            "mug",
            {
                "r": (0.026, 0.06),
                "h": (0.05, 0.15),
                "taper": (-0.15, 0.4),
                "loop": (0.036, 0.08),
                "reach": (0.025, 0.045),
                "hr": (0.004, 0.007),
                "bulge": (0.0, 0.008),
                "hz": (0.4, 0.65),
            },
            varied=True,
            weight=3,
            placed_as="cylinder_mug",
        ),
        TypeSpec(
            "varied_cup",
            "cup_without_handle",
            "cup",
            {
                "r": (0.025, 0.06),
                "h": (0.045, 0.15),
                "taper": (-0.1, 0.45),
                "bottom": (0.004, 0.025),
            },
            varied=True,
            weight=3,
            placed_as="straight_cup",
        ),
        TypeSpec(
            "varied_teapot",
            "teapot",
            "teapot",
            {"h": (0.055, 0.12), "r_max": (0.042, 0.066)},
            varied=True,
            weight=3,
            placed_as="round_teapot",
        ),
        TypeSpec(
            "varied_box",
            "container",
            "rect_container",
            {"half_x": (0.025, 0.09), "half_y": (0.025, SIDE_MAX_RADIUS_M), "h": (0.03, 0.14)},
            varied=True,
            weight=3,
            placed_as="round_container",
        ),
    )
}

# The named types, without the varied ones: the clutter benchmark's tables and the
# segmenter's training scenes draw from these.
FIXED_TYPES = tuple(n for n, t in TYPES.items() if not t.varied)

# The paper's split: 15 training and 4 validation types; one held out per family
# where the family has enough types.
DEFAULT_VAL_TYPES = ("tapered_mug", "tumbler", "squat_teapot", "rect_container")


def type_ranges(spec: TypeSpec) -> dict[str, tuple[float, float]]:
    return {**default_ranges(spec.builder), **_split(spec)[0]}


def _split(spec: TypeSpec) -> tuple[dict, dict]:
    """A type's args as (ranges, switches)."""
    ranges = {k: v for k, v in spec.args.items() if isinstance(v, tuple)}
    return ranges, {k: v for k, v in spec.args.items() if k not in ranges}


def fixed_neighbours(spec: TypeSpec) -> dict[str, dict[str, tuple[float, float]]]:
    """The ranges of the fixed types a varied type must stay out of: those of its
    builder with the same switches (a spout or a top handle makes another shape)."""
    return {
        t.name: type_ranges(t)
        for t in TYPES.values()
        if not t.varied and t.builder == spec.builder and _split(t)[1] == _split(spec)[1]
    }


def inside(point: dict[str, float], box: dict, span: dict, margin: float = VARIED_MARGIN) -> bool:
    """Whether a drawn point lies in a type's ranges widened by ``margin`` of the span."""
    for k, v in point.items():
        pad = margin * (span[k][1] - span[k][0])
        if not box[k][0] - pad <= v <= box[k][1] + pad:
            return False
    return True


def _varied_args(spec: TypeSpec, rng: np.random.Generator) -> dict:
    """A varied type's args for one object: a point of its span outside every fixed
    neighbour, as degenerate ranges, and its switches."""
    span, switches = type_ranges(spec), _split(spec)[1]
    boxes = fixed_neighbours(spec).values()
    for _ in range(VARIED_TRIES):
        point = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in span.items()}
        if not any(inside(point, b, span) for b in boxes):
            return {**{k: (v, v) for k, v in point.items()}, **switches}
    raise MultigraspError(f"{spec.name}: no draw outside its fixed types in {VARIED_TRIES} tries")


def make_object(type_name: str, rng: np.random.Generator) -> SynthObject:
    """Draw one instance of a named type (a varied type's draws are retried until its
    handle loop, if it has one, lets a finger through)."""
    if type_name not in TYPES:
        raise MultigraspError(f"unknown object type {type_name!r}; known: {', '.join(TYPES)}")
    spec = TYPES[type_name]
    for _ in range(VARIED_TRIES if spec.varied else 1):
        obj = _build(spec, _varied_args(spec, rng) if spec.varied else spec.args, rng)
        inside_loop = obj.lookalikes.get("handle_inside")
        if not spec.varied or not inside_loop or obj.sdf(inside_loop[0][None])[0] >= FINGER_M:
            return obj
    raise MultigraspError(f"{type_name}: no handle loop a finger fits in {VARIED_TRIES} draws")


def _build(spec: TypeSpec, args: dict, rng: np.random.Generator) -> SynthObject:
    body = BUILDERS[spec.builder](rng, **args)
    return SynthObject(
        type_name=spec.name,
        family=spec.family,
        parts=body.parts,
        regions=body.regions,
        lookalikes=body.lookalikes,
        params={k: float(v) for k, v in body.params.items()},
        height=float(body.height),
        radius=float(body.radius),
        handle_side="handle" in body.regions,
        placed_as=spec.placed_as,
    )
