"""The one training loop, the same for every network of the registry: AdamW with a
warm-up and cosine schedule, checkpoints, exact resume, logging, DistributedDataParallel.

Networks are trained in registry order, each after the networks it ``needs``. Batches
depend only on (seed, network, step), so a run resumed from its last checkpoint ends
exactly where an uninterrupted one does.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.distributed as dist
from torch.utils.data import DataLoader
from tqdm import tqdm

from multigrasp import __version__, compat
from multigrasp.conventions import CERTAINTY_THRESHOLD, HAND_BACKGROUND_MM
from multigrasp.data.dataset import load_arrays
from multigrasp.data.format import dataset_provenance
from multigrasp.files import atomic_write_json, read_json
from multigrasp.models.io import load_model_dir, save_model_dir
from multigrasp.models.normalise import InputNorm
from multigrasp.models.registry import NETWORKS
from multigrasp.training.checkpoint import exists, load_checkpoint, save_checkpoint
from multigrasp.training.config import TrainConfig, TrainingError
from multigrasp.training.data import StepBatches, TrainItems, collate
from multigrasp.training.log import RunLog
from multigrasp.training.stages import STAGES, Stage
from multigrasp.viz import loss_figure

log = logging.getLogger(__name__)


def _lr(cfg: TrainConfig, step: int, total: int) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    t = (step - cfg.warmup_steps) / max(1, total - cfg.warmup_steps)
    return cfg.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(t, 1.0))))


def _device(name: str) -> torch.device:
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise TrainingError("--device cuda asked for, but no CUDA device is available")
    if name not in ("cpu", "cuda"):
        raise TrainingError(f"--device must be auto, cpu or cuda, not {name!r}")
    if name == "cuda" and dist.is_initialized():
        return torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    return torch.device(name)


@functools.cache
def _cpu_flags() -> frozenset:
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:  # not Linux: no flags known
        return frozenset()
    flags = (line.split() for line in text.splitlines() if line.startswith("flags"))
    return frozenset(w for words in flags for w in words)


def precision(name: str, device: torch.device) -> str:
    """``--precision`` resolved: ``auto`` is bf16 on a GPU that computes it and on a CPU
    with AVX-512 BF16 or AMX instructions, where it trains 1.3-1.8 x faster with the same
    loss curve (docs/training.md); else fp32, as bf16 emulated is slower than fp32."""
    if name != "auto":
        return name
    if device.type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    return "bf16" if _cpu_flags() & {"avx512_bf16", "amx_bf16"} else "fp32"


def _dist_setup():
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    if dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


@dataclass
class _Run:
    """What every network of one training call shares."""

    cfg: TrainConfig
    items: TrainItems
    device: torch.device
    rank: int
    world: int
    dir: Path
    log: RunLog
    resume: bool
    progress: bool
    stop_after: int | None
    init_nets: dict | None  # the networks of --init, loaded once

    @property
    def ckpt_dir(self) -> Path:
        return self.dir / "checkpoints"


def _check_run_dir(cfg: TrainConfig, run: Path, resume: bool) -> None:
    """Refuse to start over an existing run, or to resume one with other settings."""
    cfg_path = run / "config.json"
    if not cfg_path.exists():
        return
    if not resume:
        raise TrainingError(
            f"{run} already holds a run; pass --resume to continue it or choose a new --out"
        )
    old = read_json(cfg_path, TrainingError)
    if not isinstance(old, dict):
        raise TrainingError(f"{cfg_path}: expected a JSON object of settings")
    old = {**TrainConfig.defaults(), **compat.TRAIN_CONFIG, **old}  # keys added since
    new = cfg.to_dict()
    # the device and the data workers may change between sittings (the batches do not
    # depend on them), and a moved run directory is the same run
    free = {"device", "out", "workers"}
    differ = sorted(k for k in {*old, *new} - free if old.get(k) != new.get(k))
    if differ:
        raise TrainingError(
            f"{run} was started with other settings ({', '.join(differ)}: "
            + "; ".join(f"{k} {old.get(k)!r} then, {new.get(k)!r} now" for k in differ[:3])
            + "); resume with the same ones or choose a new --out"
        )


def train(
    cfg: TrainConfig,
    only: str | None = None,
    resume: bool = False,
    progress: bool = True,
    stop_after: int | None = None,
) -> dict:
    """Train every network of the registry (or ``only`` one); returns a summary dict.

    ``stop_after`` ends this call after that many steps (with a checkpoint), so a long
    training can run in sittings: call again with ``resume=True``.
    """
    if only is not None and only not in NETWORKS:
        raise TrainingError(f"--only must be one of {tuple(NETWORKS)}, not {only!r}")
    rank, world = _dist_setup()
    device = _device(cfg.device)
    run_dir = Path(cfg.out)
    if rank == 0:
        _check_run_dir(cfg, run_dir, resume)
        (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
        atomic_write_json(run_dir / "config.json", cfg.to_dict())
    if world > 1:
        dist.barrier()
    items = TrainItems.of(cfg, load_arrays(cfg.data))
    run = _Run(
        cfg,
        items,
        device,
        rank,
        world,
        run_dir,
        RunLog(run_dir, enabled=rank == 0),
        resume,
        progress,
        stop_after,
        load_model_dir(cfg.init, "cpu")[0] if cfg.init else None,
    )
    summary: dict = {"stages": {}}
    try:
        for si, (name, spec) in enumerate(NETWORKS.items()):
            if only not in (None, name):
                continue
            upstream = {n: _trained(run, n) for n in spec.needs}
            if resume and exists(run.ckpt_dir / f"{name}-final"):
                summary["stages"][name] = "already trained"
                continue
            summary["stages"][name] = _train_network(run, name, si, upstream)
            if summary["stages"][name]["stopped_early"]:
                break
    finally:
        run.log.close()
    summary["rank"], summary["world"] = rank, world
    if rank == 0:
        summary["model"] = _write_model(cfg, run_dir, items.norm)
        if (run_dir / "log.csv").exists():
            loss_figure(run_dir / "log.csv", run_dir / "loss.png")
    if world > 1:
        dist.barrier()
    return summary


def _trained(run: _Run, name: str) -> torch.nn.Module:
    """The final weights of an earlier network of this run (or, where this run has not
    trained it, of the --init model), in eval mode."""
    path = run.ckpt_dir / f"{name}-final"
    if not exists(path) and run.init_nets is not None and name in run.init_nets:
        return run.init_nets[name].to(run.device).eval()
    net = NETWORKS[name].build(run.cfg.network(name)).to(run.device)
    if not exists(path):
        raise TrainingError(
            f"training needs the trained {name} network: run --only {name} first (no {path})"
        )
    load_checkpoint(path, net, None, run.device)
    return net.eval()


def _train_network(run: _Run, name: str, si: int, upstream: dict) -> dict:
    """Train one network for its steps (from its last checkpoint when resuming)."""
    cfg, device = run.cfg, run.device
    torch.manual_seed(cfg.seed * 10 + si)
    net = NETWORKS[name].build(cfg.network(name)).to(device)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    items = run.items.for_stage(STAGES[name])
    stage: Stage = STAGES[name](cfg, items, upstream, device, items.norm)
    total = cfg.steps(name)
    last = run.ckpt_dir / f"{name}-last"
    start, began = _starting_point(run, name, net, opt, stage, last)
    model = net
    if run.world > 1:
        model = torch.nn.parallel.DistributedDataParallel(
            net, device_ids=[device.index] if device.type == "cuda" else None
        )
    stop = total if run.stop_after is None else min(total, start + run.stop_after)
    sampler = StepBatches(
        len(items), cfg.batch_size, cfg.seed, si, start, stop, run.rank, run.world
    )
    loader = DataLoader(
        items,
        batch_sampler=sampler,
        collate_fn=collate,
        num_workers=cfg.workers,
        persistent_workers=False,
        pin_memory=device.type == "cuda",
    )
    t0 = time.perf_counter()
    waited, saving, first = _steps(run, name, model, opt, stage, loader, (start, stop, total), last)
    done = stop == total
    if run.rank == 0 and done:
        t_save = time.perf_counter()
        save_checkpoint(
            run.ckpt_dir / f"{name}-final", net, opt, total, {"stage": name, **stage.state()}
        )
        saving += time.perf_counter() - t_save
    digest = hashlib.sha256()
    for p in net.parameters():
        digest.update(p.detach().cpu().numpy().tobytes())
    seconds = time.perf_counter() - t0
    return {
        "steps": stop,
        "resumed_from": start,
        "began": began,
        "stopped_early": not done,
        "weights_sha256": digest.hexdigest(),
        "seconds": seconds,
        "samples_per_s": (stop - start) * cfg.batch_size / max(seconds, 1e-9),
        "precision": precision(cfg.precision, run.device),
        # the shares of the time spent waiting for batches (what a faster loader could
        # win at most) and writing checkpoints; the rest is the steps and logging
        "waiting_for_data": waited / max(seconds, 1e-9),
        "saving_checkpoints": saving / max(seconds, 1e-9),
        "first_step_s": first,
        **stage.summary(),
    }


def _starting_point(run: _Run, name: str, net, opt, stage: Stage, last) -> tuple[int, str]:
    """-> (first step, how it began): its last checkpoint when resuming, else the
    --init model's weights where they fit, else from scratch."""
    init_net = (run.init_nets or {}).get(name)
    if run.resume and exists(last):
        meta = load_checkpoint(last, net, opt, run.device)
        stage.load_state(meta)
        run.log.truncate(name, meta["step"])
        return meta["step"], f"resumed at step {meta['step']}"
    if init_net is None:
        return 0, "from scratch"
    if not _same_weights(init_net, net):
        return 0, f"from scratch: its config differs from the --init model's {name} network"
    began = "from the --init model's weights"  # a config that changes no weight may differ
    if init_net.cfg.to_dict() != net.cfg.to_dict():
        began += f" (its config differs: {_config_change(init_net, net)})"
    net.load_state_dict(init_net.state_dict())
    return 0, began


