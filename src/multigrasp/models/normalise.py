"""Input normalisation, part of every model's config so recall uses the training transform.

Invalid pixels (0 or NaN) are filled with their nearest valid neighbour, then depth
becomes (depth - reference) / scale, clipped, where the reference is the median of the
valid pixels in the crop's central window (the object, by construction of the crop).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from multigrasp.errors import MultigraspError


@dataclass(frozen=True)
class InputNorm:
    """How an object crop (mm) becomes network input."""

    scale_mm: float = 100.0  # one input unit = 10 cm
    clip: float = 3.0  # inputs beyond +-30 cm of the reference are clipped
    centre_px: int = 16  # side of the central window whose median is the reference

    def to_dict(self) -> dict:
        return asdict(self)


def fill_invalid(depth_mm: np.ndarray) -> np.ndarray:
    """Replace 0 / NaN pixels by the nearest valid pixel's depth. (S, S) float32."""
    d = np.asarray(depth_mm, dtype=np.float32)
    invalid = ~np.isfinite(d) | (d <= 0)
    if invalid.all():
        raise MultigraspError("depth crop has no valid pixel; is the object in view?")
    if not invalid.any():
        return d
    idx = distance_transform_edt(invalid, return_distances=False, return_indices=True)
    return d[tuple(idx)]


def normalise_many(depth_mm: np.ndarray, norm: InputNorm) -> tuple[np.ndarray, np.ndarray]:
    """Object crops (B, S, S) in mm -> (network inputs (B, S, S) float32, reference depths
    (B,) float32 mm), each as ``normalise`` makes it, in one pass over the batch."""
    d = np.asarray(depth_mm, dtype=np.float32)
    holed = (~np.isfinite(d) | (d <= 0)).any(axis=(1, 2))
    filled = d.copy() if holed.any() else d
    for i in np.flatnonzero(holed):
        filled[i] = fill_invalid(d[i])
    a = (d.shape[-1] - norm.centre_px) // 2
    window = filled[:, a : a + norm.centre_px, a : a + norm.centre_px].reshape(len(d), -1)
    # the window's median as np.median gives it, by one partition of every row
    k = window.shape[1] // 2
    if window.shape[1] % 2:
        ref = np.partition(window, k, axis=1)[:, k]
    else:
        part = np.partition(window, (k - 1, k), axis=1)
        ref = (part[:, k - 1] + part[:, k]) / 2
    x = np.clip((filled - ref[:, None, None]) / norm.scale_mm, -norm.clip, norm.clip)
    return x.astype(np.float32), ref


def normalise(depth_mm: np.ndarray, norm: InputNorm) -> tuple[np.ndarray, float]:
    """Object crop (S, S) in mm -> (network input (S, S) float32, reference depth in mm)."""
    x, ref = normalise_many(np.asarray(depth_mm)[None], norm)
    return x[0], float(ref[0])
