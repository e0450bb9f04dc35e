"""``multigrasp bench``: how fast recall, training and synthesis are on this machine.

Recall is timed on the shipped sample frames with the shipped (or a given) model, after
warm-up, on a fixed number of threads: the whole recall of a frame (find the object,
crop, phi, Phi on every channel, psi on the graspable ones, back to the frame and 3-D),
the networks alone on one crop and on a batch, for the PyTorch and the ONNX Runtime
backends. The compute floor is the networks' FLOPs over the float32 matrix-multiply
rate measured in the same run, so the ratio says how far the code is from the hardware.
"""

from __future__ import annotations

import logging
import os
import platform
import resource
import statistics
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np
import torch

from multigrasp import __version__
from multigrasp.conventions import MS_PER_S
from multigrasp.errors import MultigraspError
from multigrasp.files import atomic_write_json
from multigrasp.models.registry import NETWORKS

logger = logging.getLogger(__name__)

# Anchors the issue asks to compare with (per frame).
ANCHORS_MS = {
    "paper (GTX 1080, real time at 15 fps)": MS_PER_S / 15.0,
    "GG-CNN (Morrison et al. 2018, 19 ms per frame)": 19.0,
}
GOAL_MS = 10.0  # the whole recall, median, 2 CPU cores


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


def _stats(times_s: list[float]) -> dict:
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
    best = min(_timed(lambda: a @ b) for _ in range(repeats))
    return 2 * n**3 / best / 1e9


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def network_flops(recaller) -> dict:
    """FLOPs of one forward pass of each network on one crop (torch models only)."""
    from multigrasp.models._blocks import count_flops

    return {
        name: count_flops(recaller.nets[name], *spec.example_inputs(1, recaller.crop_px))
        for name, spec in NETWORKS.items()
    }


def sample_frames():
    from multigrasp.assets import SAMPLES
    from multigrasp.camera import Intrinsics
    from multigrasp.frames import load_depth

    frames = []
    for p in sorted(SAMPLES.glob("*.png")):
        d = load_depth(p)
        frames.append((d, Intrinsics.load(SAMPLES / "intrinsics.json", d.shape[1], d.shape[0])))
    return frames


