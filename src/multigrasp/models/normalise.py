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


def reference_depth(filled_mm: np.ndarray, norm: InputNorm) -> float:
    s = filled_mm.shape[-1]
    a = (s - norm.centre_px) // 2
    return float(np.median(filled_mm[a : a + norm.centre_px, a : a + norm.centre_px]))


def normalise(depth_mm: np.ndarray, norm: InputNorm) -> tuple[np.ndarray, float]:
    """Object crop (S, S) in mm -> (network input (S, S) float32, reference depth in mm)."""
    filled = fill_invalid(depth_mm)
    ref = reference_depth(filled, norm)
    x = np.clip((filled - ref) / norm.scale_mm, -norm.clip, norm.clip).astype(np.float32)
    return x, ref
