"""Figures (the only module that imports matplotlib)."""

from __future__ import annotations

import csv
from pathlib import Path

import cv2
import numpy as np

from multigrasp.conventions import CROP_SIZE_M, HAND_BACKGROUND_MM, MM_PER_M, heatmap_from_disk

HILL_LIGHT = np.array([-1.0, -1.0, 1.5]) / np.linalg.norm([-1.0, -1.0, 1.5])  # top left, near

DEPTH_CMAP = "jet_r"  # red = near, blue = far (the paper's colour map)


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, out: Path, dpi: int = 100) -> Path:
    plt = pyplot()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def depth_rgb(depth_mm: np.ndarray, lo: float | None = None, hi: float | None = None):
    """Depth (mm, 0 / NaN / HAND_BACKGROUND_MM = none) -> RGB float image, black where none."""
    import matplotlib

    d = np.asarray(depth_mm, dtype=np.float32)
    valid = np.isfinite(d) & (d > 0) & (d < HAND_BACKGROUND_MM)
    if lo is None or hi is None:
        vals = d[valid]
        lo, hi = (np.percentile(vals, 1), np.percentile(vals, 99)) if len(vals) else (0.0, 1.0)
    t = np.clip((d - lo) / max(hi - lo, 1e-6), 0, 1)
    rgb = matplotlib.colormaps[DEPTH_CMAP](t)[..., :3]
    rgb[~valid] = 0.0
    return np.clip(rgb, 0.0, 1.0)


def overlay_heatmap(rgb: np.ndarray, heat: np.ndarray, colour=(1.0, 1.0, 1.0)) -> np.ndarray:
    """Blend a [0, 1] heatmap onto an RGB image in ``colour``."""
    h = np.clip(heat, 0, 1)[..., None]
    return np.clip(rgb * (1 - 0.8 * h) + 0.8 * h * np.asarray(colour), 0.0, 1.0)


