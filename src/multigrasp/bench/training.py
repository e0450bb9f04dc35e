"""Training and synthesis timed: each network's training step on a random batch (fp32
and bf16), the training loop around it on a synthesised dataset, and observations
synthesised per second."""

from __future__ import annotations

import statistics
import tempfile
import time
from functools import partial
from pathlib import Path

import torch

from multigrasp.bench.machine import timed
from multigrasp.conventions import MS_PER_S
from multigrasp.models.normalise import InputNorm
from multigrasp.models.registry import NETWORKS
from multigrasp.synth.generate import SynthConfig, generate
from multigrasp.training.config import TrainConfig
from multigrasp.training.data import StepBatches, TrainItems, collate
from multigrasp.training.loop import train
from multigrasp.training.stages import STAGES


def random_batch(batch: int, S: int = 64, places: int = 8, seed: int = 0) -> dict:
    """A training batch of random inputs with every field a stage reads (compute alone:
    the values mean nothing)."""
    gen = torch.Generator().manual_seed(seed)
    A = places // 2
    return {
        "x": torch.randn(batch, 1, S, S, generator=gen),
        "ref_mm": torch.full((batch,), 800.0),
        "heatmap": torch.rand(batch, S, S, generator=gen),
        "hand_mask": (torch.rand(batch, S, S, generator=gen) > 0.9).float(),
        "hand_depth_mm": torch.full((batch, S, S), 800.0),
        "grasp_uv": S * torch.rand(batch, 2, generator=gen),
        "afforded_uv": S * torch.rand(batch, A, 2, generator=gen),
        "afforded_ok": torch.ones(batch, A, dtype=torch.bool),
        "lookalike_uv": S * torch.rand(batch, places - A, 2, generator=gen),
        "lookalike_ok": torch.ones(batch, places - A, dtype=torch.bool),
        "family": torch.zeros(batch, dtype=torch.int64),
        "pose_rotation": torch.eye(3).expand(batch, 3, 3),
        "pose_offset_m": torch.zeros(batch, 3),
        "joints": torch.zeros(batch, 20),
        "hand_scale": torch.ones(batch),
        "has_pose": torch.ones(batch, dtype=torch.bool),
    }


def first_batch(data: str | Path, batch: int = 32) -> dict:
    """The first batch ``multigrasp train`` draws from the dataset ``data``, with its
    defaults (augmented, as the loop makes it)."""
    cfg = TrainConfig(data=str(data), out="")
    items = TrainItems.of(cfg)
    (keys,) = StepBatches(len(items), batch, cfg.seed, 0, 0, 1)
    return collate(items.__getitems__(keys))


def time_training(threads: int, batch: int = 32, steps: int = 3, data: dict | None = None) -> dict:
    """Training samples per second of each network's own stage step (forward, loss,
    backward, AdamW) on one batch held fixed, ``data`` (default: random inputs; some
    losses' work depends on the batch, e.g. the certainty network's afforded places):
    compute alone, no data loading; in fp32 and under bf16 autocast (``--precision
    bf16``), alternated step by step."""

    torch.set_num_threads(threads)
    cfg = TrainConfig(data="", out="")
    data = random_batch(batch) if data is None else data
    batch = len(data["x"])
    trained = {n: s.build(cfg.network(n)).eval() for n, s in NETWORKS.items()}
    out = {}
    for name, spec in NETWORKS.items():
        net = spec.build(cfg.network(name))
        opt = torch.optim.AdamW(net.parameters(), 1e-3)
        up = {n: trained[n] for n in spec.needs}
        stage = STAGES[name](cfg, None, up, torch.device("cpu"), InputNorm())

        def step(bf16, net=net, opt=opt, stage=stage):
            with torch.autocast("cpu", torch.bfloat16, enabled=bf16):
                loss, _ = stage.loss(net, data, 0)
            opt.zero_grad()
            loss.backward()
            opt.step()

        step(False)
        step(True)
        times = {False: [], True: []}
        for _ in range(steps):
            for bf16 in (False, True):
                times[bf16].append(timed(partial(step, bf16)))
        med, med16 = (statistics.median(times[b]) for b in (False, True))
        out[name] = {
            "samples_per_s": batch / med,
            "samples_per_s_bf16": batch / med16,
            "batch": batch,
            "median_step_ms": MS_PER_S * med,
        }
    return out


def time_synthesis(
    objects: int = 4,
    workers: int = 2,
    keep: str | Path | None = None,
    seed: int = 123,
    **settings,
) -> dict:
    """Observations synthesised per second for ``objects`` objects (the default
    settings, physics on, unless ``settings`` name SynthConfig fields); the dataset is
    written into ``keep`` (else a temporary folder, removed)."""
    shard = max(1, objects // workers)
    cfg = SynthConfig(objects=objects, seed=seed, objects_per_shard=shard, **settings)
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        s = generate(cfg, keep or d, workers=workers, progress=False)
        dt = time.perf_counter() - t0
    return {
        "objects": objects,
        "workers": workers,
        "observations": s["observations"],
        "seconds": dt,
        "obs_per_s": s["observations"] / dt,
    }


def time_training_loop(data: str | Path, threads: int, batch: int = 32, steps: int = 12) -> dict:
    """Samples per second of ``multigrasp train`` itself (the loop: batches drawn and
    augmented, step, logging; the checkpoints' writing apart) on the dataset ``data``,
    each network ``steps`` steps, and the share of that time spent waiting for
    batches."""
    torch.set_num_threads(threads)
    with tempfile.TemporaryDirectory() as d:
        steps_of = {f"{n}_steps": steps for n in NETWORKS}
        cfg = TrainConfig(  # in fp32, as the step's samples_per_s beside it
            data=str(data), out=d, batch_size=batch, **steps_of, warmup_steps=1, precision="fp32"
        )
        stages = train(cfg, progress=False)["stages"]
    # a short run writes a checkpoint or two that a long one spreads over hundreds of
    # steps, and its first step (the kernels' first-call set-up) weighs more: the loop's
    # rate is taken without both, as the bare step's is after its warm-up
    out = {}
    for n, s in stages.items():
        steady = s["seconds"] * (1 - s["saving_checkpoints"]) - s["first_step_s"]
        out[n] = {
            "loop_samples_per_s": (steps - 1) * batch / max(1e-9, steady),
            "waiting_for_data": s["waiting_for_data"],  # of the whole run's time
            "saving_checkpoints": s["saving_checkpoints"],
            "first_step_s": s["first_step_s"],
            "steps": steps,
            "batch": batch,
        }
    return out
