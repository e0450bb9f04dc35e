"""Depth frames: reading files and arrays into millimetres, and checking what a frame,
a box or a pixel is.

Depth files: 16-bit PNG in millimetres (``scale`` = units per metre, 1000 for the
Kinect / RealSense convention, 5000 for TUM-style files), float ``.npy`` in metres or
millimetres (detected from the values, or given), float TIFF. ``.npy`` files are read
with ``allow_pickle=False``.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from PIL import Image, UnidentifiedImageError

from multigrasp.camera import PRESETS, Intrinsics
from multigrasp.conventions import MAX_FRAME_PIXELS, MM_PER_M
from multigrasp.errors import MultigraspError

PLAUSIBLE_DEPTH_M = (0.1, 10.0)  # the median valid depth of a frame must lie in this range


class FrameError(MultigraspError):
    """A frame that cannot be used; the message says why and what to do."""


def check_size(shape, name: str, max_pixels: int) -> None:
    n = int(np.prod(shape)) if len(shape) else 0
    if n > max_pixels:
        raise FrameError(
            f"{name}: a frame of {'x'.join(map(str, shape[::-1]))} pixels is larger than the "
            f"limit of {max_pixels:,}; raise it with --max-pixels if that is really a depth frame"
        )


def check_box(box, width: int, height: int) -> tuple[float, float, float, float]:
    """An object box (u0, v0, u1, v1) in frame pixels, checked: four finite numbers with
    u0 < u1 and v0 < v1, inside the frame."""
    try:
        u0, v0, u1, v1 = (float(x) for x in box)
    except (TypeError, ValueError):
        raise FrameError(f"box {box!r} must be four numbers u0, v0, u1, v1") from None
    if not all(np.isfinite([u0, v0, u1, v1])):
        raise FrameError(f"box {box} has a non-finite corner")
    if not (0 <= u0 < u1 <= width and 0 <= v0 < v1 <= height):
        raise FrameError(
            f"box {box} is not inside the {width}x{height} frame with u0 < u1 and v0 < v1"
        )
    return u0, v0, u1, v1


def check_pixel(pixel, width: int, height: int) -> tuple[float, float]:
    """An object pixel (u, v), checked: two finite numbers inside the frame."""
    try:
        u, v = (float(x) for x in pixel)
    except (TypeError, ValueError):
        raise FrameError(f"pixel {pixel!r} must be two numbers u, v") from None
    if not (np.isfinite([u, v]).all() and 0 <= u < width and 0 <= v < height):
        raise FrameError(f"pixel {pixel} is not inside the {width}x{height} frame")
    return u, v


def load_depth(
    path: str | Path,
    scale: float | None = None,
    unit: str | None = None,
    max_pixels: int = MAX_FRAME_PIXELS,
):
    """Read a depth file -> float32 millimetres, 0 = invalid.

    ``scale``: units per metre of an integer PNG (default 1000, i.e. millimetres).
    ``unit``: "m" or "mm" for float files (default: metres if the median is below 20).
    Frames over ``max_pixels`` are refused before they are decoded.
    """
    path = Path(path)
    if not path.exists():
        raise FrameError(f"{path}: no such file")
    if not path.is_file():
        raise FrameError(f"{path}: not a regular file (a folder, device or pipe)")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            with path.open("rb") as f:  # the header's shape first: a huge one is refused
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    check_size(np.lib.format.read_array_header_1_0(f)[0], str(path), max_pixels)
                elif version == (2, 0):
                    check_size(np.lib.format.read_array_header_2_0(f)[0], str(path), max_pixels)
            d = np.array(np.load(path, mmap_mode="r", allow_pickle=False))
        except FrameError:
            raise
        except (ValueError, EOFError, OSError, OverflowError, MemoryError) as e:
            raise FrameError(f"{path}: not a plain numeric .npy array ({e})") from e
        return to_millimetres(d, unit=unit, scale=scale, name=str(path))
    try:
        with warnings.catch_warnings():
            # PIL's own bomb warning: the size is checked here, against max_pixels
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                check_size(im.size[::-1], str(path), max_pixels)
                mode = im.mode
                d = np.asarray(im)
    except (UnidentifiedImageError, OSError, Image.DecompressionBombError, ValueError) as e:
        if isinstance(e, FrameError):
            raise
        raise FrameError(f"{path}: not a readable image ({e})") from e
    if mode in ("RGB", "RGBA", "P", "L", "LA"):
        raise FrameError(
            f"{path}: a {mode} image, not depth; give a 16-bit PNG in millimetres "
            "or a float .npy/.tif"
        )
    return to_millimetres(d, unit=unit, scale=scale, name=str(path))


def to_millimetres(
    d: np.ndarray, unit: str | None = None, scale: float | None = None, name: str = "frame"
) -> np.ndarray:
    """An in-memory depth array -> float32 mm with 0 = invalid (NaN, inf, <= 0 are invalid)."""
    d = as_array(d, name)
    if scale is not None and not (np.isfinite(scale) and scale > 0):
        raise FrameError(
            f"{name}: depth scale {scale} must be a positive number of units per metre "
            "(1000 for millimetre PNGs)"
        )
    if d.ndim == 3 and d.shape[-1] == 1:
        d = d[..., 0]
    if d.ndim != 2:
        raise FrameError(f"{name}: depth must be a 2-D image, got shape {d.shape}")
    if d.size == 0:
        raise FrameError(f"{name}: empty frame")
    if d.dtype.kind in "ui":
        if d.dtype.itemsize < 2:
            raise FrameError(f"{name}: 8-bit data cannot hold depth; give 16-bit millimetres")
        mm = d.astype(np.float32)
        if scale is not None and scale != MM_PER_M:
            with np.errstate(over="ignore", invalid="ignore"):  # absurd: refused below
                mm *= np.float32(MM_PER_M / scale)
    elif d.dtype.kind == "f":
        mm = d.astype(np.float32)  # a copy: the caller's array is left as it was
        if unit is None:
            # a strided sample decides as well as every pixel (metres < 20 << millimetres)
            few = mm[::4, ::4]
            few = few[np.isfinite(few) & (few > 0)]
            if not len(few):
                few = mm[np.isfinite(mm) & (mm > 0)]
            unit = "m" if len(few) and np.median(few) < 20 else "mm"
        if unit not in ("m", "mm"):
            raise FrameError(f"unit must be 'm' or 'mm', not {unit!r}")
        if unit == "m":
            with np.errstate(over="ignore"):
                mm *= np.float32(MM_PER_M)
    else:
        raise FrameError(f"{name}: depth of dtype {d.dtype} is not supported (use uint16 or float)")
    ok = mm > 0  # NaN is not
    ok &= mm < np.inf
    np.copyto(mm, np.float32(0.0), where=~ok)
    if not ok.any():
        raise FrameError(f"{name}: every pixel is invalid (0 or NaN)")
    check_plausible(mm, name)
    return mm


def as_array(d, name: str = "frame") -> np.ndarray:
    """``np.asarray(d)``, or a FrameError where ``d`` is no array (ragged lists)."""
    try:
        return np.asarray(d)
    except (ValueError, TypeError) as e:
        raise FrameError(f"{name}: not an array of depths ({e})") from None


def check_plausible(mm: np.ndarray, name: str = "frame") -> None:
    """Refuse a frame (mm, 0 = invalid) whose median valid depth is no depth camera's:
    the sign of a wrong unit or depth scale."""
    few = mm[::4, ::4]
    few = few[few > 0]
    if not len(few):
        few = mm[mm > 0]
    med = float(np.median(few)) / MM_PER_M
    lo, hi = PLAUSIBLE_DEPTH_M
    if not lo <= med <= hi:
        raise FrameError(
            f"{name}: the median depth would be {med:.4g} m, outside {lo}-{hi} m; "
            "check the unit (--depth-scale: PNG units per metre, 1000 for millimetres)"
        )


def guess_intrinsics(shape: tuple[int, int]) -> Intrinsics | None:
    """A preset for a known frame size (512x424 = Kinect v2, 640x480 = RealSense-like)."""

    for K in PRESETS.values():
        if (K.height, K.width) == tuple(shape):
            return K
    return None
