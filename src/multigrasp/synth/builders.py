"""One builder per kind of object (``BUILDERS``): each draws an object's parameters from
the ranges it is given and returns its ``Body`` (parts, grasp regions, look-alikes)."""

from __future__ import annotations

import inspect

import numpy as np

from multigrasp.synth.objects import (
    SIDE_MAX_RADIUS_M,
    Body,
    GraspRegion,
    X,
    Y,
    handle_region,
    knob_region,
    rim_region,
    side_region,
    top_handle_region,
)
from multigrasp.synth.shapes import (
    OpenBox,
    Revolved,
    Shape,
    Slab,
    Tube,
    closed_profile,
    radius_at,
    vessel_profile,
)

# A teapot's body is drawn closed (the lid sits flush); its wall, for its mass: glazed
# stoneware and porcelain teapots are thrown 3-5 mm thick
TEAPOT_WALL_M = 0.004


def _side_handle(
    body: np.ndarray, z_centre: float, loop_h: float, reach: float, tube_r: float, square: float
) -> tuple[Tube, np.ndarray, np.ndarray]:
    """A D-shaped handle loop in the x-z plane at +x, ends sunk 3 mm into the wall.

    Returns the tube, the grip point (outermost bar point) and the loop's inside point.
    """
    th = np.linspace(np.pi / 2, -np.pi / 2, 11)
    c, s = np.cos(th), np.sin(th)
    ce = np.sign(c) * np.abs(c) ** square
    z = z_centre + 0.5 * loop_h * s
    r_wall = np.array([radius_at(body, zz) for zz in z])
    x = r_wall - 0.003 + (reach + 0.003) * ce
    path = np.stack([x, np.zeros_like(x), z], 1)
    grip = np.array([radius_at(body, z_centre) + reach, 0.0, z_centre])
    inside = np.array([radius_at(body, z_centre) + 0.5 * (reach - tube_r), 0.0, z_centre])
    return Tube(path, tube_r), grip, inside


def _arch_handle(half_span: float, z_attach: float, rise: float, tube_r: float):
    """An arch over the top in the x-z plane; returns the tube and its apex."""
    th = np.linspace(0.0, np.pi, 11)
    x = half_span * np.cos(th)
    z = z_attach + rise * np.sin(th)
    path = np.stack([x, np.zeros_like(x), z], 1)
    return Tube(path, tube_r), np.array([0.0, 0.0, z_attach + rise])


def _spout(body, z0: float, length: float, angle: float, r0: float, r1: float) -> Tube:
    """A tapered spout leaving the body at -x, rising at ``angle`` (rad)."""
    x0 = -radius_at(body, z0) + 0.006
    t = np.linspace(0.0, 1.0, 8)
    d = np.array([-np.cos(angle), 0.0, np.sin(angle)])
    path = np.array([x0, 0.0, z0]) + (length * t)[:, None] * d
    path[:, 2] += 0.15 * length * np.sin(np.pi * t) * np.cos(angle)  # slight S-curve
    return Tube(path, np.linspace(r0, r1, 8))


# ------------------------------------------------------------- grasp regions


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _vessel_body(p: dict, handle: bool, spout: bool = False) -> Body:
    """Cups, mugs, pitchers, containers: an open hollow vessel, maybe with a handle."""
    body = vessel_profile(p["r_bot"], p["r_top"], p["height"], p["wall"], p["bottom"], p["bulge"])
    parts: list[Shape] = [Revolved(body)]
    H = p["height"]
    r_mid = radius_at(body, 0.5 * H)
    regions = {"rim": rim_region(H, p["r_top"])}
    looks: dict[str, list[np.ndarray]] = {"air": [np.array([0.0, 0.0, H + 0.05])]}
    if handle:
        zc = p["handle_z"] * H
        tube, grip, inside = _side_handle(
            body, zc, p["loop_h"], p["reach"], p["handle_r"], p["square"]
        )
        parts.append(tube)
        regions["handle"] = handle_region(grip, p["loop_h"], p["handle_r"])
        looks["handle_inside"] = [inside]
        looks["side_blocked"] = [np.array([0.0, 0.0, 0.45 * H])]
    elif r_mid <= SIDE_MAX_RADIUS_M:
        regions["side"] = side_region(H, r_mid)
    if spout:
        z0 = 0.88 * H
        parts.append(_spout(body, z0, p["spout_len"], p["spout_angle"], 0.012, 0.008))
    return Body(p, parts, regions, looks, H, r_mid)


