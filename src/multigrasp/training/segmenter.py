"""Training the object splitter (``frames.segmenter``) on rendered cluttered tables.

``render_tables`` draws tables of 2-6 upright vessels of the training types as the
clutter benchmark does (``synth.scene.clutter_table``: touching or a few cm apart, the
Kinect v2 model with its noise, 0.8-1.3 m, 30-60 degrees) and, if asked, mixed tables
(``synth.tables.mixed_table``: vessels also lying and stacked, flat utensils, boxes and
bottles, seen from 0.6-1.4 m at up to 85 degrees). Each chunk of tables is one ``.npz``
(depth in mm, instances, the fitted table), written atomically: an interrupted run
resumes at the first missing chunk. ``train_segmenter`` trains on random ``CROP``-cell
crops of their grids: binary cross-entropy on the valid cells, a smooth L1 loss on the
offsets of the cells of an object, AdamW with a cosine learning rate; checkpoints every
``checkpoint_every`` steps, from which a run resumes (the crops after a resume come
from a new random stream, so a resumed run does not end bit for bit as an
uninterrupted one would).
"""

from __future__ import annotations

import io
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F
from tqdm import tqdm

from multigrasp.camera import PRESETS
from multigrasp.errors import MultigraspError
from multigrasp.files import atomic_write_bytes
from multigrasp.frames.segmenter import frame_grid, targets
from multigrasp.frames.support import fit_table
from multigrasp.models.segmenter import (
    SegmenterConfig,
    SegmenterNet,
    read_segmenter,
    save_segmenter,
)
from multigrasp.synth.catalogue import DEFAULT_VAL_TYPES, FIXED_TYPES
from multigrasp.synth.generate import worker_pool
from multigrasp.synth.scene import clutter_table, render_meshes, render_placed
from multigrasp.synth.tables import mixed_table
from multigrasp.training import checkpoint

CHUNK = 50  # tables per file
CROP = 112  # cells (45 cm at GRID_MM), rounded up to a multiple of the network's stride
CROP_JITTER = 24  # cells the crop's centre moves off a random object cell
OFFSET_BETA = 0.1  # smooth L1's switch point, in OFFSET_UNIT cells
WARMUP = 100


def _table(rng: np.random.Generator, types, mixed: bool):
    """One rendered table: (depth uint16 mm, intrinsics, instances)."""
    if not mixed:
        objects, poses, view = clutter_table(rng, types)
        r = np.random.default_rng(int(rng.integers(1 << 30)))
        d, K, _, _, i = render_placed(objects, poses, r, "kinect_v2", True, *view)
        return d, K, i
    meshes, view = mixed_table(rng, types)
    lo = np.min([m.bounds[0] for m in meshes], axis=0)
    hi = np.max([m.bounds[1] for m in meshes], axis=0)
    target = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.4 * hi[2]])
    d, K, _, i = render_meshes(dict(enumerate(meshes)), target, rng, "kinect_v2", True, *view)
    return d, K, i


def _render_chunk(job) -> None:
    """One chunk file of tables: ``job`` = (path, seed, start, count, mixed)."""

    path, seed, start, count, mixed = job
    types = [t for t in FIXED_TYPES if t not in DEFAULT_VAL_TYPES]
    rng = np.random.default_rng([seed, 4242 + mixed, start])
    depth, inst, planes = [], [], []
    for _ in range(count):
        d, K, i = _table(rng, types, mixed)
        plane = fit_table(d.astype(np.float32), K)
        depth.append(d)
        inst.append(i)
        planes.append(np.full(4, np.nan) if plane is None else np.r_[plane[0], plane[1]])
    buf = io.BytesIO()
    np.savez_compressed(buf, depth=np.stack(depth), inst=np.stack(inst), plane=np.stack(planes))
    atomic_write_bytes(path, buf.getvalue())


def render_tables(
    out: Path,
    tables: int,
    seed: int = 1,
    progress: bool = True,
    workers: int = 1,
    mixed: int = 0,
) -> list[Path]:
    """``tables`` rendered tables of upright vessels (``clutter_table``) and ``mixed``
    mixed ones (``mixed_table``) in chunk files under ``out`` (the existing ones kept),
    ``workers`` processes rendering chunks side by side (each chunk draws from its own
    seed, so the tables are the same for any number of workers)."""

    out.mkdir(parents=True, exist_ok=True)
    files, jobs = [], []
    for kind, count in (("tables", tables), ("mixed", mixed)):
        for start in range(0, count, CHUNK):
            path = out / f"{kind}_{seed}_{start:06d}.npz"
            files.append(path)
            if not path.exists():
                jobs.append((path, seed, start, min(CHUNK, count - start), kind == "mixed"))
    done = len(files) - len(jobs)
    bar = tqdm(total=len(files), initial=done, desc="tables", unit="chunk", disable=not progress)
    if workers == 1 or len(jobs) < 2:
        for job in jobs:
            _render_chunk(job)
            bar.update(1)
    else:
        with worker_pool(workers) as pool:
            for _ in pool.imap_unordered(_render_chunk, jobs):
                bar.update(1)
    bar.close()
    return files


