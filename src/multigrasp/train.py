"""Training (the paper's Fig. 2 and Fig. 5): phi with Eq. 1-2, then psi with Eq. 3 on
(x, phi(x)^k) and Phi with Eq. 4 on every channel of the trained phi.

A run directory holds checkpoints (safetensors + JSON, written atomically), a CSV log,
TensorBoard scalars, the loss figure and, once all three networks are trained, the
model directory ``RUN/model``. Batches depend only on (seed, stage, step), so a run
resumed from its last checkpoint ends exactly where an uninterrupted one does.
Under ``torchrun`` it trains with DistributedDataParallel, each rank taking its slice
of every global batch.
"""

from __future__ import annotations

import csv
import hashlib
import json
import logging
import math
import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from safetensors.torch import load_file
from torch.utils.data import DataLoader, Dataset, Sampler

from multigrasp import __version__
from multigrasp.conventions import CERTAINTY_THRESHOLD, HAND_BACKGROUND_MM
from multigrasp.data.dataset import GraspDataset, load_arrays
from multigrasp.data.format import atomic_write_bytes, atomic_write_json
from multigrasp.losses import (
    certainty_loss,
    hand_loss,
    position_loss,
    position_terms,
    relaxed_term1,
    relaxed_wta_weights,
    select_channel,
)
from multigrasp.models.certainty import CertaintyConfig
from multigrasp.models.hand import HandConfig
from multigrasp.models.io import build, load_model_dir, save_model_dir, state_bytes
from multigrasp.models.normalise import InputNorm, normalise
from multigrasp.models.position import PositionConfig

log = logging.getLogger(__name__)
STAGES = ("position", "hand", "certainty")


@dataclass
class TrainConfig:
    """Everything that determines a training run (saved in RUN/config.json)."""

    data: str
    out: str
    position_steps: int = 6000
    hand_steps: int = 4000
    certainty_steps: int = 3000
    batch_size: int = 64  # global batch (split over ranks under torchrun)
    lr: float = 2e-3  # AdamW peak learning rate
    weight_decay: float = 1e-4
    warmup_steps: int = 200  # linear learning-rate warm-up, then cosine decay to 5 %
    seed: int = 0
    init: str | None = None  # a model directory whose weights each network starts from
    device: str = "auto"  # auto | cpu | cuda
    workers: int = 2  # data-loading processes
    checkpoint_every: int = 500
    log_every: int = 25
    augment: bool = True  # paper Sec. 3.2 augmentation of training samples
    # Eq. 1 and 2
    w: float = 1.0  # weight of Eq. 1's second term (the paper: 1)
    eps: float = 1e-6
    binary_threshold: float = 0.5  # Binary() of Eq. 2
    wta_warmup_steps: int = 1000  # w = 0 for these first steps: the channels become
    # distinct by Eq. 2 alone before the second term acts (shared/notes/eq1-behaviour.md)
    relaxed_wta: float = 0.0  # > 0: relaxed winner-take-all epsilon (not the paper's rule)
    # Eq. 3
    teacher_forcing: bool = False  # psi sees the true heatmap instead of phi(x)^k
    # Eq. 4
    certainty_tol_px: float = 2.0  # a channel is graspable if its peak is this close
    certainty_extra: bool = True  # also train on true afforded / look-alike heatmaps
    certainty_shift_px: int = 0  # > 0: also train Phi on phi's channels moved by up to
    # this many pixels, labelled by where their peak lands: negatives beside the object
    # and off its parts that phi itself rarely makes on the training types
    certainty_labels: str = "auto"  # auto: y = 1 where a channel's peak is near an
    # afforded place; per_type: the paper's Sec. 2.3 rule, y = 1 for the channels chosen
    # in advance for the object's family (per_type_channels)
    norm: dict = field(default_factory=lambda: InputNorm().to_dict())
    position: dict = field(default_factory=lambda: PositionConfig().to_dict())
    hand: dict = field(default_factory=lambda: HandConfig().to_dict())
    certainty: dict = field(default_factory=lambda: CertaintyConfig().to_dict())

    def steps(self, stage: str) -> int:
        return getattr(self, f"{stage}_steps")


# ------------------------------------------------------------------- data