def _mug_params(
    rng,
    r=(0.034, 0.045),
    h=(0.075, 0.11),
    taper=(0.0, 0.0),
    loop=(0.04, 0.06),
    reach=(0.028, 0.036),
    hr=(0.0045, 0.0065),
    bulge=(0.0, 0.0),
    hz=(0.5, 0.6),
):
    r_top = _u(rng, *r)
    H = _u(rng, *h)
    return {
        "r_top": r_top,
        "r_bot": r_top * (1.0 - _u(rng, *taper)),
        "height": H,
        "wall": _u(rng, 0.002, 0.006),
        "bottom": _u(rng, 0.004, 0.015),
        "bulge": _u(rng, *bulge),
        "handle_z": _u(rng, *hz),
        "loop_h": min(_u(rng, *loop), 0.7 * H),
        "reach": _u(rng, *reach),
        "handle_r": _u(rng, *hr),
        "square": _u(rng, 0.5, 1.0),
    }


def _cup_params(rng, r=(0.03, 0.04), h=(0.07, 0.1), taper=(0.0, 0.0), bottom=(0.004, 0.012)):
    r_top = _u(rng, *r)
    return {
        "r_top": r_top,
        "r_bot": r_top * (1.0 - _u(rng, *taper)),
        "height": _u(rng, *h),
        "wall": _u(rng, 0.002, 0.006),
        "bottom": _u(rng, *bottom),
        "bulge": 0.0,
    }


def teapot(rng, h=(0.08, 0.11), r_max=(0.045, 0.056), top_handle: bool = False) -> Body:
    H = _u(rng, *h)
    r_max = _u(rng, *r_max)
    p = {
        "height": H,
        "r_max": r_max,
        "r_bot": r_max * _u(rng, 0.7, 0.85),
        "dome": _u(rng, 0.015, 0.03),
        "knob_r": _u(rng, 0.008, 0.013),
        "spout_len": _u(rng, 0.05, 0.08),
        "spout_angle": np.deg2rad(_u(rng, 30, 55)),
        "loop_h": _u(rng, 0.05, 0.07),
        "reach": _u(rng, 0.03, 0.045),
        "handle_r": _u(rng, 0.005, 0.008),
        "square": _u(rng, 0.5, 0.9),
    }
    body = closed_profile(p["r_bot"], r_max, H, p["dome"])
    top = H + p["dome"]
    kr = p["knob_r"]
    knob = Revolved(
        np.array(
            [
                [0, top - 0.004],
                [0.5 * kr, top - 0.004],
                [0.5 * kr, top + 0.004],
                [kr, top + 0.006],
                [kr, top + 0.006 + kr],
                [0.0, top + 0.008 + 1.4 * kr],
            ]
        )
    )
    knob_top = np.array([0.0, 0.0, top + 0.006 + 0.5 * kr])
    parts: list[Shape] = [Revolved(body, shell=TEAPOT_WALL_M), knob]
    parts.append(_spout(body, 0.4 * H, p["spout_len"], p["spout_angle"], 0.011, 0.006))
    regions = {"knob": knob_region(knob_top, kr)}
    looks = {"air": [np.array([0.0, 0.0, top + 0.06])]}
    if top_handle:
        half = 0.6 * r_max
        tube, apex = _arch_handle(half, H + 0.5 * p["dome"], _u(rng, 0.05, 0.07), p["handle_r"])
        parts.append(tube)
        regions["top_handle"] = top_handle_region(apex, half, p["handle_r"])
    else:
        tube, grip, inside = _side_handle(
            body, 0.55 * H, p["loop_h"], p["reach"], p["handle_r"], p["square"]
        )
        parts.append(tube)
        regions["handle"] = handle_region(grip, p["loop_h"], p["handle_r"])
        looks["handle_inside"] = [inside]
    return Body(p, parts, regions, looks, H, radius_at(body, 0.5 * H))


def watering_can(rng, top_handle: bool = False, round_body: bool = False) -> Body:
    H = _u(rng, 0.1, 0.14)
    r = _u(rng, 0.042, 0.05) if round_body else _u(rng, 0.045, 0.06)
    p = {
        "height": H,
        "r": r,
        "opening": _u(rng, 0.018, 0.028),
        "wall": _u(rng, 0.002, 0.004),
        "spout_len": _u(rng, 0.12, 0.19),
        "spout_angle": np.deg2rad(_u(rng, 35, 55)),
        "loop_h": _u(rng, 0.06, 0.09),
        "reach": _u(rng, 0.03, 0.045),
        "handle_r": _u(rng, 0.005, 0.008),
        "square": _u(rng, 0.5, 0.9),
        "bulge": _u(rng, 0.006, 0.012) if round_body else 0.0,
    }
    n = 10
    z = np.linspace(0.0, 0.85 * H, n)
    rr = r + p["bulge"] * np.sin(np.pi * z / (0.85 * H))
    op, w = p["opening"], p["wall"]
    body = np.vstack(
        [
            [0.0, 0.0],
            np.stack([rr, z], 1),
            [op + 0.01, H],
            [op, H],
            [op - w, H],
            [op - w, 0.6 * H],
            [0.0, 0.6 * H],
        ]
    )
    parts: list[Shape] = [Revolved(body, shell=w)]
    parts.append(_spout(body, 0.2 * H, p["spout_len"], p["spout_angle"], 0.011, 0.006))
    regions = {"rim": rim_region(H, op)}
    looks = {"air": [np.array([0.0, 0.0, H + 0.05])]}
    if top_handle:
        half = 0.7 * r
        tube, apex = _arch_handle(half, 0.85 * H, _u(rng, 0.05, 0.08), p["handle_r"])
        parts.append(tube)
        regions = {"top_handle": top_handle_region(apex, half, p["handle_r"])}
    else:
        tube, grip, inside = _side_handle(
            body, 0.5 * H, p["loop_h"], p["reach"], p["handle_r"], p["square"]
        )
        parts.append(tube)
        regions = {"handle": handle_region(grip, p["loop_h"], p["handle_r"])}
        looks["handle_inside"] = [inside]
    return Body(p, parts, regions, looks, H, radius_at(body, 0.5 * H))


