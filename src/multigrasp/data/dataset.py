"""A torch Dataset over a multigrasp dataset directory, held in memory.

Each item is one observation (object image, one grasp-position heatmap, one hand
shape) with its view's afforded and look-alike positions, as named float32 arrays.
Training items are augmented on the fly with a random stream that depends only on
(seed, epoch, index), so a resumed run sees the same data as an uninterrupted one.
"""

from __future__ import annotations

from pathlib import Path
from typing import TypedDict

import numpy as np
from torch.utils.data import Dataset

from multigrasp import compat
from multigrasp.conventions import heatmap_from_disk
from multigrasp.data import format as fmt
from multigrasp.data.augment import AugmentConfig, augment_sample, random_transforms
from multigrasp.errors import MultigraspError
from multigrasp.models.normalise import fill_invalid

SPLITS = {"training": 0, "validation": 1}
# an observation's fields that the augmentation moves: images and pixel positions
IMAGES = frozenset(
    (
        "depth_mm",
        "object_mask",
        "heatmap",
        "hand_depth_mm",
        "hand_mask",
        "grasp_uv",
        "afforded_uv",
        "lookalike_uv",
    )
)


class Observation(TypedDict):
    """One item of ``GraspDataset``: an observation in the crop's pixels (S x S), after
    augmentation; the on-disk fields it comes from are ``data.format``'s VIEW_FIELDS
    and SAMPLE_FIELDS."""

    depth_mm: np.ndarray  # (S, S) float32 object image, mm (0: no depth)
    object_mask: np.ndarray  # (S, S) float32, 1 on the object
    heatmap: np.ndarray  # (S, S) float32 the grasp position's Gaussian (Eq. 1's target)
    hand_depth_mm: np.ndarray  # (S, S) float32 the hand's depth (Eq. 3's target)
    hand_mask: np.ndarray  # (S, S) float32, 1 where the hand is seen
    grasp_uv: np.ndarray  # (2,) float32 the grasp position, crop px
    afforded_uv: np.ndarray  # (K, 2) float32 the view's afforded places (NaN: none)
    lookalike_uv: np.ndarray  # (L, 2) float32 its look-alike places (NaN: none)
    augment_M: np.ndarray  # (2, 2) float32 the augmentation's linear part (eye: none)
    afforded_kind: np.ndarray  # (K,) int64 grasp kind of each afforded place (-1: none)
    lookalike_kind: np.ndarray  # (L,) int64 look-alike kind of each (-1: none)
    grasp_kind: np.int64  # this grasp's kind (index into grasp_kinds)
    object_type: np.int64  # index into dataset.json's object_types
    view: np.int64  # the object image's row in the arrays
    index: np.int64  # the observation's row in the arrays


def load_arrays(roots: str | Path | list) -> tuple[dict[str, np.ndarray], dict]:
    """All complete shards of a dataset (or of several, which must agree on what a sample
    means: `check_mixable`) concatenated, views renumbered; and the first's dataset.json."""
    roots = fmt.as_roots(roots)
    infos, parts = [], []
    for root in roots:
        info = fmt.read_dataset_json(root)
        shards = fmt.complete_shards(root, info["num_shards"])
        if not shards:
            raise fmt.FormatError(f"{root} has no shards; run multigrasp synth --out {root}")
        for i in shards:
            a = fmt.read_shard(fmt.shard_path(root, i))[0]
            if info.get("joints_order") != compat.JOINTS_ORDER:
                a["joints"] = a["joints"][:, list(compat.OLD_THUMB_ORDER)]
            parts.append(a)
        infos.append(info)
    check_mixable(infos, roots)
    out: dict[str, np.ndarray] = {}
    offset, views = 0, []
    for a in parts:
        views.append(a["view"].astype(np.int64) + offset)
        offset += len(a["split"])
    _pad_places(parts)
    for name in (*fmt.VIEW_FIELDS, *fmt.SAMPLE_FIELDS):
        out[name] = np.concatenate([a[name] for a in parts])
    for name in fmt.OPTIONAL_SAMPLE_FIELDS:
        if all(name in a for a in parts):
            out[name] = np.concatenate([a[name] for a in parts])
    out["view"] = np.concatenate(views)
    return out, infos[0]


# what must be the same in datasets trained on together: the indices a sample stores
# (types with their split, kinds) and the crop its images and labels are measured in
MIXABLE_INFO = ("object_types", "grasp_kinds", "lookalike_kinds")
MIXABLE_CONFIG = ("crop_px", "crop_size_m", "heatmap_sigma_px")


