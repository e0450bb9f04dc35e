"""Training batches: observations as network-ready arrays, addressed by (index, epoch),
in an order that depends only on (seed, network, step), so resuming is exact."""

# without `from __future__ import annotations`: TypedDict reads NotRequired at class creation
import copy
from dataclasses import replace
from typing import NotRequired, TypedDict

import numpy as np
import torch
from torch.utils.data import Dataset, Sampler

from multigrasp.camera import Crop, Intrinsics
from multigrasp.data.dataset import GraspDataset
from multigrasp.errors import MultigraspError
from multigrasp.hand.pose_labels import PoseLabel, in_plane, pose_label
from multigrasp.models.normalise import InputNorm, normalise_many

NO_PLACE_PX = -1e3  # where a padded (absent) afforded / look-alike place is put


class TrainSample(TypedDict):
    """One network-ready training sample (``TrainItems``), built from an ``Observation``;
    a batch is the same keys stacked. Every stage's loss reads these names."""

    x: np.ndarray  # (1, S, S) float32 normalised depth (models.normalise)
    ref_mm: np.float32  # the depth that normalising subtracted, mm
    heatmap: np.ndarray  # (S, S) the grasp position's Gaussian
    hand_mask: np.ndarray  # (S, S) 1 where the hand is seen
    hand_depth_mm: np.ndarray  # (S, S) the hand's depth, mm
    grasp_uv: np.ndarray  # (2,) the grasp position, crop px
    afforded_uv: np.ndarray  # (K, 2) afforded places, NO_PLACE_PX where none
    afforded_ok: np.ndarray  # (K,) bool, a real afforded place
    lookalike_uv: np.ndarray  # (L, 2) look-alike places, NO_PLACE_PX where none
    lookalike_ok: np.ndarray  # (L,) bool, a real look-alike place
    family: np.int64  # the object's family (index into TrainItems.families)
    # the hand configuration's labels, only where TrainItems.poses (the pose network's)
    pose_rotation: NotRequired[np.ndarray]  # (3, 3) the wrist's rotation in the pose frame
    pose_offset_m: NotRequired[np.ndarray]  # (3,) the wrist's offset from the grasp point, m
    joints: NotRequired[np.ndarray]  # (20,) joint angles, rad (hand.kinematics.JOINT_NAMES)
    hand_scale: NotRequired[np.float32]  # 1 = a 0.18 m hand
    has_pose: NotRequired[bool]  # the observation has a hand configuration


POSE_FIELDS = frozenset(("pose_rotation", "pose_offset_m", "joints", "hand_scale", "has_pose"))
FIELDS = frozenset(TrainSample.__annotations__)
# the observation's images (data.dataset.IMAGES) each field is made from
_IMAGES_OF = {
    "x": "depth_mm",
    "ref_mm": "depth_mm",
    "heatmap": "heatmap",
    "hand_mask": "hand_mask",
    "hand_depth_mm": "hand_depth_mm",
    "grasp_uv": "grasp_uv",
    "afforded_uv": "afforded_uv",
    "afforded_ok": "afforded_uv",
    "lookalike_uv": "lookalike_uv",
    "lookalike_ok": "lookalike_uv",
}


_AS_MADE = ("heatmap", "hand_mask", "hand_depth_mm", "grasp_uv")  # the observation's own


def _images_for(fields) -> frozenset[str]:
    """The observation's images that the TrainSample keys ``fields`` are made from."""
    return frozenset(_IMAGES_OF[f] for f in fields if f in _IMAGES_OF)


# the label of an observation made without a hand configuration (has_pose False)
_NO_POSE = PoseLabel(np.eye(3), np.zeros(3), np.zeros(20, np.float32), np.float32(1.0))


