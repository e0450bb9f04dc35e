"""Recall several grasping methods from one depth frame (the paper's Fig. 1).

frame -> object found and cropped (fixed metric size, holes filled) -> phi: C heatmaps
-> Phi: certainty of each -> threshold -> psi: hand shape of the graspable ones ->
everything mapped back to the frame, and to 3-D when the intrinsics are known.
"""

from __future__ import annotations

import hashlib
import importlib.util
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import ThreadpoolController

from multigrasp import __version__
from multigrasp.assets import SHIPPED_MODEL
from multigrasp.camera import Crop, Intrinsics, crop_points, object_crop, resample, unproject
from multigrasp.conventions import CROP_PX, CROP_SIZE_M, HAND_BACKGROUND_MM, MM_PER_M
from multigrasp.errors import MultigraspError
from multigrasp.frames import (
    MAX_FRAME_PIXELS,
    FrameError,
    check_box,
    check_size,
    find_objects,
    fit_table_share,
    guess_intrinsics,
    to_millimetres,
)
from multigrasp.grasp_pose import MIN_HAND_POINTS, GraspPose, estimate_grasp_pose
from multigrasp.heatmaps import peaks
from multigrasp.models._blocks import for_inference
from multigrasp.models.io import load_model_dir
from multigrasp.models.normalise import normalise
from multigrasp.models.registry import NETWORKS


@dataclass
class GraspMethod:
    """One recalled grasping method (one heatmap channel)."""

    channel: int
    uv_crop: np.ndarray  # (2,) heatmap peak, crop pixels
    uv_frame: np.ndarray  # (2,) the same in frame pixels
    point_m: np.ndarray | None  # (3,) camera frame, when intrinsics are known
    heatmap: np.ndarray  # (S, S) in [0, 1]
    certainty: float
    graspable: bool
    hand_mask: np.ndarray | None = None  # (S, S) bool, graspable (or --all-channels) only
    hand_depth_mm: np.ndarray | None = None  # (S, S), NaN outside the hand
    hand_points_m: np.ndarray | None = None  # (N, 3) camera frame
    grasp_pose: GraspPose | None = None  # approach, wrist pose, width (graspable, with K)
    channels: list[int] = field(default_factory=list)  # every channel that recalled it
    reason: str | None = None  # why a method above the threshold is not graspable

    def to_dict(self) -> dict:
        """Numbers only (no images), for recall.json."""
        d = {
            "channel": self.channel,
            "uv_crop": self.uv_crop.tolist(),
            "uv_frame": self.uv_frame.tolist(),
            "point_m": None if self.point_m is None else self.point_m.tolist(),
            "certainty": self.certainty,
            "graspable": self.graspable,
            "channels": self.channels or [self.channel],
            "heatmap_peak": float(self.heatmap.max()),
        }
        if self.reason is not None:
            d["reason"] = self.reason
        if self.hand_mask is not None:
            d["hand_pixels"] = int(self.hand_mask.sum())
            d["hand_depth_mm_mean"] = (
                float(np.nanmean(self.hand_depth_mm)) if self.hand_mask.any() else None
            )
        if self.grasp_pose is not None:
            d["grasp_pose"] = self.grasp_pose.to_dict()
        return d

    def hand_depth_frame(self, crop: Crop, shape: tuple[int, int]) -> np.ndarray:
        """The hand depth (mm, 0 = none) painted into a frame of ``shape``."""
        out = np.zeros(shape, np.float32)
        if self.hand_mask is None:
            return out
        vs, us = np.nonzero(self.hand_mask)
        uv = crop.to_frame(np.stack([us, vs], 1).astype(float))
        for du in np.linspace(-0.5, 0.5, 3):
            for dv in np.linspace(-0.5, 0.5, 3):
                fu = np.rint(uv[:, 0] + du * crop.su).astype(int)
                fv = np.rint(uv[:, 1] + dv * crop.sv).astype(int)
                ok = (fu >= 0) & (fu < shape[1]) & (fv >= 0) & (fv < shape[0])
                out[fv[ok], fu[ok]] = self.hand_depth_mm[vs[ok], us[ok]]
        return out


