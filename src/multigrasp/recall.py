"""Recall several grasping methods from one depth frame (the paper's Fig. 1).

frame -> object found and cropped (fixed metric size, holes filled) -> phi: C heatmaps
-> Phi: certainty of each -> threshold -> psi: hand shape of the graspable ones ->
everything mapped back to the frame, and to 3-D when the intrinsics are known.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import ThreadpoolController

from multigrasp.assets import SHIPPED_MODEL
from multigrasp.camera import (
    Crop,
    Intrinsics,
    as_intrinsics,
    crop_points,
    mask_box,
    mask_depths,
    object_crop,
    resample,
)
from multigrasp.conventions import CROP_PX, CROP_SIZE_M, HAND_BACKGROUND_MM, MM_PER_M
from multigrasp.errors import MultigraspError
from multigrasp.frames.depth import (
    MAX_FRAME_PIXELS,
    FrameError,
    as_array,
    check_box,
    check_pixel,
    check_size,
    guess_intrinsics,
    to_millimetres,
)
from multigrasp.frames.objects import find_objects
from multigrasp.frames.segmenter import choose_segmenter
from multigrasp.frames.support import fit_table_share
from multigrasp.hand.configuration import back_off, decode, label_frame, surface_point
from multigrasp.hand.grasp_pose import MIN_HAND_POINTS, estimate_grasp_pose
from multigrasp.heatmaps import peaks
from multigrasp.models.blocks import for_inference
from multigrasp.models.io import load_model_dir, model_identity
from multigrasp.models.normalise import normalise
from multigrasp.models.pose import OFFSET_UNIT_M, method_heatmaps
from multigrasp.models.registry import NETWORKS
from multigrasp.results import (
    FrameCrop,
    GraspMethod,
    RecallResult,
    distinct_methods,
    not_on_others,
)

RECALL_THREADS = 1  # measured: benchmarks/threads.py, docs/recall.md
HAND_PEAK_SHARE = 0.6  # a hand none of whose pixels passes the region threshold is the
HAND_MIN_PEAK = 0.25  # pixels at this share of its likelihood's peak, where the peak
# reaches HAND_MIN_PEAK: the network sure of the place, unsure of the outline (a tab
# bowl's side: peak 0.41-0.46, 178-316 pixels above 0.3; docs/evaluation.md)
BACKENDS = ("auto", "onnx", "torch")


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


class Recaller:
    """Load a model directory once, then recall on as many frames as you like."""

    def __init__(
        self,
        nets: dict,
        meta: dict,
        device: str = "cpu",
        identity: dict | None = None,
        max_pixels: int = MAX_FRAME_PIXELS,
        segmenter=None,
    ):
        self.nets, self.meta, self.device = nets, meta, torch.device(device)
        self.segmenter = segmenter  # segmenter.Segmenter, or None: the geometric split
        self.identity = identity or {}  # which model made the results (recall.json)
        self.max_pixels = max_pixels
        self._table = None  # (intrinsics, (plane, inlier share)) of the last frame
        # psi and the pose network side by side on two cores: 18 % off a frame with ONNX
        # Runtime, nothing in a stream, whose second core crops the next frame (evaluation.md)
        self.overlap = (os.cpu_count() or 1) > 1
        self._side_pool = None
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
        segmenter: str | Path = "auto",
    ) -> Recaller:
        """``model_dir=None`` loads the model shipped inside the package.

        ``backend``: "onnx" runs the ``NAME.onnx`` files of the directory (written by
        ``multigrasp export --onnx``; the shipped model has them) with ONNX Runtime,
        "torch" its safetensors weights with PyTorch, "auto" (the default) ONNX Runtime
        where it is installed and the files are there, else PyTorch: both compute the
        same function (tested). ``threads``: ONNX Runtime's threads (torch's are
        process-wide: ``set_threads``). ``segmenter``: how touching objects are told
        apart, "auto" the directory's ``segmenter.safetensors``, or where it has none
        the shipped model's, "off" the geometric split, or a segmenter file."""
        if backend not in BACKENDS:
            raise MultigraspError(f"backend must be one of {BACKENDS}, not {backend!r}")
        path = Path(model_dir) if model_dir is not None else SHIPPED_MODEL
        if backend == "auto":
            from multigrasp.models.onnx import onnx_ready

            backend = "onnx" if device == "cpu" and onnx_ready(path) else "torch"
        if backend == "onnx":
            from multigrasp.models.onnx import load_onnx_nets

            nets, meta = load_onnx_nets(path, threads)
            identity = model_identity(path, "onnx", meta)
        else:
            nets, meta = load_model_dir(path, device)
            nets = {n: for_inference(net) for n, net in nets.items()}
            identity = model_identity(path, "torch", meta)
        seg = choose_segmenter(path, segmenter, backend == "onnx", threads)
        identity["segmenter"] = "off" if seg is None else seg.name
        return cls(nets, meta, "cpu" if backend == "onnx" else device, identity, segmenter=seg)

    # ---------------------------------------------------------------- frames

    def crop_frame(self, depth, intrinsics=None, object_box=None, object_pixel=None) -> FrameCrop:
        """Find the object and cut the network's view of it. ``depth``: millimetres
        (uint16 or float, 0 / NaN = invalid; ``frames.to_millimetres`` converts others)."""
        return self.crop_objects(depth, intrinsics, object_box, object_pixel, first=True)[0]

    def crop_objects(
        self, depth, intrinsics=None, object_box=None, object_pixel=None, first=False
    ) -> list[FrameCrop]:
        """Every object standing on the table (nearest the image centre first; with a box
        or pixel, the one there; ``first``: the first only), each cut like ``crop_frame``."""
        depth = as_array(depth)
        check_size(depth.shape, "frame", self.max_pixels)
        depth = to_millimetres(depth, unit="mm", name="frame")
        h, w = depth.shape
        if object_box is not None:
            object_box = check_box(object_box, w, h)
        if object_pixel is not None:
            object_pixel = check_pixel(object_pixel, w, h)
        if (h, w) == (self.crop_px, self.crop_px) and object_box is None:
            # already an object image: one crop pixel per pixel
            K = as_intrinsics(intrinsics, w, h)
            return [FrameCrop(Crop(0.0, 0.0, 1.0, 1.0, self.crop_px), depth, None, K)]
        K = as_intrinsics(intrinsics, w, h) or guess_intrinsics((h, w))
        if K is None:
            raise FrameError(
                f"a {w}x{h} frame needs intrinsics (fx, fy, cx, cy) to be cropped "
                "to the model's metric size; pass intrinsics / --intrinsics K.json"
            )
        if (K.width, K.height) != (w, h):
            raise FrameError(
                f"intrinsics are for {K.width}x{K.height} frames, this frame is {w}x{h}"
            )
        t0 = time.perf_counter()
        plane = self._table_plane(depth, K)
        t1 = time.perf_counter()
        masks = find_objects(
            depth, K, box=object_box, pixel=object_pixel, plane=plane, segmenter=self.segmenter
        )
        parts = {"crop.table": t1 - t0, "crop.objects": time.perf_counter() - t1}
        if not masks and object_box is not None:
            raise FrameError(f"nothing stands above the table inside the box {object_box}")
        if not masks:
            raise FrameError("no object found above the table; give --box u0,v0,u1,v1")
        out = []
        every = np.logical_or.reduce(masks) if len(masks) > 1 else None
        for mask in masks[:1] if first else masks:
            crop = object_crop(mask, depth, K, self.crop_size_m, self.crop_px)
            img, _ = resample(depth, crop)
            warn = self._size_warnings(mask, depth, K)
            normal, offset = (None, None) if plane is None else (plane[0], float(plane[1]))
            others = None if every is None else every & ~mask
            out.append(FrameCrop(crop, img, mask, K, warn, normal, offset, others, dict(parts)))
        return out

    @torch.no_grad()
    def recall_objects(self, depth, intrinsics=None, all_channels: bool = False):
        """Every object of the frame at once (the networks batched over them) -> one
        RecallResult per object, nearest the image centre first, ``object_id`` its rank
        in that order (per frame: ids are not tracked from frame to frame)."""
        with self._blas.limit(limits=1, user_api="blas"):
            t0 = time.perf_counter()
            out = self._batch(self.crop_objects(depth, intrinsics), all_channels, t0)
        for i, r in enumerate(out):
            r.object_id = i
        return out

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
        u0, v0, u1, v1 = mask_box(mask)
        z_m = float(np.median(mask_depths(mask, depth_mm))) / MM_PER_M
        extent = max((u1 - u0) / K.fx, (v1 - v0) / K.fy) * z_m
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
        return self._finish(f, {"crop": time.perf_counter() - t0, **f.timings}, all_channels, t0)

    def _finish(self, f: FrameCrop, timings: dict, all_channels: bool, t0: float):
        """The networks on a cropped frame, and everything mapped back to the frame."""
        methods, net_timings = self.recall_crops([f.depth_mm], all_channels)
        return self._mapped(f, methods[0], {**timings, **net_timings}, t0)

    def _mapped(self, f: FrameCrop, methods: list, timings: dict, t0: float) -> RecallResult:
        t1 = time.perf_counter()
        result = RecallResult.of(f, methods, timings)
        self._to_frame(result)
        result.timings["to_frame"] = time.perf_counter() - t1
        result.timings["total"] = time.perf_counter() - t0
        return result

    @torch.no_grad()
    def stream(self, frames, intrinsics=None, object_box=None, all_channels=False, errors="raise"):
        """Recall on a sequence of frames, in order, pipelined: the object of frame
        n + 1 is found and cropped (and, for a lazy iterable, the frame read) on a
        second thread while the networks run on frame n, and frame n - 1's methods are
        mapped back to its frame on a third.

        ``frames``: depth arrays (mm), or (depth, intrinsics) pairs; ``intrinsics`` is
        used where a frame brings none. With ``errors="yield"``, a frame that fails (or
        an exception the iterable yields in its place) is yielded as its
        ``MultigraspError`` and the stream goes on; with "raise", it is raised.
        Each result's ``timings["total"]`` is its own latency: its reading and cropping
        plus its networks and mapping, not the time it waited for the consumer; the
        stream's rate is frames over wall time.
        """
        from collections import deque
        from concurrent.futures import Future, ThreadPoolExecutor

        it = iter(frames)
        end = object()

        def prepare():  # -> (cropped frame, end or an error; seconds it took)
            t0 = time.perf_counter()
            item = next(it, end)
            if item is end or isinstance(item, Exception):
                return item, 0.0
            depth, K = item if isinstance(item, tuple) else (item, intrinsics)
            try:
                return self.crop_frame(depth, K, object_box), time.perf_counter() - t0
            except MultigraspError as e:
                return e, 0.0

        def ready(x):
            done = Future()
            done.set_result(x)
            return done

        with (
            ThreadPoolExecutor(1) as reader,
            ThreadPoolExecutor(1) as mapper,
            self._blas.limit(limits=1, user_api="blas"),
        ):
            pending, out = reader.submit(prepare), deque()
            while True:
                f, crop_s = pending.result()
                if f is end:
                    break
                pending = reader.submit(prepare)  # the next frame, while this one runs
                if isinstance(f, Exception):
                    if errors == "raise":
                        while out:  # the frames before it first
                            yield out.popleft().result()
                        raise f
                    out.append(ready(f))
                else:
                    # its latency: its own reading and cropping, its networks, its mapping
                    # (not the time it waited while the consumer handled the one before)
                    t0 = time.perf_counter() - crop_s
                    methods, timings = self.recall_crops([f.depth_mm], all_channels)
                    timings.update(crop=crop_s, **f.timings)
                    out.append(mapper.submit(self._mapped, f, methods[0], timings, t0))
                while out and (out[0].done() or len(out) > 1):
                    yield out.popleft().result()
            while out:
                yield out.popleft().result()

    @torch.no_grad()
    def recall_many(
        self, depths, intrinsics=None, all_channels: bool = False
    ) -> list[RecallResult]:
        """Batch recall: every frame's object found and cropped, then the networks once on
        all crops. ``intrinsics``: one for all frames, or a list with one per frame."""
        depths = list(depths)
        if not depths:
            return []
        Ks = intrinsics if isinstance(intrinsics, list) else [intrinsics] * len(depths)
        if len(Ks) != len(depths):
            raise MultigraspError(f"{len(depths)} frames but {len(Ks)} intrinsics")
        with self._blas.limit(limits=1, user_api="blas"):
            return self._recall_many(depths, Ks, all_channels)

    def _recall_many(self, depths, Ks, all_channels):
        t0 = time.perf_counter()
        cut = [self.crop_frame(d, K) for d, K in zip(depths, Ks)]
        return self._batch(cut, all_channels, t0)

    def _batch(self, cut: list[FrameCrop], all_channels: bool, t0: float) -> list:
        """The networks once on every cropped view -> one RecallResult each, the batch's
        timings (from ``t0``, cropping included) shared out evenly."""
        t1 = time.perf_counter()
        methods, timings = self.recall_crops([f.depth_mm for f in cut], all_channels)
        share = {k: v / len(cut) for k, v in {"crop": t1 - t0, **timings}.items()}
        out = []
        for f, ms in zip(cut, methods):
            r = RecallResult.of(f, ms, dict(share))
            self._to_frame(r)
            out.append(r)
        for r in out:
            r.timings["total"] = (time.perf_counter() - t0) / len(cut)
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
            region = hand_region(
                torch.sigmoid(out["region_logit"]), self.nets["hand"].cfg.region_threshold
            )
        else:  # a depth-only network (the Fig. 4 ablation) draws the background far away
            region = depth < 0.5 * HAND_BACKGROUND_MM
        return region, depth

    @torch.no_grad()
    def recall_crops(self, crops_mm: list[np.ndarray], all_channels: bool = False):
        """The networks on a batch of object images (S, S) mm -> methods per image, timings.
        With ``overlap`` (the default on a machine of two cores or more) the pose network
        runs on a second thread beside psi: the same outputs (tested), its time hidden."""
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
        # the pose network beside psi, on the second core: both need only phi and Phi
        pose_job = self._side().submit(self._poses, x, phi, cert) if self.overlap else None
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
        poses, pose_s = pose_job.result() if pose_job is not None else self._poses(x, phi, cert)
        t5 = time.perf_counter()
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
                m.pose_output = poses.get(b * C + c)
                if b * C + c in hands:
                    region, dmm = hands[b * C + c]
                    m.hand_mask = region
                    m.hand_depth_mm = np.where(region, dmm, np.nan).astype(np.float32)
                ms.append(m)
            results.append(sorted(ms, key=lambda m: -m.certainty))
        timings = {
            "normalise": t1 - t0,
            "position": t2 - t1,
            "certainty": t3 - t2,
            "hand": t4 - t3,
            "pose": t5 - t4,  # what the pose network adds after psi (all of it in sequence)
            "pose.network": pose_s,  # its own time, beside psi's when overlapped
        }
        return results, timings

    @torch.no_grad()
    def _poses(self, x: torch.Tensor, phi: torch.Tensor, cert: torch.Tensor):
        """The pose network on the graspable channels -> ({flat channel index: (6-D
        rotation, offset m, joints, scale)}, seconds it took)."""
        t0 = time.perf_counter()
        B, C, S, _ = phi.shape
        poses = {}
        graspable = (cert > self.threshold).flatten()
        if "pose" in self.nets and graspable.any():
            pose = self.nets["pose"]
            heats = method_heatmaps(
                pose.cfg,
                phi.reshape(B * C, 1, S, S)[graspable],
                peaks(phi).reshape(B * C, 2)[graspable],
            )
            out = pose(x.repeat_interleave(C, 0)[graspable], heats)
            d6, off, jnt, sc = (out[k].cpu().numpy() for k in NETWORKS["pose"].output_keys)
            if not all(np.isfinite(a).all() for a in (d6, off, jnt, sc)):
                raise MultigraspError(
                    f"the model {self.identity.get('path', '')} gave non-finite hand "
                    "configurations on this frame; its pose network is broken: retrain it "
                    "(multigrasp train --only pose --init MODEL) or use another model"
                )
            for j, flat in enumerate(torch.nonzero(graspable)[:, 0].tolist()):
                poses[flat] = (d6[j], OFFSET_UNIT_M * off[j], jnt[j], float(sc[j]))
        return poses, time.perf_counter() - t0

    def _side(self):
        """A second thread for the pose network (made on first use)."""
        if self._side_pool is None:
            from concurrent.futures import ThreadPoolExecutor

            self._side_pool = ThreadPoolExecutor(1, thread_name_prefix="multigrasp-pose")
        return self._side_pool

    def _to_frame(self, r: RecallResult) -> None:
        """Frame pixels, 3-D grasp points and hand point clouds of every method."""
        on = r.on_object() if r.intrinsics is not None else None
        for m in r.methods:
            m.uv_frame = r.crop.to_frame(m.uv_crop)
            if r.intrinsics is None:
                continue
            # on the object as seen: not the table through a handle's opening
            m.point_m = surface_point(
                r.object_depth_mm, m.uv_crop, r.crop, r.intrinsics, on, r.table_plane
            )
            if m.hand_mask is not None and m.hand_mask.any():
                m.hand_points_m = crop_points(m.hand_depth_mm, r.crop, r.intrinsics, m.hand_mask)
        if r.intrinsics is not None:
            # configurations first: whether two channels are one grasp asks their approach
            frame = self.nets["pose"].cfg.frame if "pose" in self.nets else "crop"
            Rc = label_frame(frame, r.crop, r.intrinsics, r.table_normal)
            for m in r.methods:
                if m.graspable and m.pose_output is not None:
                    m.configuration = decode(*m.pose_output, m.point_m, Rc)
        if r.others is not None:
            not_on_others(r.methods, r.object_mask, r.others)
        distinct_methods(r.methods, MM_PER_M * self.crop_size_m / self.crop_px)
        if r.intrinsics is None:
            return
        obj = None
        for m in r.methods:
            if not m.graspable:
                continue
            if m.configuration is not None:
                m.configuration = back_off(
                    m.configuration, r.object_depth_mm, r.crop, r.intrinsics, r.table_plane
                )
                m.grasp_pose = m.configuration.grasp_pose()
            elif m.hand_points_m is not None:  # a model without a pose network
                obj = r.object_points(only_object=True) if obj is None else obj
                m.grasp_pose = estimate_grasp_pose(m.hand_points_m, obj, m.point_m)


def hand_region(likelihood: torch.Tensor, threshold: float) -> torch.Tensor:
    """The hand region (N, S, S) bool from psi's region likelihood (N, S, S): above
    ``threshold``; where fewer than ``MIN_HAND_POINTS`` pixels pass it, the pixels at
    ``HAND_PEAK_SHARE`` of the likelihood's peak if that peak reaches ``HAND_MIN_PEAK``
    (else no hand: the method is not graspable)."""
    region = likelihood > threshold
    peak = likelihood.amax(dim=(1, 2))
    weak = (region.sum(dim=(1, 2)) < MIN_HAND_POINTS) & (peak >= HAND_MIN_PEAK)
    if weak.any():
        region[weak] = likelihood[weak] >= HAND_PEAK_SHARE * peak[weak, None, None]
    return region
