"""Pinhole intrinsics, projection, camera poses and metric square crops.

Pixel convention: ``(u, v)`` with pixel centres at integer coordinates; the camera
frame is OpenCV's (x right, y down, z forward). A :class:`Crop` maps the
network's square image to the frame by an axis-aligned affine map, so that an
object has the same size in crop pixels at any distance or focal length.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from multigrasp.conventions import CROP_PX, CROP_SIZE_M, HAND_BACKGROUND_MM, MM_PER_M
from multigrasp.errors import MultigraspError
from multigrasp.files import read_small

# A focal length outside this many frame sides is a field of view under ~1 or over ~170
# degrees: a unit or typing mistake, not a depth camera.
FOCAL_RANGE_SIDES = (0.05, 50.0)
MAX_FRAME_SIDE = 16384  # pixels; a larger frame is refused (frames.MAX_FRAME_PIXELS)


class IntrinsicsError(MultigraspError):
    """Intrinsics that cannot describe a depth camera."""


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels, and the frame size."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self):
        for k in ("fx", "fy", "cx", "cy"):
            if not math.isfinite(getattr(self, k)):
                raise IntrinsicsError(f"intrinsics {k} = {getattr(self, k)} is not a finite number")
        for k in ("width", "height"):
            v = getattr(self, k)
            if not 1 <= v <= MAX_FRAME_SIDE:
                raise IntrinsicsError(f"intrinsics {k} = {v} px is not in 1..{MAX_FRAME_SIDE}")
        side = max(self.width, self.height)
        lo, hi = FOCAL_RANGE_SIDES[0] * side, FOCAL_RANGE_SIDES[1] * side
        for k in ("fx", "fy"):
            f = getattr(self, k)
            if not lo <= f <= hi:
                raise IntrinsicsError(
                    f"intrinsics {k} = {f} px is not a focal length of a {self.width}x"
                    f"{self.height} camera (expected {lo:.0f}-{hi:.0f} px); give fx, fy in pixels"
                )
        if not (0 <= self.cx <= self.width and 0 <= self.cy <= self.height):
            raise IntrinsicsError(
                f"principal point ({self.cx}, {self.cy}) lies outside the {self.width}x"
                f"{self.height} frame; give cx, cy in pixels of this frame"
            )

    @classmethod
    def from_row(cls, k) -> Intrinsics:
        """From a dataset's ``intrinsics`` row (fx, fy, cx, cy, width, height)."""
        return cls(*map(float, k[:4]), int(k[4]), int(k[5]))

    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(
        cls, d: dict, width: int | None = None, height: int | None = None, name: str = "intrinsics"
    ) -> Intrinsics:
        """From ``{fx, fy, cx, cy[, width, height]}``; a frame's size fills in a missing
        width / height and must agree with a given one."""
        if not isinstance(d, dict):
            raise IntrinsicsError(
                f"{name}: expected a JSON object with fx, fy, cx, cy, got {type(d).__name__}"
            )
        missing = [k for k in ("fx", "fy", "cx", "cy") if k not in d]
        if missing:
            raise IntrinsicsError(f"{name} lacks {missing}; give fx, fy, cx, cy in pixels")
        vals = {}
        for k in ("fx", "fy", "cx", "cy", "width", "height"):
            v = d.get(k, {"width": width, "height": height}.get(k))
            if v is None:
                raise IntrinsicsError(
                    f"{name} needs width and height (in the JSON or from the frame)"
                )
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise IntrinsicsError(f"{name}: {k} = {v!r} is not a number")
            vals[k] = v
        for k in ("width", "height"):
            if vals[k] != int(vals[k]):
                raise IntrinsicsError(f"{name}: {k} = {vals[k]} is not a whole number of pixels")
        try:
            return cls(
                *(float(vals[k]) for k in ("fx", "fy", "cx", "cy")),
                int(vals["width"]),
                int(vals["height"]),
            )
        except IntrinsicsError as e:
            raise IntrinsicsError(f"{name}: {e}") from None

    @classmethod
    def load(cls, path: str | Path, width: int | None = None, height: int | None = None):

        try:
            d = json.loads(read_small(path, IntrinsicsError))
        except (OSError, json.JSONDecodeError) as e:
            raise IntrinsicsError(f"cannot read intrinsics JSON {path}: {e}") from e
        return cls.from_dict(d, width, height, name=str(path))


def as_intrinsics(K, width: int, height: int) -> Intrinsics | None:
    """What an API caller gives as a frame's intrinsics, as ``Intrinsics``: one already,
    a dict of fx, fy, cx, cy (``from_dict``), a 3 x 3 camera matrix, or None; anything
    else is an IntrinsicsError that says what to give."""
    if K is None or isinstance(K, Intrinsics):
        return K
    if isinstance(K, dict):
        return Intrinsics.from_dict(K, width, height)
    a = None if isinstance(K, (str, bytes)) else np.asarray(K)
    if a is not None and a.shape == (3, 3) and a.dtype.kind in "iuf":
        return Intrinsics(
            float(a[0, 0]), float(a[1, 1]), float(a[0, 2]), float(a[1, 2]), width, height
        )
    raise IntrinsicsError(
        f"intrinsics of type {type(K).__name__}: give multigrasp.camera.Intrinsics (e.g. "
        "Intrinsics.load('K.json', width, height)), a dict of fx, fy, cx, cy or a 3 x 3 "
        "camera matrix"
    )


