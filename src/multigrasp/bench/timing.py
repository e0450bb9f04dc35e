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
import resource
import statistics
import tempfile
import time
from functools import partial
from pathlib import Path

import numpy as np
import torch

from multigrasp.assets import SAMPLES, SHIPPED_MODEL
from multigrasp.bench.machine import (
    OTHERS_WARN,
    cpu_seconds,
    machine,
    matmul_gflops,
    others_share,
    stats,
    timed,
)
from multigrasp.bench.peers import peer_networks
from multigrasp.bench.training import (
    first_batch,
    time_synthesis,
    time_training,
    time_training_loop,
)
from multigrasp.camera import Intrinsics
from multigrasp.conventions import MS_PER_S
from multigrasp.errors import MultigraspError
from multigrasp.files import atomic_write_json
from multigrasp.frames.depth import load_depth
from multigrasp.models.blocks import count_flops
from multigrasp.models.onnx import export_onnx, onnx_ready
from multigrasp.models.registry import NETWORKS
from multigrasp.recall.recaller import Recaller, set_threads

logger = logging.getLogger(__name__)

# Anchors the issue asks to compare with (per frame).
ANCHORS_MS = {
    "paper (GTX 1080, real time at 15 fps)": MS_PER_S / 15.0,
    "GG-CNN (Morrison et al. 2018, 19 ms per frame)": 19.0,
}
GOAL_MS = 10.0  # the whole recall, median, 2 CPU cores


def network_flops(recaller) -> dict:
    """FLOPs of one forward pass of each network on one crop (torch models only)."""

    return {
        name: count_flops(recaller.nets[name], *spec.example_inputs(1, recaller.crop_px))
        for name, spec in NETWORKS.items()
        if name in recaller.nets
    }