@dataclass
class FrameCrop:
    """The object found in a frame and the network's view of it."""

    crop: Crop  # crop <-> frame pixel mapping
    depth_mm: np.ndarray  # (S, S) object image, mm (0 = invalid)
    mask: np.ndarray | None  # frame mask of the object found (None: the frame was a crop)
    intrinsics: Intrinsics | None
    warnings: list[str] = field(default_factory=list)  # what the user should know


@dataclass
class RecallResult:
    """Every method of one frame, best first, with the crop and the stage timings (s)."""

    methods: list[GraspMethod]
    crop: Crop
    object_depth_mm: np.ndarray  # (S, S) the network's view, mm (0 = invalid)
    object_mask: np.ndarray | None  # frame mask of the object found
    intrinsics: Intrinsics | None
    timings: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)  # e.g. objects that may be merged

    def to_dict(self) -> dict:
        return {
            "methods": [m.to_dict() for m in self.methods],
            "graspable": [m.channel for m in self.methods if m.graspable],
            "crop": dict(zip(("u0", "v0", "su", "sv"), self.crop.as_array().tolist())),
            "crop_size_px": self.crop.size,
            "intrinsics": None if self.intrinsics is None else self.intrinsics.to_dict(),
            "timings_s": self.timings,
            "warnings": self.warnings,
        }


RECALL_THREADS = 1  # measured: benchmarks/threads.py, docs/recall.md
DUPLICATE_MM = 15.0  # graspable methods whose 3-D points are this close ...
DUPLICATE_OVERLAP = 0.25  # ... and whose hands share this part of the smaller hand are
# one grasp (the demo mug's channels 0 and 2: one pixel, hands sharing 36 %)
BACKENDS = ("auto", "onnx", "torch")


def onnx_ready(model_dir: Path) -> bool:
    """Whether ONNX Runtime is installed and ``model_dir`` holds every network as ONNX."""
    if importlib.util.find_spec("onnxruntime") is None:
        return False
    d = Path(model_dir)
    return (d / "onnx.json").exists() and all((d / f"{n}.onnx").exists() for n in NETWORKS)


def set_threads(threads: int | None) -> int:
    """torch's intra-op threads for recall (None: ``RECALL_THREADS``); returns the count.

    One thread is the default: with two, a frame takes no less time on a quiet 2-core
    machine and many times longer when another process keeps a core busy (the thread
    barrier waits for a descheduled thread)."""
    n = RECALL_THREADS if threads is None else int(threads)
    if n < 1:
        raise MultigraspError(f"threads must be at least 1, not {threads}")
    torch.set_num_threads(n)
    return n


def model_identity(path: str | Path, backend: str, meta: dict) -> dict:
    """What identifies a model in results: its path, the sha256 of its weight files, its
    certainty threshold, the backend and this package's version."""
    path = Path(path)
    names = [f"{n}.onnx" for n in NETWORKS] if backend == "onnx" else ["model.safetensors"]
    files = [path / n for n in names]
    h = hashlib.sha256()
    for f in files:
        h.update(f.read_bytes())
    return {
        "path": str(path),
        "weights_sha256": h.hexdigest(),
        "certainty_threshold": float(meta["certainty_threshold"]),
        "backend": backend,
        "multigrasp": __version__,
    }


