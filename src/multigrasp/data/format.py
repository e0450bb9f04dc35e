"""The versioned on-disk dataset format (see docs/data-format.md).

A dataset directory holds ``dataset.json`` (format name, version, settings,
object types, splits) and ``shards/shard-NNNNNN.npz``. Each shard is a plain
NumPy ``.npz`` (no pickled objects: it loads with ``allow_pickle=False``)
written atomically with fixed zip timestamps, so the same seed gives the same
bytes. ``summary.json`` is written when generation ends.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
import zlib
from pathlib import Path

import numpy as np

from multigrasp.errors import MultigraspError
from multigrasp.files import atomic_write_bytes, check_header, read_json

FORMAT_NAME = "multigrasp-dataset"
FORMAT_VERSION = 1
SHARD_DIR = "shards"

# name -> (dtype, shape after the leading count; None = per shard scalar)
VIEW_FIELDS = {
    "object_depth_mm": ("uint16", ("S", "S")),
    "object_mask": ("uint8", ("S", "S")),
    "crop": ("float64", (4,)),
    "intrinsics": ("float64", (6,)),
    "camera_pose": ("float64", (4, 4)),
    "object_index": ("int64", ()),
    "object_type": ("int16", ()),
    "split": ("uint8", ()),
    "view_azimuth": ("float32", ()),
    "afforded_kind": ("int8", ("A",)),
    "afforded_uv": ("float32", ("A", 2)),
    "afforded_xyz": ("float32", ("A", 3)),
    "lookalike_kind": ("int8", ("L",)),
    "lookalike_uv": ("float32", ("L", 2)),
    "lookalike_xyz": ("float32", ("L", 3)),
}
SAMPLE_FIELDS = {
    "view": ("int32", ()),
    "grasp_kind": ("int8", ()),
    "grasp_uv": ("float32", (2,)),
    "grasp_xyz": ("float32", (3,)),
    "contact_centroid_xyz": ("float32", (3,)),
    "approach": ("float32", (3,)),
    "wrist_pose": ("float32", (4, 4)),
    "hand_scale": ("float32", ()),
    "joints": ("float32", ("J",)),
    "n_contacts": ("int16", ()),
    "visible": ("bool", ()),
    "heatmap": ("uint8", ("S", "S")),
    "hand_depth_mm": ("uint16", ("S", "S")),
    "hand_mask": ("uint8", ("S", "S")),
}

# written only by some datasets: ``physics`` by synth --physics label|keep (an index
# into dataset.json's physics_outcomes)
OPTIONAL_SAMPLE_FIELDS = {"physics": ("int8", ())}


class FormatError(MultigraspError):
    """A dataset file that this version cannot read; the message says why and what to do."""


def shard_path(root: Path, index: int) -> Path:
    return Path(root) / SHARD_DIR / f"shard-{index:06d}.npz"


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """An ``.npz`` archive with fixed timestamps and order (same arrays, same bytes)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            arr = np.ascontiguousarray(arrays[name])
            if arr.dtype == object:
                raise TypeError(f"{name}: object arrays would need pickle")
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            member = io.BytesIO()
            np.lib.format.write_array(member, arr, allow_pickle=False)
            zf.writestr(info, member.getvalue())
    return buf.getvalue()


def write_shard(root: Path, index: int, arrays: dict[str, np.ndarray], meta: dict) -> Path:
    """Atomically write one shard; ``meta`` (JSON-able) is stored as the ``meta_json`` array."""
    arrays = dict(arrays)
    arrays["meta_json"] = np.array(json.dumps(meta, sort_keys=True))
    path = shard_path(root, index)
    atomic_write_bytes(path, npz_bytes(arrays))
    return path


