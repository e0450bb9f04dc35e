"""A learned object splitter: which object each pixel of a cluttered table belongs to.

The object finder (``frames.objects.find_objects``) finds the regions standing on the table;
touching objects share one region. The segmenter cuts a region between its objects. A
small residual U-Net sees the frame's objects on a metric grid (``GRID_MM`` a cell at
their median depth, so that every camera and distance looks alike) and gives, per cell,
whether it is an object's and the offset from it to the centre of the object it belongs
to (the centre of that object's seen cells). It sees every valid cell of the grid, the
table's too, so it also finds an object's lowest centimetre, which the finder's height
threshold gives to the table. Cells vote for centres; each peak of the votes is an
object, each cell goes to the peak nearest its vote, each pixel of a region takes the
label of its cell (pieces under ``frames.masks.MIN_OBJECT_PX`` join their nearest neighbour),
and an object's pixels below the finder's threshold (``LOW_M`` above the table) join
its mask. The idea is that of centre-voting instance segmentation (e.g. the
seeding network of Xie et al., "Unseen Object Instance Segmentation for Robotic
Environments", T-RO 2021); the network and the rules here are our own.

It is trained on rendered tables of 2-6 touching or nearby objects of the training
types (``multigrasp train-segmenter``; ``training/segmenter.py``) and stored beside a
model's networks as ``segmenter.safetensors`` (weights, its config as metadata).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from multigrasp.assets import SHIPPED_MODEL
from multigrasp.frames.masks import opened
from multigrasp.frames.objects import objects_mask
from multigrasp.frames.support import height_map, standing_mask
from multigrasp.models.blocks import for_inference
from multigrasp.models.onnx import onnx_segmenter
from multigrasp.models.segmenter import (
    FILE,
    OFFSET_UNIT,
    SegmenterNet,
    read_segmenter,
)

GRID_MM = 4.0  # one grid cell at the objects' median depth
MARGIN_MM = 12.0  # the grid reaches this far past the objects seen: enough for their
# low pixels (LOW_M); 60 mm (before) found as many objects whole on clutter tables and
# gave the network 2-3 x the cells (docs/evaluation.md, the segmenter's grid)
HEIGHT_UNIT_M = 0.1  # input scale of heights above the table and relative depths
PEAK_SIGMA = 1.5  # cells: the votes are smoothed with this Gaussian before peaks are found
PEAK_MIN_VOTES = 15.0  # a peak needs about this many votes to be an object
PEAK_WINDOW = 5  # cells: a peak is the largest vote in this window
LOW_M = (0.004, 0.03)  # an object's pixels this high join its mask (below the finder's
# threshold, support.TABLE_TOL_MM * 1.5, they are the table's; under 4 mm they are the
# table's as far as the sensor can tell)
ABOVE_PAD_PX = 4  # the object mask is computed this far past the window


@dataclass
class Grid:
    """The segmenter's view of a frame: ``x`` (INPUTS, h, w) features over the frame's
    ``window`` (slices), resampled by ``scale`` cells per pixel; ``height_m`` the
    window's pixels' heights above the table."""

    x: np.ndarray
    window: tuple[slice, slice]
    scale: float
    height_m: np.ndarray | None = None

    def to_frame(self, cells: np.ndarray) -> np.ndarray:
        """A (h, w) map of cells -> the window's pixels: each pixel takes the cell whose
        sample (``from_frame``'s pixel) lies nearest it. (OpenCV's nearest-neighbour
        resize back would take the cell at or before each pixel: a shift of up to a cell,
        which cost 5 points of objects found whole with perfect cell labels.)"""
        rows, cols = self.window
        h, w = cells.shape
        iv = _nearest_sample(rows.stop - rows.start, h)
        iu = _nearest_sample(cols.stop - cols.start, w)
        return cells[iv[:, None], iu[None, :]]

    def from_frame(self, image: np.ndarray) -> np.ndarray:
        """The window of a frame-sized map -> cells (nearest pixel)."""
        h, w = self.x.shape[1:]
        return cv2.resize(image[self.window], (w, h), interpolation=cv2.INTER_NEAREST)


def _nearest_sample(n: int, m: int) -> np.ndarray:
    """For each of ``n`` pixels, the index of the nearest of the ``m`` pixels that OpenCV's
    nearest-neighbour resize from ``n`` to ``m`` samples."""
    row = np.arange(n, dtype=np.float32)[None]
    at = cv2.resize(row, (m, 1), interpolation=cv2.INTER_NEAREST)[0]
    return np.searchsorted((at[1:] + at[:-1]) / 2, np.arange(n), side="right")


def frame_grid(depth_mm: np.ndarray, K, plane, along=None, core=None) -> Grid | None:
    """The grid of a frame whose table is ``plane`` (n, c) (None when nothing stands on
    it), over the cleaned object mask (the sensor's isolated noise would widen the
    window) and ``MARGIN_MM`` around it. Features: height above the table, the finder's
    object mask, depth relative to the objects' median (heights and depths in
    ``HEIGHT_UNIT_M``) and the valid pixels. ``along`` and ``core``, the finder's
    heights (``support.height_map``) and cleaned mask of this frame, are reused when given."""
    depth_mm = np.asarray(depth_mm, dtype=np.float32)
    c = float(plane[1])
    if along is None:
        along = height_map(depth_mm, K, plane)
    if core is None:
        core = opened(standing_mask(depth_mm > 0, along, c))
    x, y, bw, bh = cv2.boundingRect(core.view(np.uint8))
    if bw * bh == 0:
        return None
    vs, us = np.nonzero(core[y : y + bh, x : x + bw])  # in its box: 10 x faster than the frame
    vs, us = vs + y, us + x
    med = float(np.median(depth_mm[vs, us]))
    scale = med / K.fx / GRID_MM
    m = int(MARGIN_MM / GRID_MM / scale)
    h, w = depth_mm.shape
    window = (
        slice(max(0, vs.min() - m), min(h, vs.max() + m + 1)),
        slice(max(0, us.min() - m), min(w, us.max() + m + 1)),
    )
    d, hw = depth_mm[window], along[window]
    # the object mask of the window and a few pixels around (the dilation that bridges
    # a floor's rim reaches 2): the floors that objects enclose lie inside their box
    rows, cols = window
    p = ABOVE_PAD_PX
    big = np.s_[max(0, rows.start - p) : rows.stop + p, max(0, cols.start - p) : cols.stop + p]
    a = objects_mask(depth_mm[big] > 0, along[big], c)
    r0, c0 = rows.start - big[0].start, cols.start - big[1].start
    a = a[r0 : r0 + d.shape[0], c0 : c0 + d.shape[1]]
    return _grid(d, med, window, scale, hw - c, a)


def _grid(d, med: float, window, scale: float, height_m: np.ndarray, above: np.ndarray) -> Grid:
    unit_mm = HEIGHT_UNIT_M * 1000.0
    valid = d > 0
    height = np.clip(height_m / HEIGHT_UNIT_M, -1, 3) * valid
    rel = np.clip((d - med) / unit_mm, -3, 3) * valid
    f = np.stack([height, above, rel, valid], axis=-1).astype(np.float32)
    size = (max(1, round(f.shape[1] * scale)), max(1, round(f.shape[0] * scale)))
    x = cv2.resize(f, size, interpolation=cv2.INTER_NEAREST).transpose(2, 0, 1)
    return Grid(np.ascontiguousarray(x), window, scale, height_m)


def targets(grid: Grid, instances: np.ndarray):
    """Training targets from a frame's instance image (0 none, i object i) on the valid
    cells: (labels (h, w), offsets (2, h, w) in ``OFFSET_UNIT`` cells)."""
    labels = grid.from_frame(instances) * (grid.x[3] > 0)
    offsets = np.zeros((2, *labels.shape), np.float32)
    vv, uu = np.mgrid[0 : labels.shape[0], 0 : labels.shape[1]].astype(np.float32)
    for i in np.unique(labels):
        if i == 0:
            continue
        m = labels == i
        offsets[0][m] = (uu[m].mean() - uu[m]) / OFFSET_UNIT
        offsets[1][m] = (vv[m].mean() - vv[m]) / OFFSET_UNIT
    return labels, offsets


def cluster(out: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Labels (h, w) from the network's output (3, h, w) on the cells of ``mask``: 0
    where no object, k for the k-th peak of the votes."""
    fg = (out[0] > 0) & mask
    fv, fu = np.nonzero(fg)
    labels = np.zeros(mask.shape, np.int32)
    if len(fv) == 0:
        return labels
    cu = fu + out[1][fg] * OFFSET_UNIT
    cv = fv + out[2][fg] * OFFSET_UNIT
    h, w = mask.shape
    votes = np.zeros((h, w), np.float32)
    iv = np.clip(np.rint(cv).astype(int), 0, h - 1)
    iu = np.clip(np.rint(cu).astype(int), 0, w - 1)
    np.add.at(votes, (iv, iu), 1.0)
    votes = cv2.GaussianBlur(votes, (0, 0), PEAK_SIGMA)
    peaks = votes == cv2.dilate(votes, np.ones((PEAK_WINDOW, PEAK_WINDOW), np.uint8))
    # a Gaussian's peak is its mass over 2 pi sigma^2
    peaks &= votes * (2 * np.pi * PEAK_SIGMA**2) >= PEAK_MIN_VOTES
    pv, pu = np.nonzero(peaks)
    if len(pv) == 0:
        return labels
    d2 = (cu[:, None] - pu[None]) ** 2 + (cv[:, None] - pv[None]) ** 2
    labels[fv, fu] = d2.argmin(axis=1) + 1
    return labels


