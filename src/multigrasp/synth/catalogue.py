"""The object types: each a family, a builder of ``objects`` and the parameter ranges
it is drawn from (metres). 24 types (the paper used 19), and the paper's split of
15 training and 4 held-out validation types."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from multigrasp.errors import MultigraspError
from multigrasp.synth.objects import BUILDERS, SynthObject


@dataclass(frozen=True)
class TypeSpec:
    """One named object type: its family, its builder and the builder's arguments."""

    name: str
    family: str
    builder: str  # a key of objects.BUILDERS
    args: dict = field(default_factory=dict)  # ranges (lo, hi) and switches for it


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
        TypeSpec("squat_teapot", "teapot", "teapot", {"squat": True}),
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
    )
}

# The paper's split: 15 training and 4 validation types; one held out per family
# where the family has enough types.
DEFAULT_VAL_TYPES = ("tapered_mug", "tumbler", "squat_teapot", "rect_container")


def make_object(type_name: str, rng: np.random.Generator) -> SynthObject:
    """Draw one instance of a named type."""
    if type_name not in TYPES:
        raise MultigraspError(f"unknown object type {type_name!r}; known: {', '.join(TYPES)}")
    spec = TYPES[type_name]
    body = BUILDERS[spec.builder](rng, **spec.args)
    return SynthObject(
        type_name=type_name,
        family=spec.family,
        parts=body.parts,
        regions=body.regions,
        lookalikes=body.lookalikes,
        params={k: float(v) for k, v in body.params.items()},
        height=float(body.height),
        radius=float(body.radius),
        handle_side="handle" in body.regions,
    )
