"""How many synthesised grasps hold in physics, per kind and type, and what a check costs.

    python benchmarks/physics.py [--objects-per-type 3] [--first-object 0] [--grasps 3]
        [--force-closure] [--placements per_type|searched_knobs|searched|holding|contact]
        [--full-hold] [--mass-factor F] [--out FILE]

For every object type, ``--objects-per-type`` objects (each from its own seed), and for
each grasp kind it affords ``--grasps`` attempts of synthesis; the accepted ones run
through the MuJoCo protocol of ``multigrasp.physics.check`` on one core. Prints the
share of attempts accepted per kind (and why the others were refused), the share of the
accepted that holds per kind and type, the failures by reason, and the median
milliseconds per check. ``--mass-factor`` scales every object's mass (its density):
whether the grasps that fail would hold a lighter object, i.e. whether the hand's
strength is what they lack.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections import Counter
from pathlib import Path

import numpy as np

from multigrasp.files import atomic_write_json
from multigrasp.physics import check, check_grasp
from multigrasp.physics.model import mass_properties
from multigrasp.synth.catalogue import TYPES, make_object
from multigrasp.synth.grasp import synthesise
from multigrasp.synth.placements import PLACEMENTS
from multigrasp.synth.summary import physics_shares


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--objects-per-type", type=int, default=3)
    p.add_argument(
        "--first-object",
        type=int,
        default=0,
        help="objects K, K+1, ... of each type (the placement searches used 0-2)",
    )
    p.add_argument("--grasps", type=int, default=3)
    p.add_argument("--types", help="comma-separated object types (default: all)")
    p.add_argument("--verbose", action="store_true", help="print every check")
    p.add_argument(
        "--force-closure", action="store_true", help="the generator's force-closure rule on"
    )
    p.add_argument(
        "--placements",
        default=PLACEMENTS[-1],
        choices=PLACEMENTS,
        help="the generator's placements",
    )
    p.add_argument(
        "--full-hold",
        action="store_true",
        help="run every hold to its end (no early end at rest): the same outcomes, slower",
    )
    p.add_argument(
        "--mass-factor",
        type=float,
        default=1.0,
        help="scale every object's mass by this (1: the stated densities)",
    )
    p.add_argument("--out", help="write the results as JSON here")
    args = p.parse_args()
    if args.full_hold:
        check.REST_M = 0.0
    counts, ms = Counter(), []
    tried, accepted, refused = Counter(), Counter(), Counter()
    masses = {}
    types = args.types.split(",") if args.types else TYPES
    for name in types:
        ti = list(TYPES).index(name)
        for k in range(args.first_object, args.first_object + args.objects_per_type):
            rng = np.random.default_rng([7, ti, k])
            obj = make_object(name, rng)
            masses.setdefault(name, []).append(mass_properties(obj, args.mass_factor)[0])
            for kind in obj.affords:
                for _ in range(args.grasps):
                    g = synthesise(
                        obj,
                        kind,
                        rng,
                        force_closure=args.force_closure,
                        placements=args.placements,
                    )
                    tried[kind] += 1
                    if not g.ok:
                        refused[f"{kind}:{g.closure.failure}"] += 1
                        continue
                    accepted[kind] += 1
                    t0 = time.perf_counter()
                    r = check_grasp(obj, g.closure.pose, density_factor=args.mass_factor)
                    ms.append(1e3 * (time.perf_counter() - t0))
                    counts[f"{kind}|{name}|{r.failure or 'holds'}"] += 1
                    if args.verbose:
                        eps = "" if g.epsilon is None else f"epsilon {g.epsilon:.3f}"
                        print(kind, name, eps, r.failure or "holds")
    out = {
        **physics_shares(counts),
        "accepted_per_kind": {k: 100.0 * accepted[k] / n for k, n in tried.items()},
        "refused": dict(refused),
        "mass_factor": args.mass_factor,
        "mass_kg_per_type": {k: [min(v), max(v)] for k, v in masses.items()},
        "ms_per_check_median": statistics.median(ms) if ms else None,
        "load_average": os.getloadavg(),
    }
    print(json.dumps(out, indent=1))
    if args.out:
        atomic_write_json(Path(args.out), out)


if __name__ == "__main__":
    main()
