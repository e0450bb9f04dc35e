"""The paper's ablations, measured here: Fig. 3 (C = 1 against C = 3 position channels)
and Fig. 4 (a hand network with one output, depth only, against two, mask + depth).

    python benchmarks/ablations.py --data DATA --out runs/ablations [--steps 600] [--batch 32]

Each variant is trained by ``multigrasp.train`` with the same recipe, steps, batch and
seed (the shipped model's recipe at a smaller budget); only the ablated setting
differs. Results: OUT/ablations.json, OUT/ablations.md, OUT/fig3_c1.png. Interrupted
runs resume.
"""

from __future__ import annotations

import argparse
import json
import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from multigrasp.conventions import heatmap_from_disk
from multigrasp.data.dataset import SPLITS, load_arrays
from multigrasp.evaluation.metrics import hand_scores, mean_std, view_measures
from multigrasp.heatmaps import peaks as heatmap_peaks
from multigrasp.losses import select_channel
from multigrasp.models.io import build
from multigrasp.models.normalise import InputNorm, normalise
from multigrasp.recall.recaller import Recaller
from multigrasp.training import TrainConfig, train
from multigrasp.training.checkpoint import load_checkpoint
from multigrasp.viz import depth_rgb, overlay_heatmap, pyplot, save_figure

MAX_VIEWS = 600  # object images measured per split (evenly spread), 3x as many observations


def _spread(idx: np.ndarray, n: int) -> np.ndarray:
    return idx[np.linspace(0, len(idx) - 1, n).round().astype(int)] if len(idx) > n else idx


def _train(cfg: TrainConfig, only: str) -> Path:
    run = Path(cfg.out)
    final = run / "checkpoints" / f"{only}-final.safetensors"
    if not final.exists():
        train(cfg, only=only, resume=(run / "config.json").exists(), progress=True)
    return run


def _net(run: Path, name: str, cfg: dict):
    net = build(name, cfg)
    load_checkpoint(run / "checkpoints" / f"{name}-final", net, None, "cpu")
    return net.eval()


def _inputs(arrays, views):
    xs, refs = zip(
        *(normalise(arrays["object_depth_mm"][v].astype(np.float32), InputNorm()) for v in views)
    )
    return torch.from_numpy(np.stack(xs)[:, None]), torch.tensor(refs)


@torch.no_grad()
def position_measures(net, arrays, split: str, tol: float = 3.0) -> dict:
    """Eq. 2 channel error, oracle and coverage by any channel (no certainty network)."""
    views = _spread(np.nonzero(arrays["split"] == SPLITS[split])[0], MAX_VIEWS)
    err, oracle, cov, two_peak = [], [], [], []
    for i in range(0, len(views), 128):
        vb = views[i : i + 128]
        x, _ = _inputs(arrays, vb)
        phi = net(x)
        peaks = heatmap_peaks(phi).numpy().astype(np.float64)
        for j, v in enumerate(vb):
            m = view_measures(peaks[j], np.ones(len(peaks[j])), arrays, int(v), 0.5, tol, 2.0)
            cov += m["covered_any"]
            ok = arrays["afforded_kind"][v] >= 0
            if ok.sum() >= 2:  # the Fig. 3 b picture: does a channel hold several peaks?
                auv = np.rint(arrays["afforded_uv"][v][ok]).astype(int).clip(0, 63)
                h = phi[j].numpy()
                at = h[:, auv[:, 1], auv[:, 0]] / h.reshape(len(h), -1).max(1)[:, None]
                two_peak.append(bool((at > 0.25).all(1).any()))
        samples = np.nonzero(np.isin(arrays["view"], vb))[0]
        pos = {int(v): j for j, v in enumerate(vb)}
        js = torch.tensor([pos[int(arrays["view"][s])] for s in samples])
        y = torch.from_numpy(heatmap_from_disk(arrays["heatmap"][samples]))
        k = select_channel(phi[js], y).numpy()
        guv = arrays["grasp_uv"][samples].astype(np.float64)
        pk = peaks[js.numpy()]
        err += list(np.linalg.norm(pk[np.arange(len(k)), k] - guv, axis=1))
        oracle += list(np.linalg.norm(pk - guv[:, None], axis=2).min(1))
    return {
        "position_px": mean_std(err),
        "oracle_px": mean_std(oracle),
        "coverage_any_channel": 100 * float(np.mean(cov)),
        "one_channel_on_all_places": 100 * float(np.mean(two_peak)) if two_peak else None,
    }