def read_shard(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """Load a shard fully into memory; raise FormatError on a corrupt or foreign file."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, zlib.error, KeyError) as e:
        raise FormatError(
            f"{path} is not a readable shard ({e}); delete it and run synth again to remake it"
        ) from e
    missing = [k for k in (*VIEW_FIELDS, *SAMPLE_FIELDS, "meta_json") if k not in arrays]
    if missing:
        raise FormatError(f"{path} lacks {missing}: not a multigrasp v{FORMAT_VERSION} shard")
    try:
        meta = json.loads(arrays.pop("meta_json").item())
    except (ValueError, TypeError) as e:
        raise FormatError(f"{path}: its meta_json is not JSON ({e})") from e
    if not isinstance(meta, dict):
        raise FormatError(f"{path}: its meta_json is not a JSON object")
    check_layout(arrays, path)
    check_values(arrays, path)
    return arrays, meta


def check_layout(arrays: dict[str, np.ndarray], path) -> None:
    """Every field has its declared dtype and shape: one row per view or observation,
    and the same crop size S, place counts A and L and joint count J throughout."""
    sizes: dict[str, int] = {}
    optional = {k: v for k, v in OPTIONAL_SAMPLE_FIELDS.items() if k in arrays}
    for fields, rows in ((VIEW_FIELDS, "views"), (SAMPLE_FIELDS, "samples"), (optional, "samples")):
        for name, (dtype, shape) in fields.items():
            a = arrays[name]
            if a.dtype != np.dtype(dtype) or a.ndim != 1 + len(shape):
                raise FormatError(
                    f"{path}: {name} is {a.dtype} {a.shape}, expected {dtype} with "
                    f"{1 + len(shape)} dimensions; not a multigrasp v{FORMAT_VERSION} shard"
                )
            for dim, n in zip((rows, *shape), a.shape):
                want = sizes.setdefault(dim, n) if isinstance(dim, str) else dim
                if n != want:
                    raise FormatError(
                        f"{path}: {name} has {n} along {dim}, elsewhere {want}; the shard is "
                        "corrupt: delete it and run synth again"
                    )


# Float fields that must be finite (padded places are NaN where their kind is -1), and a
# bound on their magnitude: a value beyond it is corruption, not geometry.
FINITE_FIELDS = {
    "crop": 1e5,
    "intrinsics": 1e5,
    "camera_pose": 1e3,
    "grasp_uv": 1e4,
    "grasp_xyz": 1e3,
    "contact_centroid_xyz": 1e3,
    "approach": 1e3,
    "wrist_pose": 1e3,
    "hand_scale": 1e3,
    "joints": 1e3,
}
PADDED_FIELDS = {"afforded": ("uv", "xyz"), "lookalike": ("uv", "xyz")}


def check_values(arrays: dict[str, np.ndarray], path) -> None:
    """Refuse a shard whose labels are NaN, infinite or absurd (poisoned or corrupt data
    would otherwise train without a word), naming the field and the first bad row."""

    def refuse(name, rows):
        raise FormatError(
            f"{path}: {name} holds non-finite or out-of-range values (first at row "
            f"{int(rows[0])}); delete the shard and run synth again to remake it"
        )

    for name, bound in FINITE_FIELDS.items():
        a = arrays[name].reshape(len(arrays[name]), -1).astype(np.float64)
        bad = ~(np.isfinite(a) & (np.abs(a) <= bound)).all(1)
        if bad.any():
            refuse(name, np.flatnonzero(bad))
    for group, fields in PADDED_FIELDS.items():
        real = arrays[f"{group}_kind"] >= 0
        for f in fields:
            a = arrays[f"{group}_{f}"].astype(np.float64)
            ok = np.isfinite(a).all(-1) & (np.abs(a) <= 1e4).all(-1)
            bad = (real & ~ok).any(1)
            if bad.any():
                refuse(f"{group}_{f}", np.flatnonzero(bad))
    if len(arrays["view"]) and not (
        0 <= arrays["view"].min() and arrays["view"].max() < len(arrays["split"])
    ):
        raise FormatError(f"{path}: observations point at views that are not in the shard")


def read_dataset_json(root: Path) -> dict:
    """A dataset directory's ``dataset.json``, its format and version checked."""
    path = Path(root) / "dataset.json"
    if not path.exists():
        raise FormatError(f"{root} has no dataset.json: not a multigrasp dataset directory")
    return check_header(
        read_json(path, FormatError),
        path,
        FORMAT_NAME,
        FORMAT_VERSION,
        FormatError,
        "regenerate the data with this version's synth",
    )


def complete_shards(root: Path, num_shards: int) -> list[int]:
    return [i for i in range(num_shards) if shard_path(root, i).exists()]


def dataset_hash(root: Path) -> str:
    """sha256 over dataset.json and every shard's bytes."""
    root = Path(root)
    h = hashlib.sha256((root / "dataset.json").read_bytes())
    for p in sorted((root / SHARD_DIR).glob("shard-*.npz")):
        h.update(p.read_bytes())
    return h.hexdigest()


def as_roots(roots: str | Path | list | tuple) -> list[Path]:
    """One dataset directory or several, as a list of paths."""
    return [Path(r) for r in (roots if isinstance(roots, (list, tuple)) else [roots])]


def dataset_provenance(roots: str | Path | list) -> dict:
    """What a model records of the data it was trained on: the synthesis settings, the
    path, the hash of every byte and the summary (None before synthesis ended). Of
    several datasets: the first's settings, and a list of each one's record with its
    settings."""
    roots = as_roots(roots)
    configs = [read_dataset_json(root)["config"] for root in roots]
    several = len(roots) > 1
    records = []
    for root, config in zip(roots, configs):
        summary = root / "summary.json"
        records.append(
            {
                "path": str(root),
                "sha256": dataset_hash(root),
                "summary": read_json(summary, FormatError) if summary.exists() else None,
                **({"config": config} if several else {}),
            }
        )
    return {"dataset_config": configs[0], "data": records if several else records[0]}
