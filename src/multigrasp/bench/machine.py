"""The machine a benchmark runs on: what it is, its matrix-multiply rate, and how much
of its CPU other programs took meanwhile; the timing helpers every benchmark shares."""

from __future__ import annotations

import os
import platform
import time
from pathlib import Path

import numpy as np
import torch

from multigrasp import __version__
from multigrasp.conventions import MS_PER_S


def machine(threads: int) -> dict:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions = {"multigrasp": __version__, "torch": torch.__version__, "numpy": np.__version__}
    try:
        import onnxruntime

        versions["onnxruntime"] = onnxruntime.__version__
    except ImportError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "threads": threads,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": versions,
    }


def stats(times_s: list[float]) -> dict:
    t = np.asarray(times_s) * MS_PER_S
    return {
        "median_ms": float(np.median(t)),
        "p95_ms": float(np.percentile(t, 95)),
        "mean_ms": float(t.mean()),
        "n": int(t.size),
        "fps": float(MS_PER_S / np.median(t)),
    }


def matmul_gflops(threads: int, n: int = 1024, repeats: int = 10) -> float:
    """The float32 matrix-multiply rate of this machine (best of ``repeats``), GFLOP/s."""
    torch.set_num_threads(threads)
    a, b = torch.randn(n, n), torch.randn(n, n)
    for _ in range(2):
        a @ b
    best = min(timed(lambda: a @ b) for _ in range(repeats))
    return 2 * n**3 / best / 1e9


OTHERS_WARN = 0.2  # warn when other programs took more than this share of the CPU


def cpu_seconds():
    """(CPU seconds all programs spent busy, this process's and its children's, wall
    seconds) now, or None where /proc/stat is not there."""
    try:
        ticks = [int(x) for x in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    except (OSError, ValueError):
        return None
    busy = (sum(ticks[:8]) - ticks[3] - ticks[4]) / os.sysconf("SC_CLK_TCK")  # less idle, iowait
    t = os.times()
    return busy, t.user + t.system + t.children_user + t.children_system, time.monotonic()


def others_share(start) -> float | None:
    """The share of the machine's CPU that other programs used since ``start``."""
    end = cpu_seconds()
    if start is None or end is None:
        return None
    wall = (end[2] - start[2]) * (os.cpu_count() or 1)
    return max(0.0, ((end[0] - start[0]) - (end[1] - start[1])) / max(wall, 1e-9))


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0
