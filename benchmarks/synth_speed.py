"""Synthetic observations per second (object render, hand closure, hand render, labels).

    python benchmarks/synth_speed.py [--objects 16] [--repeats 3] [--out FILE]

Each configuration generates a fresh dataset of ``--objects`` objects (8 views x 3
grasps each) into a temporary directory, ``--repeats`` times (``multigrasp bench``'s
``time_synthesis``, one seed a repeat); the median wall time gives observations per
second. Run on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
from pathlib import Path

from multigrasp.bench.training import time_synthesis
from multigrasp.files import atomic_write_json


def measure(objects: int, workers: int, noise: bool, repeats: int) -> dict:
    runs = [time_synthesis(objects, workers, seed=100 + r, noise=noise) for r in range(repeats)]
    times = [r["seconds"] for r in runs]
    med = statistics.median(times)
    return {
        "workers": workers,
        "noise": noise,
        "objects": objects,
        "observations": runs[-1]["observations"],
        "median_s": med,
        "obs_per_s": runs[-1]["observations"] / med,
        "times_s": times,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--objects", type=int, default=16)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", help="write the results as JSON here")
    args = p.parse_args()
    rows = [measure(args.objects, w, n, args.repeats) for w in (1, 2) for n in (True, False)]
    result = {
        "machine": {
            "cpu": platform.processor() or platform.machine(),
            "cores": os.cpu_count(),
            "python": platform.python_version(),
        },
        "results": rows,
    }
    for r in rows:
        print(
            f"workers={r['workers']} noise={r['noise']!s:5}: {r['obs_per_s']:.1f} obs/s "
            f"(median of {len(r['times_s'])}: {r['median_s']:.1f} s for {r['observations']})"
        )
    if args.out:
        atomic_write_json(Path(args.out), result)


if __name__ == "__main__":
    main()