class TrainItems(Dataset):
    """Observations as network-ready arrays; items are addressed by (index, epoch)."""

    def __init__(self, ds: GraspDataset, norm: InputNorm):
        self.ds, self.norm = ds, norm
        self.families = sorted({t["family"] for t in ds.info["object_types"]})
        self.family_of_type = np.array(
            [self.families.index(t["family"]) for t in ds.info["object_types"]], np.int64
        )

    def __len__(self) -> int:
        return len(self.ds)

    def __getitem__(self, key):
        i, epoch = key
        self.ds.set_epoch(epoch)
        s = self.ds[i]
        x, ref = normalise(s["depth_mm"], self.norm)
        return {
            "x": x[None],
            "ref_mm": np.float32(ref),
            "heatmap": s["heatmap"],
            "hand_mask": s["hand_mask"],
            "hand_depth_mm": s["hand_depth_mm"],
            "grasp_uv": s["grasp_uv"],
            "afforded_uv": np.nan_to_num(s["afforded_uv"], nan=-1e3),
            "afforded_ok": s["afforded_kind"] >= 0,
            "lookalike_uv": np.nan_to_num(s["lookalike_uv"], nan=-1e3),
            "lookalike_ok": s["lookalike_kind"] >= 0,
            "family": self.family_of_type[s["object_type"]],
        }