def load_tables(files, progress: bool = True):
    """Grids and targets of every table whose table was found: [(x f16, labels, offsets f16)]."""

    K = PRESETS["kinect_v2"]
    items = []
    for f in tqdm(files, desc="grids", unit="chunk", disable=not progress):
        try:
            z = np.load(f, allow_pickle=False)
            depth, inst, planes = z["depth"], z["inst"], z["plane"]
        except (OSError, ValueError, KeyError) as e:
            raise MultigraspError(
                f"{f} is not a tables file ({e}); delete it to render it again"
            ) from None
        for d, i, p in zip(depth, inst, planes):
            if not np.isfinite(p).all():
                continue
            g = frame_grid(d, K, (p[:3], float(p[3])))
            if g is None:
                continue
            labels, offsets = targets(g, i)
            items.append(
                (g.x.astype(np.float16), labels.astype(np.int16), offsets.astype(np.float16))
            )
    return items


def _crop(item, rng: np.random.Generator, size: int = CROP):
    x, labels, offsets = item
    ph, pw = max(0, size - x.shape[1]), max(0, size - x.shape[2])
    if ph or pw:
        x = np.pad(x, ((0, 0), (0, ph), (0, pw)))
        labels = np.pad(labels, ((0, ph), (0, pw)))
        offsets = np.pad(offsets, ((0, 0), (0, ph), (0, pw)))
    vs, us = np.nonzero(x[1] > 0)
    j = rng.integers(len(vs)) if len(vs) else None
    cv, cu = (vs[j], us[j]) if j is not None else (x.shape[1] // 2, x.shape[2] // 2)
    v0 = int(
        np.clip(cv - size // 2 + rng.integers(-CROP_JITTER, CROP_JITTER + 1), 0, x.shape[1] - size)
    )
    u0 = int(
        np.clip(cu - size // 2 + rng.integers(-CROP_JITTER, CROP_JITTER + 1), 0, x.shape[2] - size)
    )
    rows, cols = slice(v0, v0 + size), slice(u0, u0 + size)
    x, labels = x[:, rows, cols], labels[rows, cols]
    offsets = offsets[:, rows, cols].astype(np.float32)
    if rng.random() < 0.5:  # a mirrored table is a table: u and its offset flip
        x, labels, offsets = x[:, :, ::-1], labels[:, ::-1], offsets[:, :, ::-1]
        offsets = offsets * np.array([-1.0, 1.0], np.float32)[:, None, None]
    return x.astype(np.float32), labels.astype(np.int64), offsets


def losses(out: torch.Tensor, x: torch.Tensor, labels: torch.Tensor, offsets: torch.Tensor):
    """(object loss, offset loss) of a batch: the first over the valid cells, the second
    over the cells of an object."""
    mask = x[:, 3] > 0
    fg = labels > 0
    l_obj = F.binary_cross_entropy_with_logits(out[:, 0][mask], fg[mask].float())
    pred = out[:, 1:].permute(0, 2, 3, 1)[fg]
    l_off = F.smooth_l1_loss(pred, offsets.permute(0, 2, 3, 1)[fg], beta=OFFSET_BETA)
    return l_obj, l_off


def train_segmenter(
    items,
    out: Path,
    steps: int = 6000,
    batch: int = 8,
    lr: float = 2e-3,
    seed: int = 0,
    checkpoint_every: int = 250,
    progress: bool = True,
    cfg: SegmenterConfig | None = None,
    init: Path | None = None,
) -> Path:
    """Train on ``items`` (``load_tables``) and write ``out``/segmenter.safetensors;
    resumes from ``out``/checkpoint.safetensors. ``init``: start from that segmenter
    file's weights (fine-tuning, with a fresh learning-rate schedule) instead of random
    ones; a checkpoint in ``out`` takes precedence."""
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(seed)
    net = SegmenterNet(cfg) if init is None else read_segmenter(init)
    crop = net.round_up(CROP)  # recall pads its grids so too
    opt = torch.optim.AdamW(net.parameters(), lr, weight_decay=1e-4)
    ckpt = out / "checkpoint"
    start = (
        checkpoint.load_checkpoint(ckpt, net, opt, "cpu")["step"] if checkpoint.exists(ckpt) else 0
    )
    rng = np.random.default_rng([seed, start])
    log = (out / "log.jsonl").open("a")
    bar = tqdm(
        range(start, steps), desc="segmenter", initial=start, total=steps, disable=not progress
    )
    t0 = time.perf_counter()
    net.train()
    for step in bar:
        rate = min(1.0, (step + 1) / WARMUP) * 0.5 * (1 + math.cos(math.pi * step / steps))
        for g in opt.param_groups:
            g["lr"] = lr * rate
        picked = [_crop(items[k], rng, crop) for k in rng.integers(len(items), size=batch)]
        x, labels, offsets = (torch.from_numpy(np.stack(a)) for a in zip(*picked))
        l_obj, l_off = losses(net(x), x, labels, offsets)
        loss = l_obj + l_off
        opt.zero_grad()
        loss.backward()
        opt.step()
        bar.set_postfix(obj=f"{l_obj.item():.3f}", off=f"{l_off.item():.3f}")
        if step % 50 == 0 or step == steps - 1:
            row = {
                "step": step,
                "object": l_obj.item(),
                "offset": l_off.item(),
                "s": time.perf_counter() - t0,
            }
            log.write(json.dumps(row) + "\n")
            log.flush()
        if (step + 1) % checkpoint_every == 0 and step + 1 < steps:
            checkpoint.save_checkpoint(ckpt, net, opt, step + 1, {})
    info = {"steps": steps, "batch": batch, "lr": lr, "seed": seed, "tables": len(items)}
    if init is not None:
        info["init"] = str(init)
    return save_segmenter(out / "segmenter.safetensors", net.eval(), info)
