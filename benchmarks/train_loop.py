"""The training loop against its bare step, one network at a time, in one process.

    python benchmarks/train_loop.py --data DIR [--network hand] [--steps 20] [--rounds 3]

Three ways of feeding the same stage step (forward, loss, backward, AdamW), alternated
round by round so that the machine's load falls on all three alike:

- ``step``: batches made beforehand (the bare step, on the loop's own batches);
- ``loop``: batches made by the loop's DataLoader as it goes (``--workers 0``);
- ``loop, 1 worker``: the same with one data-loading process.

Printed: median samples per second of each, ``loop / step`` of those medians and the
median of the rounds' own ratios (each round's loop against the same round's step). The
first round makes each observation's pose label (once per run), the later ones reuse it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import torch
from torch.utils.data import DataLoader

from multigrasp.models.registry import NETWORKS
from multigrasp.training.config import TrainConfig
from multigrasp.training.data import StepBatches, TrainItems, collate
from multigrasp.training.stages import STAGES


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True, help="a dataset directory (multigrasp synth)")
    p.add_argument("--network", default="hand", choices=list(NETWORKS))
    p.add_argument("--steps", type=int, default=20, help="steps per way and round")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--batch", type=int, default=32)
    p.add_argument("--threads", type=int, default=2)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    cfg = TrainConfig(data=args.data, out="", precision="fp32", batch_size=args.batch)
    kind = STAGES[args.network]
    items = TrainItems.of(cfg).for_stage(kind)
    spec = NETWORKS[args.network]
    upstream = {n: NETWORKS[n].build(cfg.network(n)).eval() for n in spec.needs}
    net = spec.build(cfg.network(args.network))
    opt = torch.optim.AdamW(net.parameters(), 1e-3)
    stage = kind(cfg, items, upstream, torch.device("cpu"), items.norm)

    def step(batch) -> None:
        loss, terms = stage.loss(net, batch, 0)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        for v in terms.values():  # as the loop logs them
            float(v.detach() if torch.is_tensor(v) else v)

    def batches():
        return StepBatches(len(items), args.batch, cfg.seed, 0, 0, args.steps)

    made = [collate(items.__getitems__(keys)) for keys in batches()]
    step(made[0])  # the kernels' first-call set-up
    ways = {
        "step": lambda: made,
        "loop": lambda: DataLoader(items, batch_sampler=batches(), collate_fn=collate),
        "loop, 1 worker": lambda: DataLoader(
            items, batch_sampler=batches(), collate_fn=collate, num_workers=1
        ),
    }
    rates: dict[str, list[float]] = {w: [] for w in ways}
    load = os.getloadavg()
    for _ in range(args.rounds):
        for way, feed in ways.items():
            source = feed()
            t0 = time.perf_counter()
            for batch in source:
                step(batch)
            rates[way].append(args.steps * args.batch / (time.perf_counter() - t0))
    med = {w: statistics.median(r) for w, r in rates.items()}
    print(
        f"{args.network}, batch {args.batch}, {args.threads} threads, {args.steps} steps x "
        f"{args.rounds} rounds; load average {load[0]:.2f} -> {os.getloadavg()[0]:.2f}"
    )
    for way, r in rates.items():
        # each round's way against that round's step, so that the load's swings between
        # rounds cancel: the median of those ratios
        paired = statistics.median(x / s for x, s in zip(r, rates["step"]))
        print(
            f"  {way:15s} {med[way]:7.1f} samples/s (rounds: "
            + ", ".join(f"{x:.0f}" for x in r)
            + f"), {med[way] / med['step']:.2f} of the step, {paired:.2f} by round"
        )


if __name__ == "__main__":
    main()