def _steps(run: _Run, name: str, model, opt, stage: Stage, loader, span, last):
    """The steps ``span`` = (first, stop, total) of one network: loss, update, log,
    checkpoint. -> the seconds spent waiting for the loader's batches, saving, and until
    the first step was done (its batch, and the kernels' first-call set-up)."""
    cfg, device = run.cfg, run.device
    net = model.module if run.world > 1 else model
    start, stop, total = span
    bar = tqdm(
        total=total,
        initial=start,
        desc=f"train {name}",
        unit="step",
        disable=not run.progress or run.rank != 0,
    )
    stage.begin(run.rank == 0, run.dir)
    acc: dict[str, float] = {}
    n_acc, t0, waited, saving, first = 0, time.perf_counter(), 0.0, 0.0, 0.0
    bf16 = precision(cfg.precision, device) == "bf16"
    net.train()
    batches = iter(loader)
    for step in range(start, stop):
        asked = time.perf_counter()
        batch = {k: v.to(device, non_blocking=True) for k, v in next(batches).items()}
        waited += time.perf_counter() - asked
        for g in opt.param_groups:
            g["lr"] = _lr(cfg, step, total)
        with torch.autocast(device.type, torch.bfloat16, enabled=bf16):
            loss, terms = stage.loss(model, batch, step)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if not torch.isfinite(loss):
            kept = f"its last checkpoint, {last}, is kept" if exists(last) else "no checkpoint yet"
            raise TrainingError(
                f"the {name} loss became {loss.detach().item()} at step {step}; the run "
                f"stopped ({kept}): check the data (multigrasp show), or train again with a "
                "lower --lr in a new --out"
            )
        for k, v in {"loss": loss, **terms}.items():
            acc[k] = acc.get(k, 0.0) + float(v.detach() if torch.is_tensor(v) else v)
        n_acc += 1
        if step == start:
            first = time.perf_counter() - t0
        bar.update(1)
        if (step + 1) % cfg.log_every == 0 or step + 1 == total:
            values = stage.window({k: v / n_acc for k, v in acc.items()})
            values["lr"] = opt.param_groups[0]["lr"]
            values["seconds"] = time.perf_counter() - t0
            bar.set_postfix(loss=f"{values['loss']:.4g}")
            run.log.row(name, step + 1, values)
            acc, n_acc = {}, 0
        if run.rank == 0 and ((step + 1) % cfg.checkpoint_every == 0 or step + 1 in (stop, total)):
            t_save = time.perf_counter()
            save_checkpoint(last, net, opt, step + 1, {"stage": name, **stage.state()})
            saving += time.perf_counter() - t_save
    bar.close()
    return waited, saving, first