@torch.no_grad()
def hand_measures(hand: Recaller, posnet, arrays, split: str) -> dict:
    """Hand depth error over the true hand pixels and mask IoU, psi fed phi^k (Eq. 2)."""
    samples = np.nonzero(arrays["split"][arrays["view"]] == SPLITS[split])[0]
    samples = _spread(samples, 3 * MAX_VIEWS)
    err, iou = [], []
    for i in range(0, len(samples), 128):
        sb = samples[i : i + 128]
        x, ref = _inputs(arrays, arrays["view"][sb])
        phi = posnet(x)
        y = torch.from_numpy(heatmap_from_disk(arrays["heatmap"][sb]))
        k = select_channel(phi, y)
        region, depth = hand.hand_shapes(x, phi[torch.arange(len(k)), k][:, None], ref)
        region, depth = region.numpy(), depth.numpy()
        t = arrays["hand_mask"][sb] > 0
        hand_scores(region, depth, t, arrays["hand_depth_mm"][sb].astype(np.float32), err, iou)
    return {"hand_depth_mm": mean_std(err), "hand_iou": mean_std(iou)}


def fig3(net1, arrays, out: Path) -> None:
    """The C = 1 heatmap on held-out objects with two afforded kinds (the paper's Fig. 3 b)."""

    plt = pyplot()
    val = np.nonzero((arrays["split"] == 1) & ((arrays["afforded_kind"] >= 0).sum(1) >= 2))[0]
    pick = val[np.linspace(0, len(val) - 1, 4).astype(int)]
    x, _ = _inputs(arrays, pick)
    with torch.no_grad():
        phi = net1(x).numpy()
    fig, axs = plt.subplots(1, len(pick), figsize=(2.4 * len(pick), 2.6))
    for ax, v, h in zip(axs, pick, phi):
        ax.imshow(overlay_heatmap(depth_rgb(arrays["object_depth_mm"][v]), h[0] / h[0].max()))
        uv = arrays["afforded_uv"][v][arrays["afforded_kind"][v] >= 0]
        ax.plot(uv[:, 0], uv[:, 1], "g+", ms=9)
        ax.axis("off")
    fig.suptitle("C = 1: one heatmap, afforded places +", fontsize=9)
    save_figure(fig, out)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", required=True)
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--steps", type=int, default=600)
    p.add_argument("--batch", type=int, default=32)
    args = p.parse_args()
    base = TrainConfig(
        data=args.data,
        out="",
        batch_size=args.batch,
        position_steps=args.steps,
        hand_steps=args.steps,
        relaxed_wta=0.05,
        w=0.0,
        wta_warmup_steps=min(1000, args.steps // 2),
        checkpoint_every=100,
    )
    arrays, _ = load_arrays(args.data)
    res = {"steps": args.steps, "batch": args.batch, "recipe": "relaxed WTA 0.05, w = 0"}
    runs = {}
    for C in (1, 3):
        cfg = replace(
            base, out=str(args.out / f"position_c{C}"), position={**base.position, "channels": C}
        )
        runs[C] = _train(cfg, "position")
        net = _net(runs[C], "position", cfg.position)
        res[f"position_c{C}"] = {s: position_measures(net, arrays, s) for s in SPLITS}
        if C == 1:
            fig3(net, arrays, args.out / "fig3_c1.png")
    posnet = _net(runs[3], "position", base.position)
    for outputs in (1, 2):
        run = args.out / f"hand_{outputs}"
        (run / "checkpoints").mkdir(parents=True, exist_ok=True)
        for ext in ("safetensors", "json"):
            src = runs[3] / "checkpoints" / f"position-final.{ext}"
            shutil.copy(src, run / "checkpoints" / src.name)
        # the paper's psi, at the crop's full size, as the numbers in evaluation.md were
        cfg = replace(base, out=str(run), hand={**base.hand, "outputs": outputs, "stride": 1})
        _train(cfg, "hand")
        hand = Recaller(
            {"hand": _net(run, "hand", cfg.hand)}, {"norm": InputNorm(), "certainty_threshold": 0.5}
        )
        res[f"hand_{outputs}_outputs"] = {s: hand_measures(hand, posnet, arrays, s) for s in SPLITS}
    (args.out / "ablations.json").write_text(json.dumps(res, indent=2))
    (args.out / "ablations.md").write_text(table(res))
    print(table(res))


def table(res: dict) -> str:
    def ms(d):
        return f"{d['mean']:.2f} ± {d['std']:.2f}"

    lines = [
        f"Trained {res['steps']} steps, batch {res['batch']}, {res['recipe']}.",
        "",
        "| position network | split | Eq. 2 channel error (px) | oracle (px) | coverage, "
        "any channel (%) | one channel on every place (%) |",
        "|---|---|---|---|---|---|",
    ]
    for C in (1, 3):
        for s, m in res[f"position_c{C}"].items():
            lines.append(
                f"| C = {C} | {s} | {ms(m['position_px'])} | {ms(m['oracle_px'])} | "
                f"{m['coverage_any_channel']:.1f} | {m['one_channel_on_all_places']:.1f} |"
            )
    lines += ["", "| hand network | split | depth error (mm) | region IoU |", "|---|---|---|---|"]
    for o in (1, 2):
        for s, m in res[f"hand_{o}_outputs"].items():
            name = "1 output (depth)" if o == 1 else "2 outputs (mask + depth)"
            lines.append(f"| {name} | {s} | {ms(m['hand_depth_mm'])} | {ms(m['hand_iou'])} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
