"""Search for grasp placements that hold: a cross-entropy search on the MuJoCo protocol.

    python benchmarks/placement_search.py [--kind handle|top_handle|rim|knob|side|tab]
        [--types cylinder_mug,barrel_mug,...] [--iterations 12] [--samples 400]
        [--start broad|current|FILE] [--seed 0] [--elite SHARE] [--floor SHARE]
        [--objects N] [--azimuth] [--out FILE] [--save]

Each iteration draws ``--samples`` grasps of ``--kind`` with parameters from a Gaussian
per parameter (the names and bounds of the latest set's ``synth.placements.SEARCHED[...][kind]``),
each on one of three objects per type (objects 0-2 of each type), closes them as
synthesis does (``synth.grasp.part_grasp``) and runs the accepted ones through
``physics.check_grasp``. The grasps that hold are the elite (or, while fewer than 8
hold, the 12 best, a slip counting 0.3); the Gaussian moves 70 % of the way to the
elite's mean and spread (an sd never below 5 % of its range). Prints the share that
holds per iteration (of all draws and of the checked ones) and writes the final
distribution in the same form. ``--start broad`` starts from the middle of every range
with half the range as sd, ``current`` from the distribution in the code, a FILE from
an earlier run's ``--out``; with one type in ``--types``, ``current`` is that type's
stored per-type distribution where there is one.

``--elite SHARE`` ranks the draws by how firmly they hold (``margin``: the share of the
2 cm / 10 degree tolerance the object did not use) and takes the best SHARE as the
elite: with the grasps that hold as the elite, once most draws hold the elite's mean is
the distribution's own and the search stalls (round container rims, 100 draws an
iteration: 62 % of the checked grasps held in the first iteration and 63 % in the
eighth, at best 70 %, against 62 -> 85 % ranked). ``--save`` stores the result as the
per-type placement of the one type in ``--types`` (``synth.placements.TYPE_SEARCH_FILE``,
with this run's command; a later run with ``--start current`` starts from it), which
``--placements per_type`` draws from.

``--azimuth`` searches a rim, knob or side grasp's azimuth about the axis as well (and
its mirror image through the x-z plane, where handles, spouts and arches lie), for a
part that another one blocks from some sides. Tried on the kettle's knob (under 5
% of the draws closed on it) and the bucket's rim (no better on held-out objects); no
stored cell uses it.

How the distributions in ``synth.grasp`` were found (each a run, then a run with
``--start`` the first's ``--out``, 300 draws an iteration unless said):

- ``HANDLE_SEARCH``: ``--types cylinder_mug,barrel_mug,small_loop_mug,large_loop_mug
  --start broad --iterations 5``, then ``--iterations 12 --samples 400``.
- ``ALL_HANDLE_SEARCH``: from ``HANDLE_SEARCH`` on the default types (the ten training
  types with a side handle), ``--iterations 10 --seed 2``, then ``--iterations 6
  --seed 3``.
- ``TOP_HANDLE_SEARCH``: ``--kind top_handle`` from an earlier experiment's means
  (approach out 0.63, tangent 0.10, along -0.51; roll -0.35; grip 0, 0.056, 0.030;
  PIP and DIP 0.7; thumb 1.0 and 0.2; slide 0; curl 0.64; sd 0.15-0.4, grip 0.006-0.01)
  ``--iterations 16``, then ``--iterations 8 --seed 1``.
- ``RIM_SEARCH``: ``--kind rim`` from the ``holding`` rim placement (approach straight
  down, grip 0, 0.04, 0.0175; PIP and DIP 0.05; thumb 1.0 and 0.2; spread 0.2; curl 0.8;
  sd 0.1-0.2, grip 0.005-0.01) ``--iterations 12``, then ``--iterations 10 --seed 1``.
- ``KNOB_SEARCH``: ``--kind knob --start current`` from a palm-down placement over the
  knob (the start in the code's history: approach straight down, grip 0.01, 0.06, 0.037;
  PIP 0.4, DIP 0.2; thumb 1.0 and 0.2; spread 0.1; curl 0.5; sd 0.1-0.5, grip 0.008-0.01)
  ``--iterations 8 --samples 150`` (8 -> 78 % of the checked grasps held), then
  ``--iterations 8 --seed 1`` (79 -> 85-89 %; a third of the draws close on the knob).
- The per-type placements: for each type and kind, ``--kind KIND --types TYPE --start
  current --iterations 10 --samples 100 --elite 0.2 --floor 0.02 --save`` (the file
  records each command); a side wrap starts from ``SIDE_START``, the ``holding`` side
  placement in the part's frame, a tab from ``TAB_START`` (palm above it).
"""

from __future__ import annotations

import argparse
import fcntl
import json
import os
import sys
from pathlib import Path

import numpy as np

from multigrasp.files import atomic_write_json
from multigrasp.physics import check_grasp
from multigrasp.physics.check import HOLD_DEG, HOLD_M
from multigrasp.synth.catalogue import TYPES, make_object
from multigrasp.synth.grasp import part_grasp
from multigrasp.synth.placements import (
    PLACEMENTS,
    SEARCH_STARTS,
    SEARCHED,
    TYPE_SEARCH_FILE,
    draw_params,
    type_search,
)

SEARCH_TYPES = {
    "handle": "cylinder_mug,barrel_mug,small_loop_mug,large_loop_mug,espresso_cup,pitcher,"
    "large_pitcher,round_teapot,back_handle_can,round_can",
    "top_handle": "kettle,top_handle_can,bucket",
    "rim": "straight_cup,cylinder_mug,round_container,bowl,bucket,pitcher",
    "knob": "round_teapot,kettle",
    "side": "straight_cup,tapered_cup,tumbler,wide_cup,round_container,bowl",
    "tab": "tab_bowl",
}
SCORE = {"holds": 1.0, "slips": 0.3}
LATEST = SEARCHED[PLACEMENTS[-1]]  # the set that searches every kind it can