def _same_weights(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    """Whether ``a``'s weights fit ``b`` (the same names and shapes)."""
    sa, sb = a.state_dict(), b.state_dict()
    return sa.keys() == sb.keys() and all(sa[k].shape == sb[k].shape for k in sa)


def _config_change(a: torch.nn.Module, b: torch.nn.Module) -> str:
    ca, cb = a.cfg.to_dict(), b.cfg.to_dict()
    return ", ".join(f"{k} {ca.get(k)} -> {cb.get(k)}" for k in cb if ca.get(k) != cb.get(k))


def _write_model(cfg: TrainConfig, run: Path, norm: InputNorm) -> str | None:
    """The model directory RUN/model, once every required network has its final
    checkpoint (or comes unchanged from the --init model, after --only)."""
    init = load_model_dir(cfg.init, "cpu") if cfg.init else ({}, {})
    nets, copied = {}, []
    for n, spec in NETWORKS.items():
        path = run / "checkpoints" / f"{n}-final"
        if exists(path):
            nets[n] = spec.build(cfg.network(n))
            load_checkpoint(path, nets[n], None, "cpu")
        elif n in init[0]:
            nets[n] = init[0][n]
            copied.append(n)
        elif not spec.optional:
            return None
    channels = run / "certainty_channels.json"
    info = {
        "norm": norm.to_dict(),
        "channels": cfg.position["channels"],
        # a certainty network taken over unchanged keeps the threshold chosen for it
        "certainty_threshold": init[1]["certainty_threshold"]
        if "certainty" in copied
        else CERTAINTY_THRESHOLD,
        **({"copied_from_init": copied} if copied else {}),
        **(
            {  # where the copied networks came from: the --init model's own record
                "init_model": {
                    k: init[1][k]
                    for k in ("data", "training", "commands", "init_model")
                    if k in init[1]
                }
            }
            if copied
            else {}
        ),
        "hand_background_mm": HAND_BACKGROUND_MM,
        **dataset_provenance(cfg.data),
        "training": cfg.to_dict(),
        "seed": cfg.seed,
        **(
            {"certainty_channels": read_json(channels, TrainingError)}
            if cfg.certainty_labels == "per_type"
            else {}
        ),
        "trained_with": f"multigrasp {__version__}, torch {torch.__version__}",
    }
    return str(save_model_dir(run / "model", nets, info))


__all__ = ["TrainConfig", "train"]
