"""Recall latency and training speed by thread count, quiet and with the other cores busy.

    python benchmarks/threads.py [--frames 40] [--busy 1] [--out FILE]

For each backend (torch, ONNX Runtime) and thread count (1, 2), the median and p95 of
whole-frame recall on the shipped samples, and each network's training samples per
second (bench.time_training): first quiet, then while ``--busy`` processes spin on the
CPU (another program on the robot's PC). This is the measurement behind the default of
one thread for recall and training (docs/recall.md, docs/training.md).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from multigrasp.bench.timing import sample_frames
from multigrasp.bench.training import time_training
from multigrasp.files import atomic_write_json
from multigrasp.models.onnx import export_onnx
from multigrasp.recall.recaller import Recaller, set_threads


def _spin(stop):
    while not stop.is_set():
        sum(i * i for i in range(10_000))


def _time(rec, frames, n):
    for i in range(3):
        rec.recall(*frames[i % len(frames)])
    t = []
    for i in range(n):
        t0 = time.perf_counter()
        rec.recall(*frames[i % len(frames)])
        t.append(1000 * (time.perf_counter() - t0))
    return {"median_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95))}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=40)
    p.add_argument("--busy", type=int, default=1, help="spinning processes in the busy runs")
    p.add_argument("--out", help="write the results as JSON here")
    args = p.parse_args()
    frames = sample_frames()
    onnx_dir = tempfile.mkdtemp(prefix="multigrasp-threads-")
    export_onnx(None, onnx_dir)
    res = {"cores": os.cpu_count(), "load_before": os.getloadavg()}
    for busy in (0, args.busy):
        stop = mp.Event()
        spinners = [mp.Process(target=_spin, args=(stop,), daemon=True) for _ in range(busy)]
        for s in spinners:
            s.start()
        for threads in (1, 2):
            set_threads(threads)
            for backend in ("torch", "onnx"):
                rec = Recaller.load(
                    onnx_dir if backend == "onnx" else None, backend=backend, threads=threads
                )
                r = _time(rec, frames, args.frames)
                key = f"{backend}, {threads} thread(s), {busy} busy"
                res[key] = r
                print(f"{key}: median {r['median_ms']:.1f} ms, p95 {r['p95_ms']:.1f} ms")
            t = time_training(threads, batch=32, steps=5)
            res[f"training, {threads} thread(s), {busy} busy"] = t
            print(
                f"training, {threads} thread(s), {busy} busy: "
                + ", ".join(f"{n} {v['samples_per_s']:.0f}/s" for n, v in t.items())
            )
        stop.set()
        for s in spinners:
            s.join()
    res["torch_threads_default"] = torch.get_num_threads()
    if args.out:
        atomic_write_json(Path(args.out), res)


if __name__ == "__main__":
    main()