def sample_frames():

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
    nets = [timed(partial(recaller.recall_crops, c)) for c in one]
    many = [crops[i % len(crops)] for i in range(batch)]
    recaller.recall_crops(many)
    per = [timed(lambda: recaller.recall_crops(many)) / batch for _ in range(max(3, iters // 8))]
    total = float(np.median(stages["total"]))
    # the stages in sequence ("crop.table" and "crop.objects" are parts of "crop")
    share = {
        k: float(np.median(v)) / total for k, v in stages.items() if k != "total" and "." not in k
    }
    share["other"] = max(0.0, 1.0 - sum(share.values()))  # Python between the stages
    static = [frames[0]] * iters  # one camera on one scene: its table is kept
    stream, stream_static = (
        _time_stream(recaller, frames, iters),
        _time_stream(recaller, static, iters),
    )
    whole_static = [recaller.recall(*static[i]).timings["total"] for i in range(iters)]
    return {
        "whole_frame": stats(whole),
        "whole_frame_static_camera": stats(whole_static),
        "stage_ms": {k: float(np.median(v)) * MS_PER_S for k, v in stages.items()},
        "stream_fps": stream,
        "stream_fps_static_camera": stream_static,
        "networks_one_crop": stats(nets),
        f"networks_per_crop_in_batch_{batch}": stats(per),
        "stage_share": share,
        "graspable_per_frame": float(np.mean(graspable)),
    }


def _time_stream(recaller, frames, iters: int) -> float:
    """Frames per second of ``Recaller.stream`` over ``iters`` frames, cycling through
    ``frames``."""
    seq = [frames[i % len(frames)] for i in range(iters)]
    for _ in recaller.stream(seq[: min(5, iters)]):
        pass
    t0 = time.perf_counter()
    n = sum(1 for _ in recaller.stream(seq))
    return n / (time.perf_counter() - t0)


def _time_threads(res, n, rec, src, flops, frames, iters, peers, segmenter, log) -> None:
    """Recall on ``n`` threads with each backend (``src``: the ONNX files, or None), the
    peers' networks beside it, and each timing's compute floor, into ``res``."""
    set_threads(n)
    rate = matmul_gflops(n)
    backends = {"torch": rec}
    if src is not None:
        backends["onnx"] = Recaller.load(src, backend="onnx", threads=n, segmenter=segmenter)
    for name, r in backends.items():
        log(f"timing recall, {name} backend, {n} thread(s) ({iters} frames after warm-up)")
        t = time_recall(r, frames, iters)
        C = rec.meta.get("channels", 3)
        per_frame = flops["position"] + C * flops["certainty"]
        per_frame += t["graspable_per_frame"] * (flops["hand"] + flops.get("pose", 0))
        rate = max(rate, matmul_gflops(n, repeats=3))  # the best seen in this run
        t["network_gflop_per_frame"] = per_frame / 1e9
        t["threads"] = n
        res["recall"][f"{name}, {n} thread(s)"] = t
    res["matmul_gflops"][str(n)] = rate
    if peers:
        log(f"timing the peers' networks, {n} thread(s)")
        ours = res["recall"][f"torch, {n} thread(s)"]["networks_one_crop"]["median_ms"]
        for name, (net, x) in peer_networks().items():
            with torch.no_grad():
                net(x)
                ms = MS_PER_S * statistics.median(timed(partial(net, x)) for _ in range(5))
            res.setdefault("peers", {})[f"{name}, {n} thread(s)"] = {
                "forward_ms": ms,
                "over_multigrasp_networks": ms / ours,
            }
    for t in res["recall"].values():  # the floor from the best rate of this count
        if t["threads"] == n:
            floor_ms = t["network_gflop_per_frame"] * 1e9 / (rate * 1e9) * MS_PER_S
            t["compute_floor_ms"] = floor_ms
            t["networks_over_floor"] = t["networks_one_crop"]["median_ms"] / floor_ms
            t["whole_over_floor"] = t["whole_frame"]["median_ms"] / floor_ms


def run(
    model=None,
    threads=(1, 2),
    iters: int = 100,
    onnx: bool = True,
    training: bool = True,
    synthesis: bool = True,
    log=None,
    peers: bool = True,
    segmenter: str = "auto",
) -> dict:
    """Every measurement, for each thread count in ``threads``; ``log(message)`` is told
    what is being timed (default: the module's logger at INFO). ``segmenter``: as
    ``Recaller.load``'s."""

    log = log or logger.info
    threads = (threads,) if isinstance(threads, int) else tuple(threads)
    if not threads or min(threads) < 1 or iters < 1:
        raise MultigraspError(f"bench needs threads >= 1 and frames >= 1, not {threads}, {iters}")
    load, cpu0 = os.getloadavg(), cpu_seconds()
    res = {
        "machine": machine(max(threads)),
        "load_average_before": list(load),
        "anchors_ms": ANCHORS_MS,
        "goal_ms": GOAL_MS,
    }
    if load[0] > 0.5 * (os.cpu_count() or 1):
        res["warning"] = (
            f"the load average was {load[0]:.2f} on {os.cpu_count()} cores before the run: "
            "other programs share the CPU, so the timings are high and noisy"
        )
        log(res["warning"])
    frames = sample_frames()
    res["frames"] = {"count": len(frames), "size": list(frames[0][0].shape[::-1])}
    rec = Recaller.load(model, backend="torch", segmenter=segmenter)
    flops = network_flops(rec)
    src = None
    if onnx:
        src = Path(model) if model else SHIPPED_MODEL
        if not onnx_ready(src):  # a model directory without its ONNX files: export them
            src = Path(tempfile.mkdtemp(prefix="multigrasp-bench-"))
            export_onnx(model, src)
    res["recall"], res["matmul_gflops"] = {}, {}
    for n in threads:
        _time_threads(res, n, rec, src, flops, frames, iters, peers, segmenter, log)
    res["network_gflop"] = {k: v / 1e9 for k, v in flops.items()}
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    res["load_average_after"] = list(os.getloadavg())
    others = others_share(cpu0)
    if others is not None:
        res["other_programs_cpu_share"] = others
        if others > OTHERS_WARN:
            res["warning"] = (
                f"other programs used {100 * others:.0f} % of the CPU during the run: "
                "the timings are high and noisy; rerun on a quiet machine"
            )
            log(res["warning"])
    _time_making(res, max(threads), training, synthesis, log)
    return res


def _time_making(res: dict, threads: int, training: bool, synthesis: bool, log) -> None:
    """Synthesis, each network's training step, and (with both) the training loop on
    the synthesised dataset, into ``res``."""
    with tempfile.TemporaryDirectory(prefix="multigrasp-bench-") as d:
        if synthesis:
            log("timing synthesis")
            res["synthesis"] = time_synthesis(keep=d)
        if training:
            log("timing training steps")
            res["training"] = time_training(threads)
        if training and synthesis:
            log("timing the training loop on the synthesised dataset")
            # the loop against the bare step on its own first batch, not the random one
            on_data = time_training(threads, data=first_batch(d))
            for name, loop in time_training_loop(d, threads).items():
                step = on_data[name]["samples_per_s"]
                res["training"][name].update(
                    loop,
                    step_on_data_samples_per_s=step,
                    loop_over_step=loop["loop_samples_per_s"] / step,
                )


def report(res: dict) -> str:
    m = res["machine"]
    rates = ", ".join(f"{v:.1f} on {k}" for k, v in res["matmul_gflops"].items())
    lines = [
        f"machine: {m['cpu']}, {m['cores']} cores; "
        + ", ".join(f"{k} {v}" for k, v in m["versions"].items()),
        "load average before / after: "
        + " / ".join(
            ", ".join(f"{x:.2f}" for x in res[k])
            for k in ("load_average_before", "load_average_after")
        ),
        f"matmul GFLOP/s (best seen) by threads: {rates}; networks "
        + ", ".join(f"{k} {v:.3f}" for k, v in res["network_gflop"].items())
        + " GFLOP per crop",
        f"frames: {res['frames']['count']} shipped samples, {res['frames']['size']} px",
        "",
        "| backend, threads | whole recall median / p95 ms | one scene (static camera) ms "
        f"| stream frames/s: scenes / one scene | networks on one crop ms | compute floor ms "
        f"| whole / floor | goal {res['goal_ms']} ms |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, t in res["recall"].items():
        w, n = t["whole_frame"], t["networks_one_crop"]
        ws = t.get("whole_frame_static_camera", w)
        lines.append(
            f"| {name} | {w['median_ms']:.1f} / {w['p95_ms']:.1f} | {ws['median_ms']:.1f} | "
            f"{t['stream_fps']:.0f} / {t.get('stream_fps_static_camera', 0):.0f} | "
            f"{n['median_ms']:.2f} | {t['compute_floor_ms']:.2f} | {t['whole_over_floor']:.1f}x"
            f" | {'met' if w['median_ms'] <= res['goal_ms'] else 'missed'} |"
        )
    lines.append("")
    for name, t in res["recall"].items():
        lines.append(
            f"[{name}] stage ms: "
            + ", ".join(f"{k} {v:.2f}" for k, v in t["stage_ms"].items() if k != "total")
        )
    for k, v in res.get("peers", {}).items():
        lines.append(
            f"peer {k}: one forward pass {v['forward_ms']:.1f} ms, "
            f"{v['over_multigrasp_networks']:.1f}x multigrasp's networks on a frame (torch)"
        )
    for k, v in res["anchors_ms"].items():
        lines.append(f"anchor: {k}: {v:.1f} ms")
    if "other_programs_cpu_share" in res:
        lines.append(
            f"other programs used {100 * res['other_programs_cpu_share']:.0f} % of the CPU "
            "during the run"
        )
    if res.get("warning"):
        lines.append(f"warning: {res['warning']}")
    lines.append(f"peak resident memory {res['peak_rss_mb']:.0f} MB")
    for name, t in res.get("training", {}).items():
        bf16 = t.get("samples_per_s_bf16")
        also = "" if bf16 is None else f", bf16 {bf16:.0f}"
        loop = ""
        if "loop_samples_per_s" in t:
            loop = (
                f"; on the loop's own batch {t['step_on_data_samples_per_s']:.0f}, the loop "
                f"{t['loop_samples_per_s']:.0f} ({100 * t['loop_over_step']:.0f} % of that "
                f"step, {100 * t['waiting_for_data']:.0f} % of it waiting for data)"
            )
        lines.append(
            f"training {name}: step {t['samples_per_s']:.0f} samples/s{also} "
            f"(batch {t['batch']}){loop}"
        )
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
