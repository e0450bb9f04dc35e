"""Dataset generation: shards of observations, made by any number of worker processes
or cluster jobs, and the dataset's description.

Object ``j`` of a dataset depends only on ``(seed, j)``, so shards can be made in
any order, and a run that was stopped resumes by making the shards that are missing.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

from multigrasp import __version__, compat
from multigrasp.conventions import HAND_BACKGROUND_MM
from multigrasp.data import format as fmt
from multigrasp.errors import MultigraspError
from multigrasp.files import atomic_write_json
from multigrasp.hand import kinematics
from multigrasp.synth.catalogue import TYPES
from multigrasp.synth.config import SynthConfig
from multigrasp.synth.labels import MAX_AFFORDED, MAX_LOOKALIKES
from multigrasp.synth.objects import GRASP_KINDS, LOOKALIKE_KINDS
from multigrasp.synth.observe import PHYSICS_OUTCOMES, make_object_samples
from multigrasp.synth.placements import type_placements_sha256
from multigrasp.synth.scene import Backgrounds
from multigrasp.synth.summary import summarise


def _stack(items: list[dict], fields: dict, cfg: SynthConfig) -> dict[str, np.ndarray]:
    sizes = {
        "S": cfg.crop_px,
        "A": MAX_AFFORDED,
        "L": MAX_LOOKALIKES,
        "J": len(kinematics.JOINT_NAMES),
    }
    out = {}
    for name, (dtype, shape) in fields.items():
        shp = tuple(sizes.get(s, s) for s in shape)
        out[name] = (
            np.stack([it[name] for it in items]).astype(dtype)
            if items
            else np.zeros((0, *shp), dtype)
        )
    return out


def make_shard(cfg: SynthConfig, root: Path, index: int) -> dict:
    """Make and atomically write shard ``index``; returns its statistics."""
    t0 = time.perf_counter()
    backgrounds = Backgrounds(cfg.backgrounds) if cfg.backgrounds else None
    views, samples, rejections = [], [], Counter()
    physics, physics_first = Counter(), Counter()
    per_type, skipped = Counter(), 0
    first = index * cfg.objects_per_shard
    for j in range(first, min(first + cfg.objects_per_shard, cfg.objects)):
        v, s, st = make_object_samples(cfg, j, backgrounds)
        for x in s:
            x["view"] = np.int32(x["view"] + len(views))
        views += v
        samples += s
        rejections.update(st["rejections"])
        physics.update(st["physics"])
        physics_first.update(st["physics_first"])
        per_type[st["type"]] += len(s)
        skipped += st["views_skipped"]
    meta = {
        "shard": index,
        "objects": list(range(first, min(first + cfg.objects_per_shard, cfg.objects))),
        "rejections": dict(sorted(rejections.items())),
        "samples_per_type": dict(sorted(per_type.items())),
        "views_skipped": skipped,
        **(
            {
                "physics": dict(sorted(physics.items())),
                "physics_first": dict(sorted(physics_first.items())),
            }
            if cfg.physics != "off"
            else {}
        ),
    }
    arrays = {**_stack(views, fmt.VIEW_FIELDS, cfg), **_stack(samples, fmt.SAMPLE_FIELDS, cfg)}
    if cfg.physics != "off":
        arrays.update(_stack(samples, fmt.OPTIONAL_SAMPLE_FIELDS, cfg))
    fmt.write_shard(root, index, arrays, meta)
    meta["seconds"] = time.perf_counter() - t0
    meta["samples"] = len(samples)
    return meta


def dataset_info(cfg: SynthConfig) -> dict:
    types = [
        {
            "name": t,
            "family": TYPES[t].family,
            "index": i,
            "split": "validation" if (cfg.split == "type" and t in cfg.val_types) else "training",
        }
        for i, t in enumerate(TYPES)
    ]
    return {
        "format": fmt.FORMAT_NAME,
        "version": fmt.FORMAT_VERSION,
        "generator": f"multigrasp {__version__}",
        "config": cfg.to_dict(),
        "num_shards": cfg.num_shards,
        "object_types": types,
        "grasp_kinds": list(GRASP_KINDS),
        "lookalike_kinds": list(LOOKALIKE_KINDS),
        "joint_names": list(kinematics.JOINT_NAMES),
        "joints_order": compat.JOINTS_ORDER,  # older datasets: compat.OLD_THUMB_ORDER
        "physics_outcomes": list(PHYSICS_OUTCOMES),
        "intrinsics": cfg.intrinsics.to_dict(),
        "sensor": cfg.sensor.to_dict(),
        "hand_background_mm": HAND_BACKGROUND_MM,
        **(
            {"type_placements_sha256": type_placements_sha256()}
            if cfg.placements == "per_type"
            else {}
        ),
    }


def worker_pool(workers: int):
    """A pool of ``workers`` spawned processes, one core each (the workers give the
    parallelism), each ended with its parent."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    return mp.get_context("spawn").Pool(workers, initializer=_die_with_parent)