class TrainItems(Dataset):
    """Observations as network-ready arrays; items are addressed by (index, epoch).
    ``fields``: the TrainSample keys made (``select``: those a network reads; each image
    left out is a warp saved, and the pose labels are the costliest part of a first
    epoch)."""

    def __init__(self, ds: GraspDataset, norm: InputNorm, pose_frame: str = "crop"):
        self.ds, self.norm, self.pose_frame = ds, norm, pose_frame
        self.fields, self._images = FIELDS, _images_for(FIELDS)
        self.families = sorted({t["family"] for t in ds.info["object_types"]})
        self.family_of_type = np.array(
            [self.families.index(t["family"]) for t in ds.info["object_types"]], np.int64
        )
        self._labels: dict[int, PoseLabel] = {}  # each observation's pose label (_label)

    @classmethod
    def of(cls, cfg, arrays=None) -> "TrainItems":
        """The training split of ``cfg.data`` as ``multigrasp train`` reads it (a
        ``TrainConfig``: its augmentation, seed, normalisation and pose frame; the crops'
        holes filled before the augmentation); ``arrays``: ``load_arrays``'s, if read."""
        ds = GraspDataset(
            cfg.data, "training", augment=cfg.augment, seed=cfg.seed, arrays=arrays, fill_holes=True
        )
        return cls(ds, InputNorm(**cfg.norm), cfg.network("pose").get("frame", "crop"))

    def __len__(self) -> int:
        return len(self.ds)

    def select(self, fields) -> "TrainItems":
        """The same items with only ``fields`` (TrainSample keys) made (the dataset and
        caches shared)."""
        unknown = set(fields) - FIELDS
        if unknown:
            raise MultigraspError(f"no training field {sorted(unknown)}; known: {sorted(FIELDS)}")
        view = copy.copy(self)
        view.fields = frozenset(fields)
        view._images = _images_for(view.fields)
        return view

    def for_stage(self, stage) -> "TrainItems":
        """The items a training stage (class) reads (its ``reads``)."""
        return self.select(stage.reads)

    def __getitem__(self, key) -> TrainSample:
        return self.__getitems__([key])[0]

    def __getitems__(self, keys) -> list[TrainSample]:
        """The items of ``keys`` ((index, epoch) each), as ``__getitem__`` makes them one
        by one; the DataLoader asks a batch at once, and its depths are normalised and its
        pose labels turned in one pass each."""
        want, obs, out = self.fields, [], []
        for i, epoch in keys:
            self.ds.set_epoch(epoch)
            s = self.ds.observation(i, self._images)
            item = {k: s[k] for k in _AS_MADE if k in s}
            for k in ("afforded", "lookalike"):
                if f"{k}_uv" in s:
                    item[f"{k}_uv"] = np.nan_to_num(s[f"{k}_uv"], nan=NO_PLACE_PX)
                    item[f"{k}_ok"] = s[f"{k}_kind"] >= 0
            item["family"] = self.family_of_type[s["object_type"]]
            obs.append(s)
            out.append(item)
        if want & POSE_FIELDS:
            rows = [int(s["index"]) for s in obs]
            poses = self.pose_targets_many(rows, np.stack([s["augment_M"] for s in obs]))
            for item, pose in zip(out, poses):
                item.update(pose)
        if "depth_mm" in self._images:
            xs, refs = normalise_many(np.stack([s["depth_mm"] for s in obs]), self.norm)
            for item, x, ref in zip(out, xs, refs):
                item["x"], item["ref_mm"] = x[None], ref
        return [TrainSample(**{k: v for k, v in item.items() if k in want}) for item in out]

    def pose_targets(self, s: int, M: np.ndarray) -> dict:
        """The pose network's labels of observation ``s`` (hand.pose_labels.pose_label),
        turned and scaled with the image's augmentation ``M``."""
        return self.pose_targets_many([s], np.asarray(M)[None])[0]

    def pose_targets_many(self, rows, Ms: np.ndarray) -> list[dict]:
        """``pose_targets`` of the observations ``rows`` with their augmentations ``Ms``
        (B, 2, 2), turned all at once."""
        labels = [self._label(s) for s in rows]
        m = np.asarray(Ms, np.float64)
        # an image turned in its plane is a camera rolled about the crop's ray: labels in
        # the crop frame turn with it, labels in the gravity frame do not
        crop = self.pose_frame == "crop"
        turn = in_plane(np.arctan2(m[:, 1, 0], m[:, 0, 0]) if crop else np.zeros(len(m)))
        zoom = np.sqrt(np.abs(m[:, 0, 0] * m[:, 1, 1] - m[:, 0, 1] * m[:, 1, 0]))
        rotation = (turn @ np.stack([lab.rotation for lab in labels])).astype(np.float32)
        offset = zoom[:, None] * np.einsum("bij,bj->bi", turn, [lab.offset_m for lab in labels])
        offset = offset.astype(np.float32)
        return [
            {
                "pose_rotation": rotation[b]
                if lab is not _NO_POSE
                else np.eye(3, dtype=np.float32),
                "pose_offset_m": offset[b],
                "joints": lab.joints,
                "hand_scale": lab.scale,
                "has_pose": lab is not _NO_POSE and bool(np.isfinite(lab.offset_m).all()),
            }
            for b, lab in enumerate(labels)
        ]

    def _label(self, s: int) -> PoseLabel:
        """Observation ``s``'s pose label, made once: it does not depend on the epoch (the
        augmentation turns it after), and making it is a third of a sample's time."""
        lab = self._labels.get(s)
        if lab is None:
            a = self.ds.arrays
            if not a["wrist_pose"][s].any():  # a dataset made without hand configurations
                lab = _NO_POSE
            else:
                p = self._pose_label(s, int(a["view"][s]), a["object_depth_mm"].shape[-1])
                # in the batch's dtypes once, not at every epoch
                lab = replace(p, joints=p.joints.astype(np.float32), scale=np.float32(p.scale))
            self._labels[s] = lab
        return lab

    def _pose_label(self, s: int, v: int, size: int) -> PoseLabel:
        a = self.ds.arrays
        return pose_label(
            a["wrist_pose"][s].astype(np.float64),
            a["joints"][s],
            a["hand_scale"][s],
            self.ds.info["grasp_kinds"][int(a["grasp_kind"][s])],
            a["grasp_xyz"][s],
            a["grasp_uv"][s],
            a["object_depth_mm"][v],
            Crop(*a["crop"][v], size=size),
            Intrinsics.from_row(a["intrinsics"][v]),
            a["camera_pose"][v],
            self.pose_frame,
        )