def _nearest_fill(labels: np.ndarray, region: np.ndarray) -> np.ndarray:
    """Every pixel of ``region`` takes the label of the nearest labelled pixel."""
    missing = (labels == 0).astype(np.uint8)
    if not missing.any() or missing.all():
        return labels * region
    # each pixel's nearest zero of ``missing`` (a labelled pixel), by index
    _, idx = cv2.distanceTransformWithLabels(
        missing, cv2.DIST_L2, 5, labelType=cv2.DIST_LABEL_PIXEL
    )
    zv, zu = np.nonzero(missing == 0)
    return labels[zv, zu][idx - 1] * region


class Segmenter:
    """A trained ``SegmenterNet`` and the rules that turn its output into masks."""

    def __init__(self, net: SegmenterNet, name: str = "segmenter", session=None):
        self.net = net.eval()
        self.name = name  # where it came from (recall.json)
        self.session = session  # ONNX Runtime's session of the same network, or None

    def outputs(self, x: np.ndarray) -> np.ndarray:
        """The network on one grid's features (INPUTS, h, w) -> (3, h, w). The grid is
        padded with empty cells to a multiple of the network's stride, as its training
        crops are: on other sizes its down- and up-sampling fall out of step and the
        offsets (the votes) lean 1.5-2 cells up and left (measured on rendered tables)."""
        c, h, w = x.shape
        padded = np.zeros((1, c, self.net.round_up(h), self.net.round_up(w)), np.float32)
        padded[0, :, :h, :w] = x
        if self.session is not None:
            out = self.session.run(None, {"grid": padded})[0][0]
        else:
            with torch.inference_mode():
                out = self.net(torch.from_numpy(padded))[0].numpy()
        return np.ascontiguousarray(out[:, :h, :w])

    def labels(self, grid: Grid) -> np.ndarray:
        return cluster(self.outputs(grid.x), grid.x[3] > 0)

    def split(
        self, depth_mm: np.ndarray, K, plane, regions, min_px: int, along=None, core=None
    ) -> list:
        """Each of ``regions`` (frame-sized masks of one frame) cut into one mask per
        object the segmenter sees in it, in order; pieces under ``min_px`` pixels join
        their nearest neighbour. A region stays whole where it holds one object or none.
        Each object's low pixels (below the finder's threshold, ``LOW_M``) outside every
        region join its largest piece. ``along`` and ``core``: the finder's, reused."""
        grid = frame_grid(depth_mm, K, plane, along, core)
        if grid is None:
            return list(regions)
        cells = self.labels(grid)
        frame = np.zeros(depth_mm.shape, np.int32)
        frame[grid.window] = grid.to_frame(cells) * (depth_mm[grid.window] > 0)
        pieces = [p for region in regions for p in _cut(frame, region, min_px)]
        low = np.zeros(depth_mm.shape, bool)
        low[grid.window] = (grid.height_m >= LOW_M[0]) & (grid.height_m < LOW_M[1])
        if regions:
            low &= ~np.logical_or.reduce(regions)
        largest: dict[int, int] = {}
        for j, (mask, k) in enumerate(pieces):
            if k and (k not in largest or mask.sum() > pieces[largest[k]][0].sum()):
                largest[k] = j
        masks = [mask for mask, _ in pieces]
        for k, j in largest.items():
            masks[j] = masks[j] | (low & (frame == k))
        return masks