def _die_with_parent() -> None:
    """In a worker process: be sent SIGTERM when the parent dies (Linux), so a killed
    ``synth`` leaves no workers behind (elsewhere the pool's own cleanup applies)."""
    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() == 1:  # the parent died before the call
            os._exit(1)


def _worker(args):
    cfg, root, index = args
    return make_shard(cfg, root, index)


def generate(
    cfg: SynthConfig,
    out: str | Path,
    workers: int = 1,
    shard: int = 0,
    num_shards: int = 1,
    progress: bool = True,
) -> dict:
    """Make every missing shard assigned to this job (shard % num_shards), then the summary.

    Returns the summary dict (also written to ``out/summary.json`` once all shards exist).
    """
    root = Path(out)
    if num_shards < 1 or not 0 <= shard < num_shards:
        raise MultigraspError(
            f"need 0 <= shard < num_shards, got shard={shard}, num_shards={num_shards}"
        )
    if workers < 1:
        raise MultigraspError("workers must be at least 1")
    try:
        root.mkdir(parents=True, exist_ok=True)
        probe = root / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise MultigraspError(f"cannot write to {root}: {e}") from e
    info = dataset_info(cfg)
    existing = root / "dataset.json"
    if existing.exists():
        old = fmt.read_dataset_json(root)
        if compat.dataset_config(old["config"]) != info["config"]:
            raise MultigraspError(
                f"{root} holds a dataset made with other settings; resume with the same "
                "settings or choose a new --out"
            )
        if old.get("type_placements_sha256") != info.get("type_placements_sha256"):
            raise MultigraspError(
                f"{root} was made with other per-type placements (synth/type_placements.json "
                "changed since); finish it with the multigrasp version that began it, or "
                "choose a new --out"
            )
    else:
        atomic_write_json(existing, info)
    todo = [i for i in range(cfg.num_shards) if i % num_shards == shard]
    todo = [i for i in todo if not fmt.shard_path(root, i).exists()]

    bar = tqdm(total=len(todo), desc="synth shards", unit="shard", disable=not progress)
    t0 = time.perf_counter()
    n_samples = 0
    jobs = [(cfg, root, i) for i in todo]
    if workers == 1:
        results = map(_worker, jobs)
    else:
        pool = worker_pool(workers)
        results = pool.imap_unordered(_worker, jobs)
    try:
        for meta in results:
            n_samples += meta["samples"]
            bar.update(1)
            bar.set_postfix(
                obs=n_samples, obs_per_s=f"{n_samples / (time.perf_counter() - t0):.1f}"
            )
    finally:
        bar.close()
        if workers > 1:
            pool.close()
            pool.join()
    elapsed = time.perf_counter() - t0
    summary = summarise(root)
    summary["this_run"] = {
        "shards_made": len(todo),
        "observations": n_samples,
        "seconds": elapsed,
        "workers": workers,
    }
    if summary["complete"]:
        atomic_write_json(root / "summary.json", summary)
    return summary


__all__ = ["SynthConfig", "generate", "make_object_samples", "make_shard", "summarise"]