# Published / SDK default depth intrinsics.
PRESETS: dict[str, Intrinsics] = {
    # Kinect v2 depth camera (512x424), values used by the paper-like setup.
    "kinect_v2": Intrinsics(365.456, 365.456, 254.878, 205.395, 512, 424),
    # Kinect v1 / OpenNI default (640x480).
    "kinect_v1": Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480),
    # RealSense D4xx depth aligned to colour at 640x480.
    "realsense": Intrinsics(616.4, 616.2, 310.3, 236.6, 640, 480),
}


def project(points_cam: np.ndarray, K: Intrinsics) -> np.ndarray:
    """(N, 3) camera-frame points in metres -> (N, 2) pixels (u, v)."""
    p = np.asarray(points_cam, dtype=np.float64)
    z = p[..., 2]
    return np.stack([K.fx * p[..., 0] / z + K.cx, K.fy * p[..., 1] / z + K.cy], axis=-1)


def unproject(uv: np.ndarray, z_m: np.ndarray, K: Intrinsics) -> np.ndarray:
    """Pixels (..., 2) and z-depth in metres (...) -> camera-frame points (..., 3)."""
    uv = np.asarray(uv, dtype=np.float64)
    z = np.asarray(z_m, dtype=np.float64)
    x = (uv[..., 0] - K.cx) / K.fx * z
    y = (uv[..., 1] - K.cy) / K.fy * z
    return np.stack([x, y, z], axis=-1)


