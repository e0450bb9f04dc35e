"""Synthetic observations per second (object render, hand closure, hand render, labels).

    python benchmarks/synth_speed.py [--objects 16] [--repeats 3] [--out FILE]

Each configuration generates a fresh dataset of ``--objects`` objects (8 views x 3
grasps each) into a temporary directory, ``--repeats`` times; the median wall time
gives observations per second. Run on an otherwise idle machine.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

from multigrasp.files import atomic_write_json
from multigrasp.synth.config import SynthConfig
from multigrasp.synth.generate import generate


def measure(objects: int, workers: int, noise: bool, repeats: int) -> dict:
    times, obs = [], 0
    for r in range(repeats):
        cfg = SynthConfig(objects=objects, seed=100 + r, noise=noise, objects_per_shard=2)
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            s = generate(cfg, d, workers=workers, progress=False)
            times.append(time.perf_counter() - t0)
            obs = s["observations"]
    med = statistics.median(times)
    return {
        "workers": workers,
        "noise": noise,
        "objects": objects,
        "observations": obs,
        "median_s": med,
        "obs_per_s": obs / med,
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
