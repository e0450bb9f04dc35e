"""Units, frames and constants used everywhere (the one home for them).

- Depth on disk: uint16 millimetres, 0 = invalid. In memory: float32 millimetres
  unless a name ends in ``_m`` (metres).
- Pixels: ``(u, v)`` = (column, row), origin top-left, pixel centres at integer
  coordinates. Arrays are indexed ``[v, u]``.
- Camera frame (OpenCV): x right, y down, z forward. World frame: the table is
  the plane z = 0, +z up; objects stand on it with their axis at the origin.
- Heatmaps: float in [0, 1], peak 1 at the grasp pixel, Gaussian; stored uint8.
- Hand-shape images: depth in mm where the hand is visible, HAND_BACKGROUND_MM
  elsewhere (the paper's value).
"""

from __future__ import annotations

import numpy as np

DEPTH_DTYPE = np.uint16  # depth on disk, millimetres
INVALID_DEPTH = 0  # on-disk value of a pixel with no depth
HAND_BACKGROUND_MM = 5000.0  # depth of non-hand pixels in hand-shape images (paper Sec. 3.2)
HEATMAP_SIGMA_PX = 2.0  # std of the Gaussian grasp-position heatmap, crop pixels
HEATMAP_SCALE = 255  # uint8 heatmap value of 1.0

CROP_SIZE_M = 0.32  # metric width of the square object crop
CROP_PX = 64  # network resolution of the crop

CERTAINTY_THRESHOLD = 0.5  # graspable when certainty is above this (paper Sec. 3.3)
BINARY_THRESHOLD = 0.5  # Binary() of Eq. 2: a heatmap pixel counts where it exceeds this
CERTAINTY_TOL_PX = 2.0  # a channel is labelled graspable when its peak is this close to an
# afforded place (crop pixels; training labels and evaluation share it)
HIT_TOL_PX = 3.0  # evaluation: a recalled peak "hits" a place within this many crop pixels
SCAN_VIEWS = 32  # evaluation: views rendered of each scanned mesh (at 8, two models' order
# could turn on one or two views; docs/evaluation.md)

PENETRATION_TOL_M = 0.002  # hand may sink this far into the object at most
CONTACT_TOL_M = 0.001  # a capsule this close to the surface touches it

MM_PER_M = 1000.0
MS_PER_S = 1000.0


def depth_to_disk(depth_mm: np.ndarray) -> np.ndarray:
    """Float millimetres (NaN or <= 0 = invalid) -> uint16 millimetres, 0 invalid."""
    d = np.nan_to_num(np.asarray(depth_mm, dtype=np.float64), nan=0.0)
    d = np.where(d > 0, np.rint(d), 0)
    return np.clip(d, 0, np.iinfo(DEPTH_DTYPE).max).astype(DEPTH_DTYPE)


def heatmap_to_disk(heatmap: np.ndarray) -> np.ndarray:
    """Float heatmap in [0, 1] -> uint8."""
    return np.clip(np.rint(np.asarray(heatmap) * HEATMAP_SCALE), 0, HEATMAP_SCALE).astype(np.uint8)


def heatmap_from_disk(heatmap: np.ndarray) -> np.ndarray:
    """uint8 heatmap -> float32 in [0, 1]."""
    return np.asarray(heatmap, dtype=np.float32) / HEATMAP_SCALE


# Defaults the command line shows (kept here, light, so that --help needs no torch)
RECALL_THREADS = 1  # torch threads of recall: measured, benchmarks/threads.py, docs/recall.md
TRAIN_THREADS = 1  # torch threads of `multigrasp train`: measured, docs/training.md
MAX_FRAME_PIXELS = 4096 * 4096  # larger frames are refused (raise it with max_pixels)