class StepBatches(Sampler):
    """Batches of (index, epoch) for steps [start, stop): each epoch is a permutation
    drawn from (seed, stage, epoch); a rank takes its slice of each global batch."""

    def __init__(self, n, batch, seed, stage, start, stop, rank=0, world=1):
        if n == 0:
            raise ValueError("no training observations in the dataset")
        self.n, self.batch = n, min(batch, n)
        self.seed, self.stage, self.start, self.stop = seed, stage, start, stop
        self.rank, self.world = rank, world
        self.per_epoch = max(1, n // self.batch)

    def __len__(self) -> int:
        return self.stop - self.start

    def __iter__(self):
        perm, perm_epoch = None, -1
        for step in range(self.start, self.stop):
            epoch, b = divmod(step, self.per_epoch)
            if epoch != perm_epoch:
                perm = np.random.default_rng([self.seed, self.stage, epoch]).permutation(self.n)
                perm_epoch = epoch
            idx = perm[b * self.batch : (b + 1) * self.batch]
            mine = np.array_split(idx, self.world)[self.rank]
            yield [(int(i), epoch) for i in mine]


def gaussian_heatmaps(uv: torch.Tensor, size: int, sigma: float = 2.0) -> torch.Tensor:
    """(B, N, 2) crop pixels -> (B, N, S, S) Gaussian heatmaps with peak 1."""
    g = torch.arange(size, dtype=uv.dtype, device=uv.device)
    gu = torch.exp(-0.5 * ((g - uv[..., 0:1]) / sigma) ** 2)
    gv = torch.exp(-0.5 * ((g - uv[..., 1:2]) / sigma) ** 2)
    return gv[..., :, None] * gu[..., None, :]


def heatmap_peaks(phi: torch.Tensor) -> torch.Tensor:
    """(B, C, S, S) -> (B, C, 2) pixel (u, v) of each channel's maximum."""
    S = phi.shape[-1]
    flat = phi.flatten(2).argmax(-1)
    return torch.stack([flat % S, flat // S], -1).to(phi.dtype)


def certainty_labels(peaks, afforded_uv, afforded_ok, tol_px: float) -> torch.Tensor:
    """1 where a channel's peak lies within ``tol_px`` of any afforded position (B, C)."""
    d = torch.linalg.norm(peaks[:, :, None] - afforded_uv[:, None], dim=-1)  # (B, C, A)
    d = torch.where(afforded_ok[:, None], d, torch.full_like(d, float("inf")))
    return (d.min(-1).values <= tol_px).float()


@torch.no_grad()
def per_type_channels(posnet, items: TrainItems, cfg, device, max_samples: int = 3000):
    """The paper's Sec. 2.3 choice made in advance: for each object family, the channels
    whose peak lands on an afforded place in at least half of its training images (at
    least the best one) -> (chosen: bool (families, C), hit rates (families, C), images
    per family), measured on an evenly spaced subsample."""
    idx = np.linspace(0, len(items) - 1, min(max_samples, len(items))).round().astype(int)
    batches = [[(int(i), 0) for i in idx[j : j + 64]] for j in range(0, len(idx), 64)]
    loader = DataLoader(items, batch_sampler=batches, num_workers=cfg.workers)
    C = cfg.position["channels"]
    hits = np.zeros((len(items.families), C))
    seen = np.zeros(len(items.families))
    for b in loader:
        phi = posnet(b["x"].to(device))
        y = certainty_labels(
            heatmap_peaks(phi),
            b["afforded_uv"].to(device),
            b["afforded_ok"].to(device),
            cfg.certainty_tol_px,
        ).cpu()
        f = b["family"].numpy()
        np.add.at(hits, f, y.numpy())
        np.add.at(seen, f, 1)
    rate = hits / np.maximum(seen, 1)[:, None]
    table = rate >= 0.5
    table[np.arange(len(rate)), rate.argmax(1)] = True
    table[seen == 0] = False  # a family without training images has no channel chosen
    return table, rate, seen


def shift_heatmaps(h: torch.Tensor, shift: torch.Tensor) -> torch.Tensor:
    """(N, S, S) maps moved by integer (du, dv) pixels (N, 2), zeros shifted in."""
    N, S, _ = h.shape
    g = torch.arange(S, device=h.device)
    su = g[None, :] - shift[:, 0:1]  # (N, S) source column of each output column
    sv = g[None, :] - shift[:, 1:2]
    ok = ((su >= 0) & (su < S))[:, None, :] & ((sv >= 0) & (sv < S))[:, :, None]
    rows = sv.clamp(0, S - 1)[:, :, None].expand(N, S, S)
    cols = su.clamp(0, S - 1)[:, None, :].expand(N, S, S)
    out = h[torch.arange(N, device=h.device)[:, None, None], rows, cols]
    return torch.where(ok, out, torch.zeros_like(out))


# ------------------------------------------------------------ checkpoints


def _flatten_optim(opt: torch.optim.Optimizer):
    sd = opt.state_dict()
    tensors = {f"optim.{pid}.{k}": v for pid, st in sd["state"].items() for k, v in st.items()}
    return tensors, sd["param_groups"]


def _unflatten_optim(tensors: dict, groups: list) -> dict:
    state: dict[int, dict] = {}
    for key, v in tensors.items():
        if key.startswith("optim."):
            _, pid, name = key.split(".", 2)
            state.setdefault(int(pid), {})[name] = v
    return {"state": state, "param_groups": groups}


def save_checkpoint(path: Path, model, opt, step: int, extra: dict) -> None:
    """Weights and optimiser state (safetensors) + step and counters (JSON), atomically."""
    tensors = {f"model.{k}": v for k, v in model.state_dict().items()}
    opt_t, groups = _flatten_optim(opt)
    tensors.update(opt_t)
    atomic_write_bytes(path.with_suffix(".safetensors"), state_bytes(tensors))
    atomic_write_json(path.with_suffix(".json"), {"step": step, "param_groups": groups, **extra})


def load_checkpoint(path: Path, model, opt, device) -> dict:
    tensors = load_file(str(path.with_suffix(".safetensors")), device=str(device))
    meta = json.loads(path.with_suffix(".json").read_text())
    model.load_state_dict({k[6:]: v for k, v in tensors.items() if k.startswith("model.")})
    if opt is not None:
        opt.load_state_dict(_unflatten_optim(tensors, meta["param_groups"]))
    return meta


# --------------------------------------------------------------- training


def _lr(cfg: TrainConfig, step: int, total: int) -> float:
    if step < cfg.warmup_steps:
        return cfg.lr * (step + 1) / cfg.warmup_steps
    t = (step - cfg.warmup_steps) / max(1, total - cfg.warmup_steps)
    return cfg.lr * (0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(t, 1.0))))


def _device(name: str) -> torch.device:
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("--device cuda asked for, but no CUDA device is available")
    if name not in ("cpu", "cuda"):
        raise ValueError(f"--device must be auto, cpu or cuda, not {name!r}")
    if name == "cuda" and dist.is_initialized():
        return torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    return torch.device(name)


def _position_step(cfg, net, batch, step):
    phi = net(batch["x"])
    y = batch["heatmap"]
    w = 0.0 if step < cfg.wta_warmup_steps else cfg.w
    if cfg.relaxed_wta > 0:
        k = select_channel(phi, y, cfg.binary_threshold)
        t1 = relaxed_term1(phi, y, relaxed_wta_weights(k, phi.shape[1], cfg.relaxed_wta))
        _, t2 = position_terms(phi, y, k, cfg.eps)
        loss = (t1 + w * t2).mean()
    else:
        loss, k, t1, t2 = position_loss(phi, y, w, cfg.eps, cfg.binary_threshold)
    C = phi.shape[1]
    wins = torch.bincount(k, minlength=C).float()
    peak = phi.detach().flatten(2).max(-1).values.mean(0)
    terms = {"term1": t1.mean().detach(), "term2": t2.mean().detach(), "w": torch.tensor(w)}
    terms.update({f"win_{i}": wins[i] for i in range(C)})
    terms.update({f"peak_{i}": peak[i] for i in range(C)})
    return loss, terms


def _hand_step(cfg, net, batch, posnet, norm: InputNorm):
    x = batch["x"]
    if cfg.teacher_forcing:
        heat = batch["heatmap"]
    else:
        with torch.no_grad():
            phi = posnet(x)
            k = select_channel(phi, batch["heatmap"], cfg.binary_threshold)
            heat = phi[torch.arange(len(k)), k]
    out = net(x, heat[:, None])
    ref = batch["ref_mm"][:, None, None]
    depth_mm = ref + norm.scale_mm * out["depth"]
    if "region_logit" not in out:  # Fig. 4 (c): one channel regresses every pixel
        y = batch["hand_depth_mm"]
        loss = ((depth_mm - y) / y).pow(2).flatten(1).mean(1).mean()
        return loss, {"depth": loss.detach()}
    loss, region, depth = hand_loss(
        out["region_logit"], depth_mm, batch["hand_mask"], batch["hand_depth_mm"]
    )
    return loss, {"region": region.mean(), "depth": depth.mean()}


def _certainty_step(cfg, net, batch, posnet, table=None, step=0):
    x = batch["x"]
    with torch.no_grad():
        phi = posnet(x)  # (B, C, S, S)
    B, C, S, _ = phi.shape
    xs = x.repeat_interleave(C, 0)

    def on_afforded(maps):  # (B, C, S, S) -> 1 where a map's peak is on an afforded place
        return certainty_labels(
            heatmap_peaks(maps), batch["afforded_uv"], batch["afforded_ok"], cfg.certainty_tol_px
        )

    def logits_of(maps):  # Phi on every map of (B, C, S, S) -> (B, C)
        return net(xs, maps.reshape(B * C, 1, S, S)).reshape(B, C)

    # the paper's rule: the family's chosen channels; else where each peak lies
    labels = table[batch["family"]].float() if table is not None else on_afforded(phi)
    logits = logits_of(phi)
    loss = certainty_loss(logits, labels)  # Eq. 4 over the C channels
    terms = {"eq4": loss.detach(), "positive_rate": labels.mean()}
    if cfg.certainty_extra:
        uv = torch.cat([batch["afforded_uv"], batch["lookalike_uv"]], 1)
        ok = torch.cat([batch["afforded_ok"], batch["lookalike_ok"]], 1)
        lab = torch.cat(
            [torch.ones_like(batch["afforded_ok"]), torch.zeros_like(batch["lookalike_ok"])], 1
        ).float()
        heats = gaussian_heatmaps(uv, S)
        n = uv.shape[1]
        sel = ok.flatten()
        extra = net(x.repeat_interleave(n, 0)[sel], heats.reshape(B * n, 1, S, S)[sel])
        bce = torch.nn.functional.binary_cross_entropy_with_logits(extra, lab.flatten()[sel])
        terms["extra"] = bce.detach()
        loss = loss + bce
    if cfg.certainty_shift_px > 0:
        gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + step)  # exact on resume
        m = cfg.certainty_shift_px
        shift = torch.randint(-m, m + 1, (B * C, 2), generator=gen).to(x.device)
        moved = shift_heatmaps(phi.reshape(B * C, S, S), shift).reshape(B, C, S, S)
        lab = on_afforded(moved)
        bce = torch.nn.functional.binary_cross_entropy_with_logits(logits_of(moved), lab)
        terms["shifted"], terms["shifted_positive_rate"] = bce.detach(), lab.mean()
        loss = loss + bce
    acc = ((logits > 0).float() == labels).float().mean()
    terms["accuracy"] = acc
    return loss, terms