class Recaller:
    """Load a model directory once, then recall on as many frames as you like."""

    def __init__(
        self,
        nets: dict,
        meta: dict,
        device: str = "cpu",
        identity: dict | None = None,
        max_pixels: int = MAX_FRAME_PIXELS,
    ):
        self.nets, self.meta, self.device = nets, meta, torch.device(device)
        self.identity = identity or {}  # which model made the results (recall.json)
        self.max_pixels = max_pixels
        self._table = None  # (intrinsics, (plane, inlier share)) of the last frame
        # numpy's BLAS threads spin after each small product of the object finding and
        # the grasp pose and starve the networks' threads on a small CPU: recall keeps
        # them to one (2 x faster networks on 2 cores, `multigrasp bench`)
        self._blas = ThreadpoolController()
        self.norm = meta["norm"]
        self.threshold = float(meta["certainty_threshold"])
        cfg = meta.get("dataset_config", {})
        self.crop_size_m = float(cfg.get("crop_size_m", CROP_SIZE_M))
        self.crop_px = int(cfg.get("crop_px", CROP_PX))

    @classmethod
    def load(
        cls,
        model_dir: str | Path | None = None,
        device: str = "cpu",
        backend: str = "auto",
        threads: int | None = None,
    ) -> Recaller:
        """``model_dir=None`` loads the model shipped inside the package.

        ``backend``: "onnx" runs the ``NAME.onnx`` files of the directory (written by
        ``multigrasp export --onnx``; the shipped model has them) with ONNX Runtime,
        "torch" its safetensors weights with PyTorch, "auto" (the default) ONNX Runtime
        where it is installed and the files are there, else PyTorch: both compute the
        same function (tested). ``threads``: ONNX Runtime's threads (torch's are
        process-wide: ``set_threads``)."""
        if backend not in BACKENDS:
            raise MultigraspError(f"backend must be one of {BACKENDS}, not {backend!r}")
        path = Path(model_dir) if model_dir is not None else SHIPPED_MODEL
        if backend == "auto":
            backend = "onnx" if device == "cpu" and onnx_ready(path) else "torch"
        if backend == "onnx":
            from multigrasp.export import load_onnx_nets

            nets, meta = load_onnx_nets(path, threads)
            return cls(nets, meta, "cpu", model_identity(path, "onnx", meta))
        nets, meta = load_model_dir(path, device)
        nets = {n: for_inference(net) for n, net in nets.items()}
        return cls(nets, meta, device, model_identity(path, "torch", meta))

    # ---------------------------------------------------------------- frames

    def crop_frame(self, depth, intrinsics=None, object_box=None, object_pixel=None) -> FrameCrop:
        """Find the object and cut the network's view of it. ``depth``: millimetres
        (uint16 or float, 0 / NaN = invalid; ``frames.to_millimetres`` converts others)."""
        depth = np.asarray(depth)
        check_size(depth.shape, "frame", self.max_pixels)
        depth = to_millimetres(depth, unit="mm", name="frame")
        h, w = depth.shape
        if object_box is not None:
            object_box = check_box(object_box, w, h)
        if (h, w) == (self.crop_px, self.crop_px) and object_box is None:
            # already an object image: one crop pixel per pixel
            return FrameCrop(Crop(0.0, 0.0, 1.0, 1.0, self.crop_px), depth, None, intrinsics)
        K = intrinsics or guess_intrinsics((h, w))
        if K is None:
            raise FrameError(
                f"a {w}x{h} frame needs intrinsics (fx, fy, cx, cy) to be cropped "
                "to the model's metric size; pass intrinsics / --intrinsics K.json"
            )
        if (K.width, K.height) != (w, h):
            raise FrameError(
                f"intrinsics are for {K.width}x{K.height} frames, this frame is {w}x{h}"
            )
        masks = find_objects(
            depth, K, box=object_box, pixel=object_pixel, plane=self._table_plane(depth, K)
        )
        if not masks and object_box is not None:
            raise FrameError(f"nothing stands above the table inside the box {object_box}")
        if not masks:
            raise FrameError("no object found above the table; give --box u0,v0,u1,v1")
        mask = masks[0]
        crop = object_crop(mask, depth, K, self.crop_size_m, self.crop_px)
        img, _ = resample(depth, crop)
        return FrameCrop(crop, img, mask, K, self._size_warnings(mask, depth, K))

    def _table_plane(self, depth_mm: np.ndarray, K: Intrinsics):
        """The table, fitted; or the previous frame's, checked and refitted, while the
        camera has not moved (same intrinsics, and the plane still holds its points)."""
        prev = self._table if self._table is not None and self._table[0] == K else None
        fit = fit_table_share(depth_mm, K, previous=prev[1] if prev else None)
        self._table = None if fit is None else (K, fit)
        return None if fit is None else fit[0]

    def _size_warnings(self, mask: np.ndarray, depth_mm: np.ndarray, K: Intrinsics) -> list:
        """A region wider than the crop is several touching objects or one larger than
        any the model was trained on: say so rather than recall on a cut view."""
        vs, us = np.nonzero(mask)
        z_m = float(np.median(depth_mm[vs, us])) / MM_PER_M
        extent = max((np.ptp(us) + 1) / K.fx, (np.ptp(vs) + 1) / K.fy) * z_m
        if extent <= self.crop_size_m:
            return []
        return [
            f"the object found spans {extent:.2f} m, more than the model's "
            f"{self.crop_size_m:.2f} m view: touching objects may have been merged, or it "
            "is larger than any training object; give --box around one object"
        ]

    # ---------------------------------------------------------------- recall

    @torch.no_grad()
    def recall(
        self,
        depth,
        intrinsics: Intrinsics | None = None,
        object_box=None,
        object_pixel=None,
        all_channels: bool = False,
    ) -> RecallResult:
        """Recall every channel's grasping method from one frame, best first."""
        with self._blas.limit(limits=1, user_api="blas"):
            return self._recall(depth, intrinsics, object_box, object_pixel, all_channels)

    def _recall(self, depth, intrinsics, object_box, object_pixel, all_channels):
        t0 = time.perf_counter()
        f = self.crop_frame(depth, intrinsics, object_box, object_pixel)
        return self._finish(f, {"crop": time.perf_counter() - t0}, all_channels, t0)

    def _finish(self, f: FrameCrop, timings: dict, all_channels: bool, t0: float):
        """The networks on a cropped frame, and everything mapped back to the frame."""
        methods, net_timings = self.recall_crops([f.depth_mm], all_channels)
        result = RecallResult(
            methods[0],
            f.crop,
            f.depth_mm,
            f.mask,
            f.intrinsics,
            {**timings, **net_timings},
            f.warnings,
        )
        t1 = time.perf_counter()
        self._to_frame(result)
        result.timings["to_frame"] = time.perf_counter() - t1
        result.timings["total"] = time.perf_counter() - t0
        return result

    @torch.no_grad()
    def stream(self, frames, intrinsics=None, object_box=None, all_channels=False, errors="raise"):
        """Recall on a sequence of frames, in order, two at a time: the object of frame
        n + 1 is found and cropped (and, for a lazy iterable, the frame read) on a
        second thread while the networks run on frame n.

        ``frames``: depth arrays (mm), or (depth, intrinsics) pairs; ``intrinsics`` is
        used where a frame brings none. With ``errors="yield"``, a frame that fails (or
        an exception the iterable yields in its place) is yielded as its
        ``MultigraspError`` and the stream goes on; with "raise", it is raised.
        Each result's ``timings["total"]`` is its own latency, from the start of its
        cropping to its end; the stream's rate is frames over wall time.
        """
        from concurrent.futures import ThreadPoolExecutor

        it = iter(frames)
        end = object()

        def prepare():
            t0 = time.perf_counter()
            item = next(it, end)
            if item is end or isinstance(item, Exception):
                return item, t0
            depth, K = item if isinstance(item, tuple) else (item, intrinsics)
            try:
                return self.crop_frame(depth, K, object_box), t0
            except MultigraspError as e:
                return e, t0

        with ThreadPoolExecutor(1) as pool, self._blas.limit(limits=1, user_api="blas"):
            pending = pool.submit(prepare)
            while True:
                f, t0 = pending.result()
                if f is end:
                    return
                pending = pool.submit(prepare)  # the next frame, while this one runs
                if isinstance(f, Exception):
                    if errors == "raise":
                        raise f
                    yield f
                    continue
                crop_s = time.perf_counter() - t0
                yield self._finish(f, {"crop": crop_s}, all_channels, t0)

    @torch.no_grad()
    def recall_many(
        self, depths, intrinsics=None, all_channels: bool = False
    ) -> list[RecallResult]:
        """Batch recall: every frame's object found and cropped, then the networks once on
        all crops. ``intrinsics``: one for all frames, or a list with one per frame."""
        Ks = intrinsics if isinstance(intrinsics, (list, tuple)) else [intrinsics] * len(depths)
        if len(Ks) != len(depths):
            raise MultigraspError(f"{len(depths)} frames but {len(Ks)} intrinsics")
        with self._blas.limit(limits=1, user_api="blas"):
            return self._recall_many(depths, Ks, all_channels)

    def _recall_many(self, depths, Ks, all_channels):
        t0 = time.perf_counter()
        cut = [self.crop_frame(d, K) for d, K in zip(depths, Ks)]
        t1 = time.perf_counter()
        methods, timings = self.recall_crops([f.depth_mm for f in cut], all_channels)
        share = {k: v / len(depths) for k, v in {"crop": t1 - t0, **timings}.items()}
        out = []
        for f, ms in zip(cut, methods):
            r = RecallResult(ms, f.crop, f.depth_mm, f.mask, f.intrinsics, dict(share), f.warnings)
            self._to_frame(r)
            out.append(r)
        for r in out:
            r.timings["total"] = (time.perf_counter() - t0) / len(depths)
        return out

    def inputs(self, crops_mm) -> tuple[torch.Tensor, torch.Tensor]:
        """Object images (S, S) in mm -> the networks' inputs (B, 1, S, S) and each image's
        reference depth (B,) mm, float32 on the model's device."""
        xs, refs = zip(*(normalise(np.asarray(c, np.float32), self.norm) for c in crops_mm))
        x = torch.from_numpy(np.stack(xs)[:, None]).to(self.device)
        return x, torch.tensor(refs, dtype=torch.float32, device=self.device)

    @torch.no_grad()
    def certainties(self, x: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
        """Phi on every channel: normalised images (B, 1, S, S), heatmaps (B, C, S, S) ->
        certainties (B, C) in (0, 1)."""
        B, C, S, _ = phi.shape
        logit = self.nets["certainty"](x.repeat_interleave(C, 0), phi.reshape(B * C, 1, S, S))
        return torch.sigmoid(logit).reshape(B, C)

    @torch.no_grad()
    def hand_shapes(self, x: torch.Tensor, heats: torch.Tensor, ref_mm: torch.Tensor):
        """psi: images (N, 1, S, S), heatmaps (N, 1, S, S), reference depths (N,) mm ->
        hand region (N, S, S) bool and hand depth (N, S, S) mm."""
        out = self.nets["hand"](x, heats)
        depth = ref_mm[:, None, None] + self.norm.scale_mm * out["depth"]
        if "region_logit" in out:
            region = torch.sigmoid(out["region_logit"]) > self.nets["hand"].cfg.region_threshold
        else:  # a depth-only network (the Fig. 4 ablation) draws the background far away
            region = depth < 0.5 * HAND_BACKGROUND_MM
        return region, depth

    @torch.no_grad()
    def recall_crops(self, crops_mm: list[np.ndarray], all_channels: bool = False):
        """The networks on a batch of object images (S, S) mm -> methods per image, timings."""
        t0 = time.perf_counter()
        x, refs = self.inputs(crops_mm)
        t1 = time.perf_counter()
        phi = self.nets["position"](x)  # (B, C, S, S)
        B, C, S, _ = phi.shape
        t2 = time.perf_counter()
        cert = self.certainties(x, phi)
        if not (torch.isfinite(phi).all() and torch.isfinite(cert).all()):
            raise MultigraspError(
                f"the model {self.identity.get('path', '')} gave non-finite heatmaps or "
                "certainties on this frame; its weights or normalisation are broken: retrain "
                "it or use another model"
            )
        t3 = time.perf_counter()
        want = torch.ones_like(cert, dtype=torch.bool) if all_channels else cert > self.threshold
        hands = {}
        if want.any():
            sel = want.flatten()
            ref = refs.repeat_interleave(C)[sel]
            region, depth = self.hand_shapes(
                x.repeat_interleave(C, 0)[sel], phi.reshape(B * C, 1, S, S)[sel], ref
            )
            for j, flat in enumerate(torch.nonzero(sel)[:, 0].tolist()):
                hands[flat] = (region[j].cpu().numpy(), depth[j].cpu().numpy())
        t4 = time.perf_counter()
        phi_np, cert_np = phi.contiguous().cpu().numpy(), cert.cpu().numpy()
        uv = peaks(phi).cpu().numpy().astype(np.float64)  # (B, C, 2)
        results = []
        for b in range(B):
            ms = []
            for c in range(C):
                m = GraspMethod(
                    channel=c,
                    uv_crop=uv[b, c].copy(),
                    uv_frame=uv[b, c].copy(),
                    point_m=None,
                    heatmap=phi_np[b, c],
                    certainty=float(cert_np[b, c]),
                    graspable=bool(cert_np[b, c] > self.threshold),
                )
                if b * C + c in hands:
                    region, dmm = hands[b * C + c]
                    m.hand_mask = region
                    m.hand_depth_mm = np.where(region, dmm, np.nan).astype(np.float32)
                ms.append(m)
            results.append(sorted(ms, key=lambda m: -m.certainty))
        timings = {"normalise": t1 - t0, "position": t2 - t1, "certainty": t3 - t2, "hand": t4 - t3}
        return results, timings

    def _to_frame(self, r: RecallResult) -> None:
        """Frame pixels, 3-D grasp points and hand point clouds of every method."""
        obj = self.object_points(r, only_object=True)
        for m in r.methods:
            m.uv_frame = r.crop.to_frame(m.uv_crop)
            if r.intrinsics is None:
                continue
            v, u = int(m.uv_crop[1]), int(m.uv_crop[0])
            z = r.object_depth_mm[v, u]
            if not z > 0:  # a hole at the peak: nearest valid depth of the crop
                vs, us = np.nonzero(r.object_depth_mm > 0)
                k = np.argmin((vs - v) ** 2 + (us - u) ** 2)
                z = r.object_depth_mm[vs[k], us[k]]
            m.point_m = unproject(m.uv_frame, z / MM_PER_M, r.intrinsics)
            if m.hand_mask is not None and m.hand_mask.any():
                m.hand_points_m = crop_points(m.hand_depth_mm, r.crop, r.intrinsics, m.hand_mask)
                if m.graspable:
                    m.grasp_pose = estimate_grasp_pose(m.hand_points_m, obj, m.point_m)
        self._distinct(r)

    def _distinct(self, r: RecallResult) -> None:
        """Each graspable method once, with a hand: a method whose hand network drew
        (almost) no hand is not graspable, and one at the place of a more certain one
        (3-D points within ``DUPLICATE_MM``, hands overlapping by ``DUPLICATE_OVERLAP``) is
        folded into it, its channel listed there. ``reason`` says which."""
        mm_per_px = MM_PER_M * self.crop_size_m / self.crop_px
        kept: list[GraspMethod] = []
        for m in r.methods:  # most certain first
            m.channels = [m.channel]
            if not m.graspable:
                continue
            if m.hand_mask is None or m.hand_mask.sum() < MIN_HAND_POINTS:
                m.graspable, m.grasp_pose = False, None
                m.reason = "the hand network drew no hand for it"
                continue
            for k in kept:
                if m.point_m is not None and k.point_m is not None:
                    d_mm = MM_PER_M * float(np.linalg.norm(m.point_m - k.point_m))
                else:
                    d_mm = mm_per_px * float(np.linalg.norm(m.uv_crop - k.uv_crop))
                inter = np.logical_and(m.hand_mask, k.hand_mask).sum()
                share = inter / max(min(m.hand_mask.sum(), k.hand_mask.sum()), 1)
                if d_mm <= DUPLICATE_MM and share >= DUPLICATE_OVERLAP:
                    m.graspable, m.grasp_pose = False, None
                    m.reason = f"the same grasp as channel {k.channel}"
                    k.channels.append(m.channel)
                    break
            else:
                kept.append(m)

    def object_points(self, r: RecallResult, only_object: bool = False) -> np.ndarray:
        """The object image as a point cloud (N, 3), camera frame, for figures and PLY;
        ``only_object``: the pixels of the object found (no table), where it was found."""
        if r.intrinsics is None:
            return np.zeros((0, 3))
        keep = r.object_depth_mm > 0
        if only_object and r.object_mask is not None:
            S = r.crop.size
            vs, us = np.mgrid[0:S, 0:S]
            uv = np.rint(r.crop.to_frame(np.stack([us.ravel(), vs.ravel()], 1).astype(float)))
            h, w = r.object_mask.shape
            fu, fv = (
                np.clip(uv[:, 0].astype(int), 0, w - 1),
                np.clip(uv[:, 1].astype(int), 0, h - 1),
            )
            keep &= r.object_mask[fv, fu].reshape(S, S)
        return crop_points(np.where(keep, r.object_depth_mm, 0.0), r.crop, r.intrinsics)