def _cut(frame: np.ndarray, region: np.ndarray, min_px: int) -> list:
    """``region`` cut by the labels of ``frame`` -> [(mask, label)], label 0 where the
    segmenter labelled none of it."""
    x, y, w, h = cv2.boundingRect(region.view(np.uint8))
    box = np.s_[y : y + h, x : x + w]
    inside = region[box]
    lab = frame[box] * inside
    for _ in range(3):
        ids, counts = np.unique(lab[inside], return_counts=True)
        small = ids[(ids > 0) & (counts < min_px)]
        lab[np.isin(lab, small)] = 0
        lab = _nearest_fill(lab, inside)
        if not len(small):
            break
    ids = [i for i in np.unique(lab[inside]) if i > 0]
    if len(ids) <= 1:
        return [(region, int(ids[0]) if ids else 0)]
    pieces = []
    for i in ids:
        m = np.zeros_like(region)
        m[box] = lab == i
        pieces.append((m, int(i)))
    return pieces


def load_segmenter(path: str | Path, onnx: bool = False, threads: int | None = None) -> Segmenter:
    """A segmenter from a file ``save_segmenter`` wrote, for inference. Raises
    SegmenterError with advice for a missing, corrupt or foreign file. ``onnx``: run it
    with ONNX Runtime (``threads`` threads) where ``ONNX_FILE`` beside it was exported
    from it."""
    path = Path(path)
    net = read_segmenter(path)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()[:16]
    session = None
    if onnx:
        session = onnx_segmenter(path, threads)
    name = f"{path.name} sha256:{digest}" + (" (onnx)" if session is not None else "")
    # batch norm folded, channels-last: the same labels, 20 % faster on the sample frames
    return Segmenter(for_inference(net), name, session)


def choose_segmenter(
    model_dir: str | Path, which: str | Path = "auto", onnx: bool = False, threads=None
) -> Segmenter | None:
    """The segmenter that ``which`` names: "auto" ``model_dir``'s ``FILE``, or where it
    has none the shipped model's (it does not depend on the networks); "off" None (the
    geometric split); else a segmenter file. ``onnx``, ``threads``: as ``load_segmenter``."""

    if str(which) == "off":
        return None
    if str(which) == "auto":
        for path in (Path(model_dir) / FILE, SHIPPED_MODEL / FILE):
            if path.exists():
                return load_segmenter(path, onnx, threads)
        return None
    return load_segmenter(which, onnx, threads)