def rect_container(rng, half_x=(0.04, 0.06), half_y=(0.03, 0.05), h=(0.05, 0.08)) -> Body:
    p = {
        "half_x": _u(rng, *half_x),
        "half_y": _u(rng, *half_y),
        "height": _u(rng, *h),
        "wall": _u(rng, 0.002, 0.005),
        "bottom": _u(rng, 0.004, 0.012),
    }
    box = OpenBox(p["half_x"], p["half_y"], p["height"], p["wall"], p["bottom"])
    H = p["height"]
    regions = {
        "rim": rim_region(H, min(p["half_x"], p["half_y"])),
        "side": side_region(H, p["half_y"]),
    }
    looks = {"air": [np.array([0.0, 0.0, H + 0.05])]}
    return Body(p, [box], regions, looks, H, p["half_y"])


def tab_bowl(rng) -> Body:
    """A bowl with one flat tab handle at +x, flush with the rim (a lug soup bowl or a
    porringer): the tab is held between the thumb above and the fingers below."""
    p = _cup_params(rng, r=(0.055, 0.07), h=(0.05, 0.07), taper=(0.25, 0.4))
    b = _vessel_body(p, handle=False)
    reach, half_w, half_t = _u(rng, 0.03, 0.045), _u(rng, 0.017, 0.025), _u(rng, 0.0025, 0.004)
    H, r = p["height"], p["r_top"]
    x0, x1 = r - p["wall"], r + reach  # from inside the wall, so the two are one solid
    b.parts.append(
        Slab(
            np.array([0.5 * (x0 + x1), 0.0, H - half_t]),
            np.array([0.5 * (x1 - x0), half_w, half_t]),
        )
    )
    grip = np.array([r + 0.6 * reach, 0.0, H - half_t])
    b.regions["tab"] = GraspRegion("tab", grip, Y, (-0.4 * half_w, 0.4 * half_w), half_t, X)
    b.params.update(tab_reach=reach, tab_half_width=half_w, tab_half_thickness=half_t)
    return b


def bucket(rng) -> Body:
    p = _cup_params(rng, r=(0.045, 0.058), h=(0.08, 0.12), taper=(0.1, 0.2))
    body = vessel_profile(p["r_bot"], p["r_top"], p["height"], p["wall"], p["bottom"])
    H = p["height"]
    tr = _u(rng, 0.003, 0.005)
    tube, apex = _arch_handle(p["r_top"] + 0.002, 0.92 * H, _u(rng, 0.05, 0.08), tr)
    p["handle_r"] = tr
    regions = {
        "rim": rim_region(H, p["r_top"]),
        "top_handle": top_handle_region(apex, p["r_top"], tr),
    }
    looks = {"air": [np.array([0.0, 0.0, H + 0.1])]}
    return Body(p, [Revolved(body), tube], regions, looks, H, radius_at(body, 0.5 * H))


def mug(rng, spout: bool = False, **ranges) -> Body:
    """A vessel with a side handle (cups with a handle, pitchers); ``ranges`` override
    ``_mug_params``'s; a spout draws its length and angle after the body's parameters."""
    p = _mug_params(rng, **ranges)
    if spout:
        p["spout_len"] = _u(rng, 0.02, 0.03)
        p["spout_angle"] = np.deg2rad(_u(rng, 20, 40))
    return _vessel_body(p, handle=True, spout=spout)


def cup(rng, **ranges) -> Body:
    """A vessel without a handle (cups, tumblers, glasses, round containers, bowls)."""
    return _vessel_body(_cup_params(rng, **ranges), handle=False)


def default_ranges(builder: str) -> dict[str, tuple[float, float]]:
    """The (lo, hi) ranges a builder draws from where a type does not set them."""
    fn = {"mug": _mug_params, "cup": _cup_params}.get(builder, BUILDERS[builder])
    params = inspect.signature(fn).parameters.values()
    return {q.name: q.default for q in params if isinstance(q.default, tuple)}


BUILDERS = {
    "mug": mug,
    "cup": cup,
    "teapot": teapot,
    "watering_can": watering_can,
    "rect_container": rect_container,
    "bucket": bucket,
    "tab_bowl": tab_bowl,
}
