"""Training samples per second of each network (forward, Eq. loss, backward, AdamW step).

    python benchmarks/train_speed.py [--batch 64] [--steps 10] [--threads 2] [--data DIR]

Compute alone on random inputs (the data pipeline is measured separately when --data
is given: items per second of augmentation + normalisation in one process).
Parameters and FLOPs per sample are printed alongside.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from multigrasp.losses import certainty_loss, hand_loss, position_loss
from multigrasp.models._blocks import count_flops, count_parameters
from multigrasp.models.io import build


def _steps(name, net, opt, batch, C=3, extra=8):
    x = torch.randn(batch, 1, 64, 64)
    h = torch.rand(batch, 1, 64, 64)
    if name == "position":
        loss, *_ = position_loss(net(x), torch.rand(batch, 64, 64))
    elif name == "hand":
        out = net(x, h)
        mask = (torch.rand(batch, 64, 64) > 0.9).float()
        loss, *_ = hand_loss(
            out["region_logit"], 800 + 100 * out["depth"], mask, torch.full((batch, 64, 64), 800.0)
        )
    else:  # every channel plus the extra afforded / look-alike heatmaps per sample
        n = batch * (C + extra)
        logit = net(x.repeat_interleave(C + extra, 0), torch.rand(n, 1, 64, 64))
        loss = certainty_loss(logit[:, None], (torch.rand(n, 1) > 0.5).float())
    opt.zero_grad()
    loss.backward()
    opt.step()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, default=64)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--data", help="a dataset directory, to time the data pipeline too")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    for name in ("position", "hand", "certainty"):
        net = build(name)
        opt = torch.optim.AdamW(net.parameters(), 1e-3)
        x = torch.zeros(1, 1, 64, 64)
        flops = count_flops(net, x) if name == "position" else count_flops(net, x, x)
        for _ in range(2):
            _steps(name, net, opt, args.batch)
        times = []
        for _ in range(args.steps):
            t0 = time.perf_counter()
            _steps(name, net, opt, args.batch)
            times.append(time.perf_counter() - t0)
        med = statistics.median(times)
        print(
            f"{name:9s} {count_parameters(net) / 1e6:.2f} M params, "
            f"{flops / 1e9:.3f} GFLOP/forward, {args.batch / med:.0f} samples/s "
            f"(median step {med * 1000:.0f} ms, batch {args.batch}, {args.threads} threads)"
        )
    if args.data:
        from multigrasp.data.dataset import GraspDataset
        from multigrasp.models.normalise import InputNorm
        from multigrasp.train import TrainItems

        items = TrainItems(GraspDataset(args.data, "training", augment=True), InputNorm())
        t0 = time.perf_counter()
        n = min(1000, len(items))
        for i in range(n):
            items[(i, 0)]
        print(f"data pipeline: {n / (time.perf_counter() - t0):.0f} items/s in one process")


if __name__ == "__main__":
    main()