class _Logger:
    """CSV rows (every term), TensorBoard scalars; rank 0 only."""

    def __init__(self, run: Path, enabled: bool):
        self.enabled = enabled
        self.path = run / "log.csv"
        self.tb = None
        self.rows: list[dict] = []  # read once; the file is rewritten as stages add columns
        if enabled:
            from torch.utils.tensorboard import SummaryWriter

            self.tb = SummaryWriter(str(run / "tensorboard"))
            if self.path.exists():
                self.rows = list(csv.DictReader(self.path.open()))

    def truncate(self, stage: str, step: int) -> None:
        """Drop rows of ``stage`` beyond ``step`` (logged after the checkpoint we resume)."""
        if not self.enabled:
            return
        self.rows = [r for r in self.rows if not (r["stage"] == stage and int(r["step"]) > step)]
        self._write()

    def _write(self):
        rows = self.rows
        keys = sorted({k for r in rows for k in r}, key=lambda k: (k not in ("stage", "step"), k))
        with self.path.open("w", newline="") as f:
            wr = csv.DictWriter(f, keys)
            wr.writeheader()
            wr.writerows(rows)

    def row(self, stage: str, step: int, values: dict) -> None:
        if not self.enabled:
            return
        self.rows.append(
            {"stage": stage, "step": step, **{k: f"{v:.6g}" for k, v in values.items()}}
        )
        self._write()
        for k, v in values.items():
            self.tb.add_scalar(f"{stage}/{k}", v, step)
        self.tb.flush()

    def close(self):
        if self.tb is not None:
            self.tb.close()


