"""Atomic writes, and the header check every versioned file format of the project shares.

A writer never leaves a half-written file: bytes go to a temporary file in the same
directory, are flushed to disk, then renamed over the target. Each format's JSON
header carries ``format`` and ``version``; ``check_header`` refuses a foreign or
another version's file with a message that names the file and what to do.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write to a temporary file in the same directory, fsync, then rename over ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(fd, 0o644)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def non_finite(obj, where: str = "") -> str | None:
    """The key path of the first NaN or infinity in a JSON-able object, or None."""
    if isinstance(obj, float):
        return None if math.isfinite(obj) else where or "(the value)"
    if isinstance(obj, dict):
        items = obj.items()
    elif isinstance(obj, (list, tuple)):
        items = enumerate(obj)
    else:
        return None
    for k, v in items:
        bad = non_finite(v, f"{where}.{k}" if where else str(k))
        if bad is not None:
            return bad
    return None


def json_text(obj) -> str:
    """Strict JSON (no NaN or Infinity, which JSON does not have), keys sorted."""
    bad = non_finite(obj)
    if bad is not None:
        raise ValueError(f"{bad} is not a finite number, which JSON cannot hold")
    return json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n"


def atomic_write_json(path: Path, obj) -> None:
    """Strict JSON written atomically; a NaN or infinity is refused with its key path."""
    try:
        text = json_text(obj)
    except ValueError as e:
        raise ValueError(f"refusing to write {path}: {e}") from e
    atomic_write_bytes(path, text.encode())


MAX_SMALL_FILE_BYTES = 16 * 2**20  # intrinsics, labels, model.json, manifests: never larger


def read_small(path: Path, error: type[Exception], max_bytes: int = MAX_SMALL_FILE_BYTES) -> str:
    """The text of a small file a user names (JSON of intrinsics, labels, a model's
    description), read only when it is a regular file of at most ``max_bytes``: a device
    or a huge file is refused unread, with ``error`` naming it."""
    path = Path(path)
    if not path.exists():
        raise error(f"{path}: no such file")
    if not path.is_file():
        raise error(f"{path}: not a regular file (a folder, device or pipe)")
    size = path.stat().st_size
    if size > max_bytes:
        raise error(f"{path}: {size:,} bytes, more than the {max_bytes:,} such a file can hold")
    try:
        return path.read_text()
    except UnicodeDecodeError as e:
        raise error(f"{path} is not a text file ({e})") from e


def read_json(path: Path, error: type[Exception]) -> dict:
    """A small JSON file's contents (``read_small``), or ``error`` naming the file when
    it is not valid JSON."""
    try:
        return json.loads(read_small(path, error))
    except json.JSONDecodeError as e:
        raise error(f"{path} is not valid JSON ({e})") from e


def check_header(
    meta: dict, path: Path, name: str, version: int, error: type[Exception], advice: str
) -> dict:
    """``meta`` when its ``format`` is ``name`` and its ``version`` is ``version``; else
    ``error`` that names ``path``, what it found, and ``advice`` (what to do)."""
    if meta.get("format") != name:
        raise error(f"{path}: format {meta.get('format')!r}, expected {name!r}")
    if meta.get("version") != version:
        made_by = f" (multigrasp {meta['package_version']})" if "package_version" in meta else ""
        raise error(
            f"{path}: {name} version {meta.get('version')}{made_by}, this multigrasp reads "
            f"version {version}; {advice}"
        )
    return meta
