"""Training samples per second of each network (forward, Eq. loss, backward, AdamW step).

    python benchmarks/train_speed.py [--batch 64] [--steps 10] [--threads 2] [--data DIR]

Compute alone on random inputs (the data pipeline is measured separately when --data
is given: items per second of augmentation + normalisation in one process).
Parameters and FLOPs per sample are printed alongside.
"""

from __future__ import annotations

import argparse
import time

import torch

from multigrasp.bench.training import time_training
from multigrasp.models.blocks import count_flops, count_parameters
from multigrasp.models.registry import NETWORKS
from multigrasp.training.config import TrainConfig
from multigrasp.training.data import TrainItems


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--data", help="a dataset directory, to time the data pipeline too")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    speed = time_training(args.threads, args.batch, args.steps)
    for name, spec in NETWORKS.items():
        net = spec.build()
        flops = count_flops(net, *spec.example_inputs(1))
        t = speed[name]
        print(
            f"{name:9s} {count_parameters(net) / 1e6:.2f} M params, "
            f"{flops / 1e9:.3f} GFLOP/forward, {t['samples_per_s']:.0f} samples/s "
            f"(bf16 autocast {t['samples_per_s_bf16']:.0f}) "
            f"(median step {t['median_step_ms']:.0f} ms, batch {args.batch}, "
            f"{args.threads} threads)"
        )
    if args.data:
        items = TrainItems.of(TrainConfig(data=args.data, out=""))  # as the loop reads it
        t0 = time.perf_counter()
        n = min(1000, len(items))
        for i in range(n):
            items[(i, 0)]
        print(f"data pipeline: {n / (time.perf_counter() - t0):.0f} items/s in one process")


if __name__ == "__main__":
    main()