def hill_shade(depth_mm: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """A depth image's relief lit from the top left (0.35-1; 1 off ``mask``), so that
    fingers and the gaps between them show. The image spans the crop's ``CROP_SIZE_M``."""
    if not mask.any():
        return np.ones(depth_mm.shape)
    step_mm = MM_PER_M * CROP_SIZE_M / depth_mm.shape[1]
    filled = np.where(mask, depth_mm, np.median(depth_mm[mask]) + 40.0)  # edges fall away
    gy, gx = np.gradient(filled.astype(np.float64), step_mm)
    n = np.stack([np.clip(gx, -4, 4), np.clip(gy, -4, 4), np.ones_like(gx)], -1)
    n /= np.linalg.norm(n, axis=-1, keepdims=True)
    return np.where(mask, 0.35 + 0.65 * np.clip(n @ HILL_LIGHT, 0.0, 1.0), 1.0)


def overlay_hand(obj_rgb: np.ndarray, hand_mm: np.ndarray, obj_mm: np.ndarray) -> np.ndarray:
    """Hand depth drawn over the object image, on the object's depth colour scale and
    hill-shaded."""
    valid = np.isfinite(obj_mm) & (obj_mm > 0)
    on = hand_mm < HAND_BACKGROUND_MM
    vals = np.concatenate([obj_mm[valid], hand_mm[on]])
    lo, hi = (np.percentile(vals, 1), np.percentile(vals, 99)) if len(vals) else (0, 1)
    hand_rgb = depth_rgb(hand_mm, lo, hi) * hill_shade(hand_mm, on)[..., None]
    return np.where(on[..., None], hand_rgb, 0.45 * obj_rgb)


def dataset_preview(arrays: dict, info: dict, out: Path, rows: int = 6, per_row: int = 3) -> Path:
    """A grid like the paper's Fig. 7: each row one object image and several of its grasps
    (heatmap over the object, then the hand shape over the object)."""
    plt = pyplot()
    views = np.unique(arrays["view"])
    rng = np.random.default_rng(0)
    pick = rng.choice(views, size=min(rows, len(views)), replace=False) if len(views) else []
    names = [t["name"] for t in info["object_types"]]
    kinds = info["grasp_kinds"]
    cols = 1 + 2 * per_row
    fig, axs = plt.subplots(
        len(pick), cols, figsize=(1.6 * cols, 1.7 * max(len(pick), 1)), squeeze=False
    )
    for r, v in enumerate(pick):
        obj = arrays["object_depth_mm"][v].astype(np.float32)
        on = obj[(arrays["object_mask"][v] > 0) & (obj > 0)]
        lo, hi = (on.min() - 50.0, on.max() + 150.0) if len(on) else (None, None)
        obj_rgb = depth_rgb(obj, lo, hi)
        axs[r, 0].imshow(obj_rgb)
        axs[r, 0].set_title(names[arrays["object_type"][v]], fontsize=7)
        samples = np.nonzero(arrays["view"] == v)[0][:per_row]
        for c, s in enumerate(samples):
            heat = heatmap_from_disk(arrays["heatmap"][s])
            axs[r, 1 + 2 * c].imshow(overlay_heatmap(obj_rgb, heat))
            axs[r, 1 + 2 * c].set_title(kinds[arrays["grasp_kind"][s]], fontsize=7)
            hand = arrays["hand_depth_mm"][s].astype(np.float32)
            axs[r, 2 + 2 * c].imshow(overlay_hand(obj_rgb, hand, obj))
            axs[r, 2 + 2 * c].set_title("hand", fontsize=7)
    for ax in axs.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    return save_figure(fig, out, dpi=110)


def loss_figure(csv_path: Path, out: Path) -> Path:
    """Training loss of each network against step (like the paper's Fig. 8)."""

    plt = pyplot()
    rows = list(csv.DictReader(Path(csv_path).open()))
    stages = list(dict.fromkeys(r["stage"] for r in rows))  # in training order
    fig, axs = plt.subplots(
        1, max(len(stages), 1), figsize=(4 * max(len(stages), 1), 3), squeeze=False
    )
    for ax, stage in zip(axs[0], stages):
        rs = [r for r in rows if r["stage"] == stage]
        steps = [int(r["step"]) for r in rs]
        mark = "o" if len(rs) < 3 else None  # a line of one point draws nothing
        ax.plot(steps, [float(r["loss"]) for r in rs], label="loss", marker=mark)
        for key in ("term1", "region", "depth", "eq4"):
            if rs and rs[0].get(key):
                ax.plot(steps, [float(r[key]) for r in rs], label=key, lw=0.8, marker=mark)
        ax.set_title(stage)
        ax.set_xlabel("step")
        ax.set_yscale("log")
        ax.legend(fontsize=7)
    return save_figure(fig, out)


def recall_figure(result, out: Path, frame_mm: np.ndarray | None = None) -> Path:
    """Like the paper's Fig. 10 / 14: the frame with the crop, the object, then one row per
    channel: heatmap over the object, hand shape over the object, certainty; rows judged
    ungraspable are darkened."""
    plt = pyplot()
    methods = result.methods
    obj = result.object_depth_mm
    on = obj[obj > 0]
    lo, hi = (np.percentile(on, 1), np.percentile(on, 99)) if len(on) else (None, None)
    obj_rgb = depth_rgb(obj, lo, hi)
    rows = len(methods)
    cols = 4 if frame_mm is not None else 3
    fig, axs = plt.subplots(rows, cols, figsize=(2.2 * cols, 2.2 * rows), squeeze=False)
    for ax in axs.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
        ax.axis("off")
    c0 = 0
    if frame_mm is not None:
        axs[0, 0].imshow(depth_rgb(frame_mm))
        u0, v0, su, sv = result.crop.as_array()
        n = result.crop.size
        axs[0, 0].add_patch(
            plt.Rectangle(
                (u0 - su / 2, v0 - sv / 2), n * su, n * sv, fill=False, ec="white", lw=1.5
            )
        )
        axs[0, 0].set_title("frame", fontsize=8)
        if rows > 1:
            axs[1, 0].imshow(obj_rgb)
        c0 = 1
    for r, m in enumerate(methods):
        dim = 1.0 if m.graspable else 0.35
        axs[r, c0].imshow(overlay_heatmap(obj_rgb, m.heatmap) * dim)
        axs[r, c0].plot(*m.uv_crop, "r+", ms=8)
        axs[r, c0].set_title(f"channel {m.channel}", fontsize=8)
        axs[r, c0].axis("on")
        if m.hand_mask is not None:
            hand = np.where(m.hand_mask, m.hand_depth_mm, HAND_BACKGROUND_MM)
            axs[r, c0 + 1].imshow(overlay_hand(obj_rgb, hand, obj) * dim)
            axs[r, c0 + 1].set_title("hand", fontsize=8)
        axs[r, c0 + 2].text(
            0.5,
            0.62,
            f"{m.certainty:.3f}",
            ha="center",
            va="center",
            fontsize=14,
            color="black" if m.graspable else "gray",
        )
        axs[r, c0 + 2].text(
            0.5, 0.25, method_status(m), ha="center", va="center", fontsize=7, wrap=True
        )
        axs[r, c0 + 2].set_title("certainty", fontsize=8)
    fig.suptitle("dimmed rows: not graspable (the reason under each certainty)", fontsize=8)
    return save_figure(fig, out)


def method_status(m) -> str:
    """Why a channel is or is not a graspable method, in a few words for a figure."""
    if m.graspable:
        return "graspable"
    if m.reason is None:
        return "below the threshold"
    if m.reason.startswith("the same grasp as channel"):
        return m.reason.split(" (")[0]  # "the same grasp as channel k"
    if "no hand" in m.reason:
        return "no hand drawn"
    return m.reason


def eval_figure(records: list[dict], out: Path, title: str = "") -> Path:
    """Like the paper's Fig. 10 / 12, one row per object image: the object; the channel
    Eq. 2 selects, true position green, estimate red, overlap yellow; every channel with
    its certainty; the recalled hand and the true hand over the object."""
    plt = pyplot()
    C = records[0]["heatmaps"].shape[0] if records else 1
    cols = 4 + C
    fig, axs = plt.subplots(
        len(records), cols, figsize=(1.9 * cols, 1.9 * len(records)), squeeze=False
    )
    for ax in axs.ravel():
        ax.axis("off")
    for r, rec in enumerate(records):
        obj = rec["depth_mm"].astype(np.float32)
        obj_rgb = depth_rgb(obj)
        k = rec["selected"]
        true, est = np.clip(rec["true_heatmap"], 0, 1), np.clip(rec["heatmaps"][k], 0, 1)
        both = np.stack([est, true, np.zeros_like(true)], -1)  # red + green = yellow
        axs[r, 0].imshow(obj_rgb)
        axs[r, 0].set_title(rec["type"], fontsize=7)
        axs[r, 1].imshow(np.clip(0.35 * obj_rgb + both, 0, 1))
        axs[r, 1].set_title(f"selected ch{k}", fontsize=7)
        for c in range(C):
            cert = float(rec["certainty"][c])
            axs[r, 2 + c].imshow(overlay_heatmap(obj_rgb, rec["heatmaps"][c]))
            axs[r, 2 + c].set_title(f"ch{c} {cert:.2f}", fontsize=7)
        for j, key in enumerate(("hand_pred_mm", "hand_true_mm")):
            if rec.get(key) is None:
                continue
            hand = np.nan_to_num(rec[key], nan=HAND_BACKGROUND_MM)
            axs[r, 2 + C + j].imshow(overlay_hand(obj_rgb, hand, obj))
            axs[r, 2 + C + j].set_title("hand (recalled)" if j == 0 else "hand (true)", fontsize=7)
    if title:
        fig.suptitle(title, fontsize=9)
    return save_figure(fig, out)


METHOD_COLOURS = ("#ff2d2d", "#2dff6a", "#3da5ff", "#ffd22d", "#ff6ef2", "#2dfff0")


def _crop_mask_in_frame(mask: np.ndarray, crop, shape: tuple[int, int]) -> np.ndarray:
    """A crop mask (S, S) drawn into a frame of ``shape``: each frame pixel of the crop's
    window takes the crop pixel it falls in (a filled region, not one dot per pixel)."""
    out = np.zeros(shape, bool)
    if mask is None:
        return out
    u0, v0, u1, v1 = crop.frame_bounds()
    u0, v0, u1, v1 = max(u0, 0), max(v0, 0), min(u1, shape[1]), min(v1, shape[0])
    if u0 >= u1 or v0 >= v1:
        return out
    vs, us = np.mgrid[v0:v1, u0:u1]
    cu, cv = np.rint(crop.from_frame(np.stack([us, vs], -1).astype(float))).astype(int).T
    cu, cv = cu.T, cv.T
    S = mask.shape[0]
    ok = (cu >= 0) & (cu < S) & (cv >= 0) & (cv < S)
    out[vs[ok], us[ok]] = mask[cv[ok], cu[ok]]
    return out


def real_frame_figure(rec: dict, out: Path) -> Path:
    """One labelled real frame: the depth, every object found (its outline, its id), each
    graspable method (a cross, its channel, its hand's outline in the frame), and the
    labels' body boxes (white) and handle boxes (yellow), dashed."""

    plt = pyplot()
    depth = rec["depth_mm"]
    fig, ax = plt.subplots(figsize=(6.4, 6.4 * depth.shape[0] / depth.shape[1]))
    ax.imshow(depth_rgb(depth) * 0.6)
    for r in rec["results"]:
        cs, _ = cv2.findContours(
            r.object_mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
        )
        for c in cs:
            ax.plot(*np.r_[c[:, 0], c[:1, 0]].T, "w-", lw=0.8)
        vs, us = np.nonzero(r.object_mask)
        ax.text(us.mean(), vs.mean(), str(r.object_id), color="w", fontsize=7, ha="center")
        for m in r.methods:
            if not m.graspable:
                continue
            col = METHOD_COLOURS[m.channel % len(METHOD_COLOURS)]
            hand = _crop_mask_in_frame(m.hand_mask, r.crop, depth.shape)
            hs, _ = cv2.findContours(
                hand.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
            )
            for c in hs:
                ax.plot(*np.r_[c[:, 0], c[:1, 0]].T, "-", color=col, lw=0.8)
            ax.plot(*m.uv_frame, "+", color=col, ms=9, mew=2)
            ax.text(m.uv_frame[0] + 4, m.uv_frame[1] - 4, f"{m.channel}", color=col, fontsize=7)
    for o in rec["labels"].objects:
        for box, col in ((o.body, "white"), (o.handle, "yellow")):
            if box is not None:
                u0, v0, u1, v1 = box
                ax.add_patch(
                    plt.Rectangle((u0, v0), u1 - u0, v1 - v0, fill=False, ec=col, ls="--", lw=0.8)
                )
    ax.set_title(rec["file"], fontsize=8)
    ax.axis("off")
    return save_figure(fig, out)