def _dist_setup():
    if int(os.environ.get("WORLD_SIZE", "1")) > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    if dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def dataset_hash(root: Path) -> str:
    """sha256 over dataset.json and every shard's bytes."""
    h = hashlib.sha256((root / "dataset.json").read_bytes())
    for p in sorted((root / "shards").glob("shard-*.npz")):
        h.update(p.read_bytes())
    return h.hexdigest()


def train(
    cfg: TrainConfig,
    only: str | None = None,
    resume: bool = False,
    progress: bool = True,
    stop_after: int | None = None,
) -> dict:
    """Train the networks of ``STAGES`` (or ``only`` one); returns a summary dict.

    ``stop_after`` ends this call after that many steps (with a checkpoint), so a long
    training can run in sittings: call again with ``resume=True``.
    """
    if only is not None and only not in STAGES:
        raise ValueError(f"--only must be one of {STAGES}, not {only!r}")
    if cfg.certainty_labels not in ("auto", "per_type"):
        raise ValueError(f"certainty_labels must be auto or per_type, not {cfg.certainty_labels!r}")
    rank, world = _dist_setup()
    device = _device(cfg.device)
    run = Path(cfg.out)
    ckpt_dir = run / "checkpoints"
    cfg_path = run / "config.json"
    if rank == 0:
        if cfg_path.exists():
            old = json.loads(cfg_path.read_text())
            if not resume:
                raise ValueError(
                    f"{run} already holds a run; pass --resume to continue it or choose a new --out"
                )
            old = {**asdict(TrainConfig(data="", out="")), **old}  # keys added since
            if {k: v for k, v in old.items() if k != "device"} != {
                k: v for k, v in asdict(cfg).items() if k != "device"
            }:
                raise ValueError(
                    f"{run} was started with other settings; resume with the "
                    "same ones or choose a new --out"
                )
        ckpt_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_json(cfg_path, asdict(cfg))
    if world > 1:
        dist.barrier()
    norm = InputNorm(**cfg.norm)
    arrays = load_arrays(cfg.data)
    ds = GraspDataset(cfg.data, "training", augment=cfg.augment, seed=cfg.seed, arrays=arrays)
    items = TrainItems(ds, norm)
    logger = _Logger(run, enabled=rank == 0)
    summary: dict = {"stages": {}}
    stages = [only] if only else list(STAGES)
    posnet = None
    init_nets = load_model_dir(cfg.init, "cpu")[0] if cfg.init else None
    try:
        for si, stage in enumerate(STAGES):
            final = ckpt_dir / f"{stage}-final"
            if stage not in stages:
                continue
            if stage != "position":
                posnet = build("position", cfg.position).to(device)
                if not (ckpt_dir / "position-final.safetensors").exists():
                    raise ValueError(
                        f"training {stage} needs the trained position network: "
                        f"run --only position first (no {ckpt_dir}/position-final)"
                    )
                load_checkpoint(ckpt_dir / "position-final", posnet, None, device)
                posnet.eval()
            if final.with_suffix(".safetensors").exists() and resume:
                summary["stages"][stage] = "already trained"
                continue
            ctx = _Context(
                cfg,
                items,
                posnet,
                norm,
                device,
                rank,
                world,
                ckpt_dir,
                logger,
                resume,
                progress,
                stop_after,
                init_nets,
            )
            summary["stages"][stage] = _train_stage(ctx, stage, si)
            if summary["stages"][stage]["stopped_early"]:
                break
    finally:
        logger.close()
    summary["rank"], summary["world"] = rank, world
    if rank == 0:
        summary["model"] = _write_model(cfg, run, ckpt_dir, norm, device)
        if (run / "log.csv").exists():
            from multigrasp.viz import loss_figure

            loss_figure(run / "log.csv", run / "loss.png")
    if world > 1:
        dist.barrier()
    return summary