def collate(samples: list[TrainSample]) -> dict:
    """A batch of TrainSamples as tensors, each key stacked (the values and dtypes of
    torch's ``default_collate``, at a third of its time for these flat samples)."""
    return {k: torch.from_numpy(np.stack([s[k] for s in samples])) for k in samples[0]}


class StepBatches(Sampler):
    """Batches of (index, epoch) for steps [start, stop): each epoch is a permutation
    drawn from (seed, stage, epoch); a rank takes its slice of each global batch."""

    def __init__(self, n, batch, seed, stage, start, stop, rank=0, world=1):
        if n == 0:
            raise MultigraspError("no training observations in the dataset")
        self.n, self.batch = n, min(batch, n)
        self.seed, self.stage, self.start, self.stop = seed, stage, start, stop
        self.rank, self.world = rank, world
        self.per_epoch = max(1, n // self.batch)

    def __len__(self) -> int:
        return self.stop - self.start

    def __iter__(self):
        perm, perm_epoch = None, -1
        for step in range(self.start, self.stop):
            epoch, b = divmod(step, self.per_epoch)
            if epoch != perm_epoch:
                perm = np.random.default_rng([self.seed, self.stage, epoch]).permutation(self.n)
                perm_epoch = epoch
            idx = perm[b * self.batch : (b + 1) * self.batch]
            mine = np.array_split(idx, self.world)[self.rank]
            yield [(int(i), epoch) for i in mine]
