"""The catalogue: varied types span their families and never draw a fixed type."""

import numpy as np
import pytest

from multigrasp.synth.catalogue import (
    DEFAULT_VAL_TYPES,
    TYPES,
    VARIED_MARGIN,
    fixed_neighbours,
    make_object,
    type_ranges,
)
from multigrasp.synth.config import SynthConfig, type_cycle

VARIED = [n for n, t in TYPES.items() if t.varied]


def _point(obj) -> dict[str, float]:
    """A built object's parameters in its builder's range names, read back from the
    object (not from the draw), so the check below is independent of the sampler."""
    p = obj.params
    builder = TYPES[obj.type_name].builder
    if builder in ("mug", "cup"):
        q = {"r": p["r_top"], "h": p["height"], "taper": 1.0 - p["r_bot"] / p["r_top"]}
        q["bottom" if builder == "cup" else "bulge"] = p["bottom" if builder == "cup" else "bulge"]
        if builder == "mug":
            q.update(reach=p["reach"], hr=p["handle_r"], hz=p["handle_z"])
            if p["loop_h"] < 0.7 * p["height"] - 1e-9:  # not clamped by the height
                q["loop"] = p["loop_h"]
        return q
    if builder == "teapot":
        return {"h": p["height"], "r_max": p["r_max"]}
    return {"half_x": p["half_x"], "half_y": p["half_y"], "h": p["height"]}


def test_every_family_with_a_held_out_type_has_a_varied_type():
    families = {TYPES[t].family for t in VARIED}
    assert {TYPES[t].family for t in DEFAULT_VAL_TYPES} <= families


@pytest.mark.parametrize("name", VARIED)
def test_varied_draws_lie_outside_every_fixed_type(name):
    spec = TYPES[name]
    span = type_ranges(spec)
    for seed in range(150):
        obj = make_object(name, np.random.default_rng(seed))
        q = _point(obj)
        for fixed, box in fixed_neighbours(spec).items():
            within = [
                box[k][0] - 0.999 * VARIED_MARGIN * (span[k][1] - span[k][0])
                <= v
                <= box[k][1] + 0.999 * VARIED_MARGIN * (span[k][1] - span[k][0])
                for k, v in q.items()
            ]
            assert not all(within), (name, seed, fixed, q)


@pytest.mark.parametrize("held_out", DEFAULT_VAL_TYPES)
def test_held_out_types_lie_inside_a_varied_span(held_out):
    # the held-out type's ranges sit within the span of the varied type of its builder
    spec = TYPES[held_out]
    varied = [TYPES[v] for v in VARIED if TYPES[v].builder == spec.builder]
    assert varied, held_out
    box = fixed_neighbours(varied[0])[held_out]
    for k, (lo, hi) in varied[0].args.items():
        assert lo <= box[k][0] and box[k][1] < hi, (held_out, k, box[k], (lo, hi))


def test_varied_types_draw_both_sides_of_a_held_out_type():
    # the tapered mug (taper 0.15-0.3) is held out; varied mugs taper less and more
    tapers = [
        _point(make_object("varied_mug", np.random.default_rng(s)))["taper"] for s in range(200)
    ]
    assert min(tapers) < 0.1 and max(tapers) > 0.35


def test_varied_types_take_their_weight_in_the_family_cycle():
    cycle = type_cycle(SynthConfig(objects=10))
    for name in VARIED:
        assert cycle.count(name) == TYPES[name].weight * cycle.count("cylinder_mug")