@dataclass
class _Context:
    """What every stage of one training call shares."""

    cfg: TrainConfig
    items: TrainItems
    posnet: torch.nn.Module | None
    norm: InputNorm
    device: torch.device
    rank: int
    world: int
    ckpt_dir: Path
    logger: _Logger
    resume: bool
    progress: bool
    stop_after: int | None
    init_nets: dict | None  # the networks of --init, loaded once


def _train_stage(ctx: _Context, stage: str, si: int) -> dict:
    """Train one network for its steps (from its last checkpoint when resuming)."""
    cfg, items, posnet, norm, device = ctx.cfg, ctx.items, ctx.posnet, ctx.norm, ctx.device
    rank, world, ckpt_dir, logger = ctx.rank, ctx.world, ctx.ckpt_dir, ctx.logger
    resume, progress, stop_after = ctx.resume, ctx.progress, ctx.stop_after
    torch.manual_seed(cfg.seed * 10 + si)
    net = build(stage, getattr(cfg, stage)).to(device)
    opt = torch.optim.AdamW(net.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    total = cfg.steps(stage)
    ckpt = ckpt_dir / f"{stage}-last"
    start, wins = 0, None
    if resume and ckpt.with_suffix(".json").exists():
        meta = load_checkpoint(ckpt, net, opt, device)
        start, wins = meta["step"], meta.get("wins")
        logger.truncate(stage, start)
    elif ctx.init_nets is not None:  # fine-tuning: start from the given model's network
        try:
            net.load_state_dict(ctx.init_nets[stage].state_dict())
        except RuntimeError as e:
            raise ValueError(
                f"--init {cfg.init}: its {stage} network has another architecture ({e})"
            ) from e
    model = net
    if world > 1:
        model = torch.nn.parallel.DistributedDataParallel(
            net, device_ids=[device.index] if device.type == "cuda" else None
        )
    stop = total if stop_after is None else min(total, start + stop_after)
    sampler = StepBatches(len(items), cfg.batch_size, cfg.seed, si, start, stop, rank, world)
    loader = DataLoader(
        items,
        batch_sampler=sampler,
        num_workers=cfg.workers,
        persistent_workers=False,
        pin_memory=device.type == "cuda",
    )
    from tqdm import tqdm

    bar = tqdm(
        total=total,
        initial=start,
        desc=f"train {stage}",
        unit="step",
        disable=not progress or rank != 0,
    )
    C = cfg.position["channels"]
    wins = np.array(wins if wins is not None else [0] * C, dtype=np.int64)
    table = None
    if stage == "certainty" and cfg.certainty_labels == "per_type":
        chosen, rate, seen = per_type_channels(posnet, items, cfg, device)
        table = torch.from_numpy(chosen).to(device)
        if rank == 0:
            atomic_write_json(
                ckpt_dir.parent / "certainty_channels.json",
                {
                    f: {
                        "channels": np.nonzero(chosen[i])[0].tolist(),
                        "hit_rate": rate[i].tolist(),
                        "images": int(seen[i]),
                    }
                    for i, f in enumerate(items.families)
                },
            )
    acc: dict[str, float] = {}
    n_acc, t0, step = 0, time.perf_counter(), start
    net.train()
    for step, batch in enumerate(loader, start=start):
        batch = {k: v.to(device, non_blocking=True) for k, v in batch.items()}
        for g in opt.param_groups:
            g["lr"] = _lr(cfg, step, total)
        if stage == "position":
            loss, terms = _position_step(cfg, model, batch, step)
            wins += np.array([int(terms[f"win_{i}"]) for i in range(C)])
        elif stage == "hand":
            loss, terms = _hand_step(cfg, model, batch, posnet, norm)
        else:
            loss, terms = _certainty_step(cfg, model, batch, posnet, table, step)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if not torch.isfinite(loss):
            raise FloatingPointError(f"{stage} loss became {float(loss)} at step {step}")
        for k, v in {"loss": loss, **terms}.items():
            acc[k] = acc.get(k, 0.0) + float(v.detach() if torch.is_tensor(v) else v)
        n_acc += 1
        bar.update(1)
        if (step + 1) % cfg.log_every == 0 or step + 1 == total:
            values = {k: v / n_acc for k, v in acc.items()}
            if stage == "position":  # win rate of each channel in this window
                n = sum(values[f"win_{i}"] for i in range(C))
                for i in range(C):
                    values[f"win_rate_{i}"] = values.pop(f"win_{i}") / max(n, 1e-9)
            values["lr"] = opt.param_groups[0]["lr"]
            values["seconds"] = time.perf_counter() - t0
            bar.set_postfix(loss=f"{values['loss']:.4g}")
            logger.row(stage, step + 1, values)
            acc, n_acc = {}, 0
        if rank == 0 and ((step + 1) % cfg.checkpoint_every == 0 or step + 1 in (stop, total)):
            save_checkpoint(ckpt, net, opt, step + 1, {"stage": stage, "wins": wins.tolist()})
    bar.close()
    done = stop == total
    if rank == 0 and done:
        save_checkpoint(
            ckpt_dir / f"{stage}-final", net, opt, total, {"stage": stage, "wins": wins.tolist()}
        )
    digest = hashlib.sha256()
    for p in net.parameters():
        digest.update(p.detach().cpu().numpy().tobytes())
    out = {
        "steps": stop,
        "resumed_from": start,
        "stopped_early": not done,
        "weights_sha256": digest.hexdigest(),
        "seconds": time.perf_counter() - t0,
        "samples_per_s": (stop - start) * cfg.batch_size / max(time.perf_counter() - t0, 1e-9),
    }
    if stage == "position":
        out["wins"] = wins.tolist()
        dead = [i for i, w in enumerate(wins) if w == 0]
        if dead:
            log.warning("position channel(s) %s never won Eq. 2: they learn nothing", dead)
            out["dead_channels"] = dead
    return out


def _write_model(cfg, run: Path, ckpt_dir: Path, norm: InputNorm, device) -> str | None:
    if not all((ckpt_dir / f"{s}-final.safetensors").exists() for s in STAGES):
        return None
    nets = {}
    for s in STAGES:
        net = build(s, getattr(cfg, s))
        load_checkpoint(ckpt_dir / f"{s}-final", net, None, "cpu")
        nets[s] = net
    root = Path(cfg.data)
    summary_path = root / "summary.json"
    info = {
        "norm": norm.to_dict(),
        "channels": cfg.position["channels"],
        "certainty_threshold": CERTAINTY_THRESHOLD,
        "hand_background_mm": HAND_BACKGROUND_MM,
        "dataset_config": json.loads((root / "dataset.json").read_text())["config"],
        "data": {
            "path": str(root),
            "sha256": dataset_hash(root),
            "summary": json.loads(summary_path.read_text()) if summary_path.exists() else None,
        },
        "training": asdict(cfg),
        "seed": cfg.seed,
        **(
            {"certainty_channels": json.loads((run / "certainty_channels.json").read_text())}
            if cfg.certainty_labels == "per_type"
            else {}
        ),
        "trained_with": f"multigrasp {__version__}, torch {torch.__version__}",
    }
    return str(save_model_dir(run / "model", nets, info))