def check_mixable(infos: list[dict], roots: list[Path]) -> None:
    """Refuse datasets that cannot be concatenated: each of them must agree with the
    first on `MIXABLE_INFO` and `MIXABLE_CONFIG` (the same held-out types included)."""
    first = infos[0]
    for info, root in zip(infos[1:], roots[1:]):
        keys = [k for k in MIXABLE_INFO if info.get(k) != first.get(k)]
        keys += [k for k in MIXABLE_CONFIG if info["config"].get(k) != first["config"].get(k)]
        if keys:
            raise MultigraspError(
                f"{root} cannot be trained on with {roots[0]}: their {', '.join(keys)} differ;"
                " make the datasets with the same synth settings (types, held-out types,"
                " crop) or train on one"
            )


def _pad_places(parts: list[dict]) -> None:
    """Shards made before a grasp kind was added hold fewer afforded places a view (one
    per kind): padded, in place, to the widest (kind -1, NaN positions) so they join."""
    width = max(a["afforded_kind"].shape[1] for a in parts)
    for a in parts:
        n = width - a["afforded_kind"].shape[1]
        if n:
            a["afforded_kind"] = np.pad(a["afforded_kind"], ((0, 0), (0, n)), constant_values=-1)
            for name in ("afforded_uv", "afforded_xyz"):
                a[name] = np.pad(a[name], ((0, 0), (0, n), (0, 0)), constant_values=np.nan)


class GraspDataset(Dataset):
    """Observations of one split. ``augment`` only for training (the paper's Sec. 3.2)."""

    def __init__(
        self,
        root: str | Path,
        split: str = "training",
        augment: bool = False,
        seed: int = 0,
        augment_cfg: AugmentConfig | None = None,
        arrays=None,
        fill_holes: bool = False,
    ):
        if split not in SPLITS:
            raise MultigraspError(f"split must be one of {list(SPLITS)}, got {split!r}")
        if augment and split != "training":
            raise MultigraspError("validation data is never augmented")
        self.arrays, self.info = arrays if arrays is not None else load_arrays(root)
        a = self.arrays
        self.indices = np.nonzero(a["split"][a["view"]] == SPLITS[split])[0]
        self.split, self.augment, self.seed, self.epoch = split, augment, seed, 0
        self.augment_cfg = augment_cfg or AugmentConfig()
        # training fills a crop's holes before the augmentation turns it, as recall fills
        # the crop it sees; filled once per view (the nearest valid pixel's value, so the
        # stored dtype holds it), the warp then has none left to fill
        self.fill_holes = fill_holes
        self._filled: dict[int, np.ndarray] = {}
        self._drawn: tuple = (None, None)  # (epoch, its transforms)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.indices)

    def __getitem__(self, i: int) -> Observation:
        return self.observation(i)

    def observation(self, i: int, images: frozenset[str] = IMAGES) -> Observation:
        """Item ``i`` with only the ``images`` (of ``IMAGES``) made and augmented: the
        others are left out (training reads a few; each one warped costs)."""
        a = self.arrays
        s = int(self.indices[i])
        v = int(a["view"][s])
        make = {
            "depth_mm": lambda: self._depth_mm(v),
            "object_mask": lambda: a["object_mask"][v].astype(np.float32),
            "heatmap": lambda: heatmap_from_disk(a["heatmap"][s]),
            "hand_depth_mm": lambda: a["hand_depth_mm"][s].astype(np.float32),
            "hand_mask": lambda: a["hand_mask"][s].astype(np.float32),
            "grasp_uv": lambda: a["grasp_uv"][s].astype(np.float32),
            "afforded_uv": lambda: a["afforded_uv"][v].astype(np.float32),
            "lookalike_uv": lambda: a["lookalike_uv"][v].astype(np.float32),
        }
        sample = {k: f() for k, f in make.items() if k in images}
        sample["augment_M"] = np.eye(2, dtype=np.float32)
        if self.augment:
            M, t = self._transforms()
            augment_sample(sample, M[s], t[s])
        sample["afforded_kind"] = a["afforded_kind"][v].astype(np.int64)
        sample["lookalike_kind"] = a["lookalike_kind"][v].astype(np.int64)
        sample["grasp_kind"] = np.int64(a["grasp_kind"][s])
        sample["object_type"] = np.int64(a["object_type"][v])
        sample["view"] = np.int64(v)
        sample["index"] = np.int64(s)
        return Observation(**sample)

    def _transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """This epoch's augmentation of every observation (row): drawn at once from
        (seed, epoch), so an item depends only on (seed, epoch, index)."""
        if self._drawn[0] != self.epoch:
            rng = np.random.default_rng([self.seed, self.epoch])
            self._drawn = (
                self.epoch,
                random_transforms(rng, len(self.arrays["view"]), self.augment_cfg),
            )
        return self._drawn[1]

    def _depth_mm(self, v: int) -> np.ndarray:
        stored = self.arrays["object_depth_mm"][v]
        if not self.fill_holes:
            return stored.astype(np.float32)
        filled = self._filled.get(v)
        if filled is None:
            filled = self._filled[v] = fill_invalid(stored).astype(stored.dtype)
        return filled.astype(np.float32)