def pixel_rays(K: Intrinsics, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unit ray directions (camera frame) through pixels (u, v)."""
    d = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u, dtype=np.float64)], -1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def look_at(eye: np.ndarray, target: np.ndarray, up=(0.0, 0.0, 1.0), roll: float = 0.0):
    """World-from-camera pose (4, 4) of an OpenCV camera at ``eye`` looking at ``target``.

    ``up`` is the world direction that appears upward in the image; ``roll`` turns
    the camera about its optical axis (radians).
    """
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(-np.asarray(up, dtype=np.float64), z)
    if np.linalg.norm(x) < 1e-9:
        raise MultigraspError("look_at: view direction is parallel to up")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = math.cos(roll), math.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def unit(v: np.ndarray) -> np.ndarray:
    """``v`` over its length (a zero vector stays zero)."""
    return v / max(float(np.linalg.norm(v)), 1e-12)


def rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation by ``angle`` (rad) about a unit ``axis``."""
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a (4, 4) rigid transform to (..., 3) points."""
    return points @ T[:3, :3].T + T[:3, 3]


@dataclass(frozen=True)
class Crop:
    """Axis-aligned map from crop pixels to frame pixels.

    ``u_frame = u0 + su * u_crop`` and ``v_frame = v0 + sv * v_crop`` (pixel centres
    at integer coordinates in both), for a ``size`` x ``size`` crop.
    """

    u0: float
    v0: float
    su: float
    sv: float
    size: int = CROP_PX

    def to_frame(self, uv_crop: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv_crop, dtype=np.float64)
        return np.stack([self.u0 + self.su * uv[..., 0], self.v0 + self.sv * uv[..., 1]], -1)

    def from_frame(self, uv_frame: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv_frame, dtype=np.float64)
        return np.stack([(uv[..., 0] - self.u0) / self.su, (uv[..., 1] - self.v0) / self.sv], -1)

    def as_array(self) -> np.ndarray:
        return np.array([self.u0, self.v0, self.su, self.sv], dtype=np.float64)

    def frame_bounds(self) -> tuple[int, int, int, int]:
        """Integer frame window (u_lo, v_lo, u_hi, v_hi), exclusive high, covering the crop."""
        n = self.size
        return (
            math.floor(self.u0 - 0.5 * self.su),
            math.floor(self.v0 - 0.5 * self.sv),
            math.ceil(self.u0 + (n - 0.5) * self.su) + 1,
            math.ceil(self.v0 + (n - 0.5) * self.sv) + 1,
        )


def metric_crop(
    centre_uv: np.ndarray,
    depth_m: float,
    K: Intrinsics,
    size_m: float = CROP_SIZE_M,
    size_px: int = CROP_PX,
) -> Crop:
    """Square crop of ``size_m`` metres (at ``depth_m``) centred on frame pixel ``centre_uv``."""
    if not depth_m > 0:
        raise MultigraspError(f"crop depth must be positive, got {depth_m}")
    su = size_m * K.fx / depth_m / size_px
    sv = size_m * K.fy / depth_m / size_px
    c = 0.5 * (size_px - 1)
    return Crop(
        float(centre_uv[0] - c * su), float(centre_uv[1] - c * sv), float(su), float(sv), size_px
    )


def resample(
    frame: np.ndarray, crop: Crop, invalid: float = 0.0, min_valid: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """Resample a frame into a crop: median of valid sub-samples per crop pixel.

    Each crop pixel takes k x k nearest-pixel samples spread over its footprint in
    the frame (k = ceil of the footprint, at most 4). Samples equal to ``invalid``,
    NaN, or outside the frame do not count. Returns ``(image, valid_fraction)``,
    float32 (size, size); pixels with fewer than ``min_valid`` valid samples get
    ``invalid``.
    """
    frame = np.asarray(frame)
    n = crop.size
    k = int(min(4, max(1, math.ceil(max(crop.su, crop.sv)))))
    offs = (np.arange(k) + 0.5) / k - 0.5
    jj = np.arange(n)[:, None] + offs[None, :]  # (n, k) crop coordinates
    us = np.rint(crop.u0 + crop.su * jj).astype(np.int64).reshape(-1)
    vs = np.rint(crop.v0 + crop.sv * jj).astype(np.int64).reshape(-1)
    h, w = frame.shape
    inu = (us >= 0) & (us < w)
    inv = (vs >= 0) & (vs < h)
    s = frame[np.clip(vs, 0, h - 1)[:, None], np.clip(us, 0, w - 1)[None, :]].astype(np.float32)
    ok = inv[:, None] & inu[None, :] & np.isfinite(s) & (s != invalid)
    s = np.where(ok, s, np.nan).reshape(n, k, n, k).transpose(0, 2, 1, 3).reshape(n, n, k * k)
    frac = ok.reshape(n, k, n, k).mean(axis=(1, 3)).astype(np.float32)
    keep = frac >= min_valid
    out = np.full((n, n), invalid, dtype=np.float32)
    if keep.any():
        out[keep] = _nanmedian_rows(s[keep])
    return out, frac


def _nanmedian_rows(s: np.ndarray) -> np.ndarray:
    """np.nanmedian(s, axis=-1), bit for bit, for rows with a valid value: sorting puts
    NaN last, so the middle of each row's valid values is found by index (5 x faster)."""
    srt = np.sort(s, axis=-1)
    n = np.sum(~np.isnan(s), axis=-1)[:, None]
    lo = np.take_along_axis(srt, (n - 1) // 2, -1)[:, 0]
    hi = np.take_along_axis(srt, n // 2, -1)[:, 0]
    return (lo + hi) / np.asarray(2, s.dtype)


def object_crop(
    mask: np.ndarray,
    depth_mm: np.ndarray,
    K: Intrinsics,
    size_m: float = CROP_SIZE_M,
    size_px: int = CROP_PX,
) -> Crop:
    """The metric crop of an object given its frame mask: centred on the mask's
    bounding box, at the median depth of its valid pixels. Used by synthesis and
    recall alike, so both see objects framed the same way."""
    box = mask_box(mask)
    if box is None:
        raise MultigraspError("object mask is empty")
    z = mask_depths(mask, depth_mm, box)
    if len(z) == 0:
        raise MultigraspError("object mask has no valid depth")
    u0, v0, u1, v1 = box
    centre = np.array([0.5 * (u0 + u1 - 1), 0.5 * (v0 + v1 - 1)])
    return metric_crop(centre, float(np.median(z)) / MM_PER_M, K, size_m, size_px)


def mask_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """The bounding box (u0, v0, u1, v1), exclusive high, of a mask's pixels; None if none."""

    u, v, w, h = cv2.boundingRect(np.ascontiguousarray(mask, dtype=np.uint8))
    return None if w * h == 0 else (u, v, u + w, v + h)


def mask_depths(mask: np.ndarray, depth_mm: np.ndarray, box=None) -> np.ndarray:
    """The valid depths (finite, > 0) of a mask's pixels, row by row."""
    u0, v0, u1, v1 = box or mask_box(mask) or (0, 0, 0, 0)
    z = depth_mm[v0:v1, u0:u1][mask[v0:v1, u0:u1]]
    return z[np.isfinite(z) & (z > 0)]


def crop_points(depth_mm: np.ndarray, crop: Crop, K: Intrinsics, mask=None) -> np.ndarray:
    """A crop image's pixels as camera-frame points (N, 3): those with ``mask`` (default:
    valid depth below the hand background, so hand images work too), depth in mm."""
    d = np.asarray(depth_mm, dtype=np.float64)
    if mask is None:
        mask = np.isfinite(d) & (d > 0) & (d < HAND_BACKGROUND_MM)
    vs, us = np.nonzero(mask)
    uv = crop.to_frame(np.stack([us, vs], 1).astype(float))
    return unproject(uv, d[vs, us] / MM_PER_M, K)
