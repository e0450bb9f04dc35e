"""Recall several grasping methods from one depth frame (the paper's Fig. 1).

frame -> object found and cropped (fixed metric size, holes filled) -> phi: C heatmaps
-> Phi: certainty of each -> threshold -> psi: hand shape of the graspable ones ->
everything mapped back to the frame, and to 3-D when the intrinsics are known.
"""

from __future__ import annotations

import os
import time
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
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
from multigrasp.conventions import CROP_PX, CROP_SIZE_M, MM_PER_M, RECALL_THREADS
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
from multigrasp.hand.configuration import back_off, decode
from multigrasp.hand.grasp_pose import estimate_grasp_pose
from multigrasp.hand.pose_labels import label_frame
from multigrasp.hand.surface import surface_point
from multigrasp.models.blocks import for_inference
from multigrasp.models.io import load_model_dir, model_identity
from multigrasp.models.onnx import load_onnx_nets, onnx_ready
from multigrasp.recall.networks import Networks
from multigrasp.recall.results import (
    FrameCrop,
    RecallResult,
    distinct_methods,
    not_in_view,
    not_on_others,
)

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


class Recaller(Networks):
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
            backend = "onnx" if device == "cpu" and onnx_ready(path) else "torch"
        if backend == "onnx":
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
            out.append(
                FrameCrop(crop, img, mask, K, warn, normal, offset, others, dict(parts), depth)
            )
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
        if r.intrinsics is not None:  # checked to be the frame's size when it was cropped
            not_in_view(r.methods, (r.intrinsics.height, r.intrinsics.width))
        if r.others is not None:
            not_on_others(r.methods, r.object_mask, r.others)
        if r.intrinsics is not None:
            # the configurations of the methods left, before folding: whether two
            # channels are one grasp asks their approach
            frame = self.nets["pose"].cfg.frame if "pose" in self.nets else "crop"
            Rc = label_frame(frame, r.crop, r.intrinsics, r.table_normal)
            for m in r.methods:
                if m.graspable and m.pose_output is not None:
                    m.configuration = decode(*m.pose_output, m.point_m, Rc)
        distinct_methods(r.methods, MM_PER_M * self.crop_size_m / self.crop_px)
        if r.intrinsics is None:
            return
        obj = None
        # a hand is cleared against what the camera sees: the whole frame where there is
        # one (a wrist or pre-grasp beyond the crop's edge, or a thin part the crop's
        # pixels blur), else the crop
        seen, crop, holes = r.object_depth_mm, r.crop, 0
        if r.frame_depth_mm is not None:
            seen, holes = r.frame_depth_mm, 2
            crop = Crop(0.0, 0.0, 1.0, 1.0, seen.shape[0])
        for m in r.methods:
            if not m.graspable:
                continue
            if m.configuration is not None:
                m.configuration = back_off(
                    m.configuration, seen, crop, r.intrinsics, r.table_plane, holes
                )
                m.grasp_pose = m.configuration.grasp_pose()
            elif m.hand_points_m is not None:  # a model without a pose network
                obj = r.object_points(only_object=True) if obj is None else obj
                m.grasp_pose = estimate_grasp_pose(m.hand_points_m, obj, m.point_m)