def time_recall(recaller, frames, iters: int, warmup: int = 5, batch: int = 16) -> dict:
    """Whole-frame recall, the networks on one crop, and per frame in a batch of crops."""
    for i in range(warmup):
        d, K = frames[i % len(frames)]
        recaller.recall(d, K)
    whole, stages, graspable = [], {}, []
    crops = []
    for i in range(iters):
        d, K = frames[i % len(frames)]
        r = recaller.recall(d, K)
        whole.append(r.timings["total"])
        for k, v in r.timings.items():
            stages.setdefault(k, []).append(v)
        graspable.append(sum(m.graspable for m in r.methods))
        if len(crops) < len(frames):
            crops.append(r.object_depth_mm)
    one = [[crops[i % len(crops)]] for i in range(iters)]
    nets = [_timed(partial(recaller.recall_crops, c)) for c in one]
    many = [crops[i % len(crops)] for i in range(batch)]
    recaller.recall_crops(many)
    per = [_timed(lambda: recaller.recall_crops(many)) / batch for _ in range(max(3, iters // 8))]
    total = float(np.median(stages["total"]))
    share = {k: float(np.median(v)) / total for k, v in stages.items() if k != "total"}
    share["frame mapping and grasp pose"] = max(0.0, 1.0 - sum(share.values()))
    return {
        "whole_frame": _stats(whole),
        "networks_one_crop": _stats(nets),
        f"networks_per_crop_in_batch_{batch}": _stats(per),
        "stage_share": share,
        "graspable_per_frame": float(np.mean(graspable)),
    }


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
    }


def time_training(threads: int, batch: int = 32, steps: int = 3) -> dict:
    """Training samples per second of each network's own stage step (forward, loss,
    backward, AdamW) on a random batch: compute alone, no data loading."""
    from multigrasp.models.normalise import InputNorm
    from multigrasp.training.config import TrainConfig
    from multigrasp.training.stages import STAGES

    torch.set_num_threads(threads)
    cfg = TrainConfig(data="", out="")
    data = random_batch(batch)
    trained = {n: s.build(cfg.network(n)).eval() for n, s in NETWORKS.items()}
    out = {}
    for name, spec in NETWORKS.items():
        net = spec.build(cfg.network(name))
        opt = torch.optim.AdamW(net.parameters(), 1e-3)
        up = {n: trained[n] for n in spec.needs}
        stage = STAGES[name](cfg, None, up, torch.device("cpu"), InputNorm())

        def step(net=net, opt=opt, stage=stage):
            loss, _ = stage.loss(net, data, 0)
            opt.zero_grad()
            loss.backward()
            opt.step()

        step()
        med = statistics.median(_timed(step) for _ in range(steps))
        out[name] = {
            "samples_per_s": batch / med,
            "batch": batch,
            "median_step_ms": MS_PER_S * med,
        }
    return out


def time_synthesis(objects: int = 4, workers: int = 2) -> dict:
    from multigrasp.synth.generate import SynthConfig, generate

    cfg = SynthConfig(objects=objects, seed=123, objects_per_shard=max(1, objects // workers))
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        s = generate(cfg, d, workers=workers, progress=False)
        dt = time.perf_counter() - t0
    return {
        "objects": objects,
        "workers": workers,
        "observations": s["observations"],
        "seconds": dt,
        "obs_per_s": s["observations"] / dt,
    }


def run(
    model=None,
    threads: int = 2,
    iters: int = 100,
    onnx: bool = True,
    training: bool = True,
    synthesis: bool = True,
    log=None,
) -> dict:
    """Every measurement; ``log(message)`` is told what is being timed (default: the
    module's logger at INFO)."""
    from multigrasp.recall import Recaller

    log = log or logger.info
    if threads < 1 or iters < 1:
        raise MultigraspError(f"bench needs threads >= 1 and frames >= 1, not {threads}, {iters}")
    torch.set_num_threads(threads)
    res = {"machine": machine(threads), "anchors_ms": ANCHORS_MS, "goal_ms": GOAL_MS}
    frames = sample_frames()
    res["frames"] = {"count": len(frames), "size": list(frames[0][0].shape[::-1])}
    rec = Recaller.load(model, backend="torch")
    rate = matmul_gflops(threads)
    flops = network_flops(rec)
    log(f"matmul rate {rate:.1f} GFLOP/s on {threads} threads")
    backends = {"torch": rec}
    if onnx:
        from multigrasp.assets import SHIPPED_MODEL
        from multigrasp.export import export_onnx
        from multigrasp.recall import onnx_ready

        src = Path(model) if model else SHIPPED_MODEL
        if not onnx_ready(src):  # a model directory without its ONNX files: export them
            src = Path(tempfile.mkdtemp(prefix="multigrasp-bench-"))
            export_onnx(model, src)
        backends["onnx"] = Recaller.load(src, backend="onnx", threads=threads)
    res["recall"] = {}
    for name, r in backends.items():
        log(f"timing recall, {name} backend ({iters} frames after warm-up)")
        t = time_recall(r, frames, iters)
        C = rec.meta.get("channels", 3)
        per_frame = flops["position"] + C * flops["certainty"]
        per_frame += t["graspable_per_frame"] * flops["hand"]
        floor_ms = per_frame / (rate * 1e9) * MS_PER_S
        t["network_gflop_per_frame"] = per_frame / 1e9
        t["compute_floor_ms"] = floor_ms
        t["networks_over_floor"] = t["networks_one_crop"]["median_ms"] / floor_ms
        t["whole_over_floor"] = t["whole_frame"]["median_ms"] / floor_ms
        res["recall"][name] = t
    res["matmul_gflops"] = rate
    res["network_gflop"] = {k: v / 1e9 for k, v in flops.items()}
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    if training:
        log("timing training steps")
        res["training"] = time_training(threads)
    if synthesis:
        log("timing synthesis")
        res["synthesis"] = time_synthesis()
    return res


def report(res: dict) -> str:
    m = res["machine"]
    lines = [
        f"machine: {m['cpu']}, {m['cores']} cores, {m['threads']} threads; "
        + ", ".join(f"{k} {v}" for k, v in m["versions"].items()),
        f"matmul {res['matmul_gflops']:.1f} GFLOP/s; networks "
        + ", ".join(f"{k} {v:.3f}" for k, v in res["network_gflop"].items())
        + " GFLOP per crop",
        f"frames: {res['frames']['count']} shipped samples, {res['frames']['size']} px",
    ]
    for name, t in res["recall"].items():
        w, n = t["whole_frame"], t["networks_one_crop"]
        b = next(v for k, v in t.items() if k.startswith("networks_per_crop_in_batch"))
        lines += [
            f"[{name}] whole recall of a frame: median {w['median_ms']:.1f} ms, "
            f"p95 {w['p95_ms']:.1f} ms ({w['fps']:.1f} frames/s); goal {res['goal_ms']} ms: "
            + ("met" if w["median_ms"] <= res["goal_ms"] else "missed"),
            f"[{name}] networks on one crop: median {n['median_ms']:.2f} ms, p95 "
            f"{n['p95_ms']:.2f} ms; in a batch: {b['median_ms']:.2f} ms per crop",
            f"[{name}] compute floor {t['compute_floor_ms']:.2f} ms "
            f"({t['network_gflop_per_frame']:.3f} GFLOP): networks {t['networks_over_floor']:.1f}x,"
            f" whole recall {t['whole_over_floor']:.1f}x the floor",
            f"[{name}] stage shares: "
            + ", ".join(f"{k} {100 * v:.0f} %" for k, v in t["stage_share"].items()),
        ]
    for k, v in res["anchors_ms"].items():
        lines.append(f"anchor: {k}: {v:.1f} ms")
    lines.append(f"peak resident memory {res['peak_rss_mb']:.0f} MB")
    for name, t in res.get("training", {}).items():
        lines.append(f"training {name}: {t['samples_per_s']:.0f} samples/s (batch {t['batch']})")
    if "synthesis" in res:
        s = res["synthesis"]
        lines.append(
            f"synthesis: {s['obs_per_s']:.1f} observations/s ({s['observations']} from "
            f"{s['objects']} objects, {s['workers']} workers)"
        )
    return "\n".join(lines)


def write(res: dict, out: str | Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out, res)
    return out
