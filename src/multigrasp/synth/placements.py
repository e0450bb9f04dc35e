"""Where grasp synthesis puts the hand: the sets of placements and the searched
distributions they draw from.

Three sets of placements (``SynthConfig.placements``): ``"contact"``, the first
generator's, accepted on contact geometry alone; ``"holding"``, which changes the
side, rim and handle grasps so that they hold in MuJoCo (``multigrasp.physics``): the
thumb abducted to oppose the fingers across the body, the palm back over the near rim
so that fingers and thumb grip the wall from both sides, the fingers closing as a fist,
and handle placements drawn from a searched distribution (``HANDLE_SEARCH``); and
``"searched"``, which draws rim and top-handle placements from searched distributions
too (``SEARCHED``); ``"searched_knobs"``, which searches knobs as well; and
``"per_type"`` (the default), which draws a kind's placements from a distribution
searched on that object type where one was searched (``type_search``, side wraps
included), and otherwise as ``"searched_knobs"`` does.
"""

from __future__ import annotations

import hashlib
import json
from functools import cache
from pathlib import Path

import numpy as np

from multigrasp.hand.kinematics import PALM_RADIUS, Preshape

PLACEMENTS = ("contact", "holding", "searched", "searched_knobs", "per_type")
# kind -> pre-shape ("contact" placements)
PRESHAPES = {
    "rim": Preshape((0.0, 0.05, 0.05), 0.2, 0.9, (0.0, 0.1, 0.1)),
    "side": Preshape((0.0, 0.1, 0.05), 0.05, 0.5, (0.0, 0.1, 0.1)),
    "handle": Preshape((0.0, 0.1, 0.05), 0.03, 0.5, (0.0, 0.1, 0.1)),
    "knob": Preshape((0.5, 0.4, 0.2), 0.1, 1.0, (0.3, 0.2, 0.2)),
    "top_handle": Preshape((0.0, 0.1, 0.05), 0.03, 0.5, (0.0, 0.1, 0.1)),
    "tab": Preshape((0.0, 0.1, 0.05), 0.03, 0.5, (0.0, 0.1, 0.1)),
}
# "holding" placements, chosen on the MuJoCo protocol (benchmarks/physics.py; 48
# grasps over 8 types each). Side: thumb abducted 1.0 rad (0.5 left it in the palm
# plane, pressing on the same side as the fingers), the body's axis 5 cm along the palm
# (3.5 cm: the thumb stopped the approach on narrow glasses): 33 -> 83 % held. Rim
# (narrower than WIDE_RIM_M): the rim's centre HOLD_RIM_BACK_M beyond its radius along
# the fingers (the palm over the near rim, fingers over the far wall, thumb on the near
# wall's outside), thumb abducted 1.0 rad and bent 0.2: 0 -> 75 % held. Both close as a
# fist (closing.close_digits' curl: +10 points each). Handles: HANDLE_SEARCH below; top
# handles keep their "contact" placement (with "searched": TOP_HANDLE_SEARCH); knobs
# keep it but with "searched_knobs" (KNOB_SEARCH).
HOLDING_PRESHAPES = {
    "rim": Preshape((0.0, 0.05, 0.05), 0.2, 1.0, (0.0, 0.2, 0.2)),
    "side": Preshape((0.0, 0.1, 0.05), 0.05, 1.0, (0.0, 0.1, 0.1)),
}
HOLD_SIDE_Y_M = 0.05
HOLD_RIM_BACK_M = 0.04
CURL_KINDS = ("rim", "side")  # with every set but "contact"
# Searched handle, top-handle and rim grasps: distributions of placements found by a
# cross-entropy search on the MuJoCo protocol (benchmarks/placement_search.py, the
# elite the grasps that hold; its docstring gives the runs). HANDLE_SEARCH ("holding")
# was searched on mugs of four types, ALL_HANDLE_SEARCH ("searched") from it on the ten
# training types with a side handle (mugs, espresso cup, pitchers, teapot, cans). The
# approach is a direction in the part's frame (out of it toward the hand, the tangent,
# along the part's axis: up a side handle, along a top handle's bar), then the roll
# about it; grip is the part's place in the hand frame (before scale, as in
# _placement); the fingers pre-bend at PIP and DIP; the thumb's abduction and flexion;
# where along the part (a share of its slide); curl > 0.5 closes as a fist. Per name:
# mean, sd, low, high (the draws are clipped to [low, high]), in searched_placements.json.
SEARCHED_FILE = Path(__file__).with_name("searched_placements.json")
_TABLES = json.loads(SEARCHED_FILE.read_text())
HANDLE_SEARCH = {k: tuple(v) for k, v in _TABLES["handle_search"].items()}
ALL_HANDLE_SEARCH = {k: tuple(v) for k, v in _TABLES["all_handle_search"].items()}
TOP_HANDLE_SEARCH = {k: tuple(v) for k, v in _TABLES["top_handle_search"].items()}
RIM_SEARCH = {k: tuple(v) for k, v in _TABLES["rim_search"].items()}  # rims: see below
KNOB_SEARCH = {k: tuple(v) for k, v in _TABLES["knob_search"].items()}  # knobs: see below
# rims from SEARCHED_RIM_M to WIDE_RIM_M in radius: the part's frame is the near rim's
# at a random azimuth (out: away from the axis; along: up), the fingers pointing
# across the opening; the search started from the placement above (HOLD_RIM_BACK_M).
# On rims narrower than SEARCHED_RIM_M (cups, mugs, glasses) the placement above held
# more often (73 against 64 % of 55 grasps on 10 types), on wider ones less (bowls 1
# against 6 of 9, pitchers 0 against 3 of 9)
SEARCHED_RIM_M = 0.045
# knobs: the knob's frame at a random azimuth (out: away from the axis; along: up),
# the fingers pointing over the lid away from the hand
# searched draws per grasp before it falls back (or, for a knob, is refused): a knob
# draw closes on the knob in about a third of the draws (the lid or a kettle's arch is
# in the way)
SEARCH_TRIES = {"knob": 4}
# per set of placements: kind -> the distribution its placements are drawn from
_SEARCHED = {"handle": ALL_HANDLE_SEARCH, "top_handle": TOP_HANDLE_SEARCH, "rim": RIM_SEARCH}
SEARCHED = {
    "contact": {},
    "holding": {"handle": HANDLE_SEARCH},
    "searched": _SEARCHED,
    "searched_knobs": {**_SEARCHED, "knob": KNOB_SEARCH},
}
SEARCHED["per_type"] = SEARCHED["searched_knobs"]
# where a per-type search of a side wrap starts: the "holding" side placement in the
# part's frame (the palm on the body's surface at a random azimuth, thumb up)
SIDE_START = {
    "approach_out": (1.0, 0.1, -1.0, 1.0),
    "approach_tangent": (0.0, 0.1, -1.0, 1.0),
    "approach_along": (0.0, 0.1, -1.0, 1.0),
    "roll": (0.0, 0.15, -np.pi, np.pi),
    "grip_x": (0.0, 0.005, -0.03, 0.04),
    "grip_y": (HOLD_SIDE_Y_M, 0.005, 0.0, 0.1),
    "grip_z": (PALM_RADIUS, 0.003, 0.0, 0.04),
    "pip": (0.1, 0.1, 0.0, 1.5),
    "dip": (0.05, 0.1, 0.0, 1.2),
    "thumb_abd": (1.0, 0.1, 0.0, 1.4),
    "thumb_flex": (0.1, 0.05, 0.0, 0.6),
    "spread": (0.05, 0.03, 0.0, 0.4),
    "slide": (0.0, 0.3, -1.0, 1.0),
    "curl": (0.8, 0.1, 0.0, 1.0),
}
# where a per-type search of a tab starts: palm above the tab, the fingers across it to
# curl under its edge, the thumb on top (the top handle's names and bounds; in the tab's
# frame out is away from the bowl, along across the tab, the tangent down)
TAB_START = {
    **TOP_HANDLE_SEARCH,
    "approach_out": (0.4, 0.3, -1.0, 1.0),
    "approach_tangent": (0.6, 0.3, -1.0, 1.0),
    "approach_along": (0.0, 0.3, -1.0, 1.0),
    "roll": (0.0, 1.0, -np.pi, np.pi),
}
SEARCH_STARTS = {"side": SIDE_START, "tab": TAB_START}  # kinds no set of placements has
# per object type, the kinds whose placements were searched on that type alone
# (benchmarks/placement_search.py --save): type -> kind -> distribution
TYPE_SEARCH_FILE = Path(__file__).with_name("type_placements.json")


def type_placements_sha256() -> str | None:
    """The per-type placements' file hash (a dataset records it: its bytes depend on it)."""
    if not TYPE_SEARCH_FILE.exists():
        return None
    return hashlib.sha256(TYPE_SEARCH_FILE.read_bytes()).hexdigest()


@cache
def type_search() -> dict:
    """The per-type searched distributions (``TYPE_SEARCH_FILE``), read once."""
    if not TYPE_SEARCH_FILE.exists():
        return {}
    raw = json.loads(TYPE_SEARCH_FILE.read_text())
    return {
        t: {k: {n: tuple(v) for n, v in d.items()} for k, d in kinds.items()}
        for t, kinds in raw["types"].items()
    }


def draw_params(rng: np.random.Generator, search: dict) -> dict:
    """One draw of a searched placement's parameters from ``search`` (name -> mean, sd,
    low, high)."""
    return {k: float(np.clip(rng.normal(m, sd), lo, hi)) for k, (m, sd, lo, hi) in search.items()}