def margin(r) -> float:
    """How firmly a checked grasp holds: 1 plus the share of the hold tolerances left
    unused (2 for an object that did not move in the hand), a slip 0.3, a fall 0."""
    if not r.holds:
        return SCORE.get(r.failure, 0.0)
    return 1.0 + 1.0 - max(r.moved_m / HOLD_M, r.turned_deg / HOLD_DEG)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--kind", default="handle", choices=[*LATEST, *SEARCH_STARTS])
    p.add_argument("--types", help="comma-separated object types (default: per kind)")
    p.add_argument("--iterations", type=int, default=12)
    p.add_argument("--samples", type=int, default=400)
    p.add_argument("--start", default="broad", help="broad, current or an --out file")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--elite",
        type=float,
        default=0.0,
        help="rank the draws by margin and take this share as the elite (0: the grasps that hold)",
    )
    p.add_argument("--floor", type=float, default=0.05, help="least sd, a share of the range")
    p.add_argument(
        "--objects",
        type=int,
        default=3,
        help="objects per type: 0-2, then 6 on (3-5 are benchmarks/physics.py's held-out set)",
    )
    p.add_argument(
        "--azimuth",
        action="store_true",
        help="search a rim, knob or side grasp's azimuth too (a knob under an arch)",
    )
    p.add_argument("--out", help="write the distribution and the per-iteration shares here")
    p.add_argument(
        "--save",
        action="store_true",
        help="store the distribution as the per-type placement of --types (one type)",
    )
    args = p.parse_args()
    rng = np.random.default_rng(args.seed)
    types = (args.types or SEARCH_TYPES[args.kind]).split(",")
    if args.save and len(types) != 1:
        p.error("--save stores a per-type placement: give one type in --types")
    current = LATEST.get(args.kind) or SEARCH_STARTS[args.kind]
    if len(types) == 1:
        current = type_search().get(types[0], {}).get(args.kind, current)
    if args.azimuth and "azimuth" not in current:
        current = {**current, "azimuth": (np.pi / 2, 0.8, 0.0, np.pi)}
    names = list(current)
    objs = [
        make_object(t, np.random.default_rng([7, list(TYPES).index(t), k]))
        for t in types
        for k in [*range(min(args.objects, 3)), *range(6, args.objects + 3)]
    ]
    lo = np.array([current[n][2] for n in names])
    hi = np.array([current[n][3] for n in names])
    start = current
    if args.start not in ("broad", "current"):
        start = json.loads(Path(args.start).read_text())["distribution"]
    mu = np.array([start[n][0] for n in names])
    sd = np.array([start[n][1] for n in names])
    if args.start == "broad":
        mu, sd = (lo + hi) / 2, (hi - lo) / 2
    history = []
    for it in range(args.iterations):
        search = {n: (m, s, a, b) for n, m, s, a, b in zip(names, mu, sd, lo, hi)}
        xs, scores, checked = [], [], 0
        for _ in range(args.samples):
            params = draw_params(rng, search)
            obj = objs[rng.integers(len(objs))]
            g = part_grasp(obj, args.kind, params, rng)
            outcome, score = g.closure.failure, 0.0
            if g.ok:
                checked += 1
                r = check_grasp(obj, g.closure.pose)
                outcome = r.failure or "holds"
                score = margin(r)
            xs.append([params[n] for n in names])
            scores.append(score if args.elite else SCORE.get(outcome, 0.0))
        xs, scores = np.array(xs), np.array(scores)
        held = scores >= 1.0
        if args.elite:
            elite = xs[np.argsort(-scores)[: max(8, round(args.elite * len(xs)))]]
        else:
            elite = xs[held] if held.sum() >= 8 else xs[np.argsort(-scores)[:12]]
        mu = 0.3 * mu + 0.7 * elite.mean(0)
        sd = np.maximum(0.3 * sd + 0.7 * elite.std(0), args.floor * (hi - lo))
        row = {
            "iteration": it,
            "holds_of_draws": 100 * held.mean(),
            "holds_of_checked": 100 * held.sum() / max(checked, 1),
            "checked": checked,
        }
        history.append(row)
        print(json.dumps(row), flush=True)
    dist = {
        n: [round(float(m), 3), round(float(s), 3), float(a), float(b)]
        for n, m, s, a, b in zip(names, mu, sd, lo, hi)
    }
    print(json.dumps(dist, indent=1))
    if args.out:
        atomic_write_json(
            Path(args.out), {"distribution": dist, "history": history, "load": os.getloadavg()}
        )
    if args.save:
        save_type_search(types[0], args.kind, dist, " ".join(sys.argv[1:]))


def save_type_search(type_name: str, kind: str, dist: dict, command: str) -> None:
    """Merge one searched distribution into ``TYPE_SEARCH_FILE`` (locked, atomic: several
    searches may run side by side)."""
    lock = TYPE_SEARCH_FILE.with_suffix(".lock")
    with open(lock, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        data = {"types": {}, "commands": {}}
        if TYPE_SEARCH_FILE.exists():
            data = json.loads(TYPE_SEARCH_FILE.read_text())
        data["types"].setdefault(type_name, {})[kind] = dist
        data["commands"].setdefault(type_name, {})[kind] = command
        for key in ("types", "commands"):
            data[key] = {t: dict(sorted(v.items())) for t, v in sorted(data[key].items())}
        atomic_write_json(TYPE_SEARCH_FILE, data)


if __name__ == "__main__":
    main()
