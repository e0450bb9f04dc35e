"""Train-time augmentation (paper Sec. 3.2): 25 translations, rotation, scale.

One similarity transform about the crop centre is applied identically to the
object image, the heatmap and the hand images, and to every pixel coordinate
that travels with them. Never applied on disk, never to validation data.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from multigrasp.conventions import HAND_BACKGROUND_MM


@dataclass(frozen=True)
class AugmentConfig:
    """Ranges of the random transform (defaults: the paper's)."""

    shift_grid: int = 5  # translations on a shift_grid x shift_grid grid (25 patterns)
    shift_step_px: float = 2.0  # grid spacing in crop pixels
    rotation_deg: float = 20.0  # rotation drawn in +-rotation_deg
    scale: tuple[float, float] = (0.94, 1.06)


def random_transforms(rng: np.random.Generator, n: int, cfg: AugmentConfig = AugmentConfig()):
    """``n`` transforms at once: matrices M (n, 2, 2) and shifts t (n, 2) (u, v), each
    p_out = M (p_in - c) + c + t."""
    half = (cfg.shift_grid - 1) / 2
    t = (rng.integers(cfg.shift_grid, size=(n, 2)) - half) * cfg.shift_step_px
    a = np.deg2rad(rng.uniform(-cfg.rotation_deg, cfg.rotation_deg, n))
    s = rng.uniform(*cfg.scale, n)
    c, sn = s * np.cos(a), s * np.sin(a)
    M = np.stack([np.stack([c, -sn], -1), np.stack([sn, c], -1)], -2)
    return M, t.astype(np.float64)


def random_transform(rng: np.random.Generator, cfg: AugmentConfig = AugmentConfig()):
    """One transform of ``random_transforms``: M (2, 2) and t (2,)."""
    M, t = random_transforms(rng, 1, cfg)
    return M[0], t[0]


def transform_points(uv: np.ndarray, M: np.ndarray, t: np.ndarray, size: int) -> np.ndarray:
    """Move crop pixels (..., 2) = (u, v) with the transform (NaN stays NaN)."""
    c = 0.5 * (size - 1)
    return ((np.asarray(uv, dtype=np.float64) - c) @ M.T + c + t).astype(np.float32)


def warp(image: np.ndarray, M: np.ndarray, t: np.ndarray, order: int, fill: float | None):
    """Warp an (S, S) image (order 0: nearest neighbour, 1: bilinear); ``fill=None``
    repeats the border (depth), else a constant. OpenCV: about 8 x faster than
    scipy.ndimage's affine_transform, the same pixels at order 0."""
    size = image.shape[0]
    c = 0.5 * (size - 1)
    A = np.empty((2, 3))  # input -> output (u, v)
    A[:, :2], A[:, 2] = M, c + t - M @ np.array([c, c])
    flags = cv2.INTER_NEAREST if order == 0 else cv2.INTER_LINEAR
    if fill is None:
        return cv2.warpAffine(image, A, (size, size), flags=flags, borderMode=cv2.BORDER_REPLICATE)
    return cv2.warpAffine(
        image, A, (size, size), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=fill
    )


# the images a transform warps: (interpolation order, fill beyond the border; None
# repeats it). Depth and hand images nearest neighbour, so no depth mixes across edges
WARPS = {
    "depth_mm": (0, None),
    "object_mask": (0, 0.0),
    "heatmap": (1, 0.0),
    "hand_depth_mm": (0, HAND_BACKGROUND_MM),
    "hand_mask": (0, 0.0),
}


def augment_sample(sample: dict, M: np.ndarray, t: np.ndarray):
    """Apply the transform (M, t) (``random_transforms``') to a sample dict (see
    dataset.GraspDataset) in place: to those of its images and pixel positions it has
    (at least one image)."""
    size = next(v.shape[-1] for k, v in sample.items() if k in WARPS)
    for key, (order, fill) in WARPS.items():
        if key in sample:
            sample[key] = warp(sample[key], M, t, order, fill)
    for key in ("grasp_uv", "afforded_uv", "lookalike_uv"):
        if key in sample:
            sample[key] = transform_points(sample[key], M, t, size)
    sample["augment_M"] = M.astype(np.float32)  # hand configurations turn with the image
    return sample
