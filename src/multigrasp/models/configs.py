"""The networks' configs (what model.json stores for each), apart from the networks so
that the command line reads their defaults without importing torch. ``CONFIGS``
names the networks in the order they are trained."""

from __future__ import annotations

from dataclasses import asdict, dataclass

POSE_SEES = ("heatmap", "place")


@dataclass
class PositionConfig:
    channels: int = 3  # C, heatmap channels = grasping methods recalled (the paper: 3)
    widths: tuple[int, ...] = (8, 24, 48, 64)  # encoder widths at 64, 32, 16, 8 px
    init_bias: float = -4.0  # output bias: heatmaps start near 0, not at the 0.5 trap
    head_init_std: float = 1.0  # large random output weights: channels start unlike each
    # other, so Eq. 2 hands different modes to different channels (symmetry breaking)

    def to_dict(self) -> dict:
        return {**asdict(self), "widths": list(self.widths)}


@dataclass
class HandConfig:
    outputs: int = 2  # 2 = region likelihood + depth (the paper); 1 = depth only (Fig. 4 c)
    widths: tuple[int, ...] = (8, 24, 48, 64)  # encoder widths at 64, 32, 16, 8 px
    region_threshold: float = 0.5  # recall binarises the region at this likelihood
    # psi sees the crop averaged down by this factor and its outputs are resized back:
    # its cost is per layer at that size, so in recall about 3 x faster than at the
    # paper's 1, as accurate within the noise (docs/evaluation.md)
    stride: int = 2

    def to_dict(self) -> dict:
        return {**asdict(self), "widths": list(self.widths)}


@dataclass
class CertaintyConfig:
    widths: tuple[int, ...] = (8, 16, 32, 64)  # encoder widths at 64, 32, 16, 8 px
    stride: int = 2  # Phi sees the crop averaged down by this factor (about 2 x faster)

    def to_dict(self) -> dict:
        return {**asdict(self), "widths": list(self.widths)}


@dataclass
class PoseConfig:
    widths: tuple[int, ...] = (16, 32, 64, 128)  # one stage each, at half the size
    convs: int = 2  # 3x3 convolutions a stage: the first of stride 2, the rest of 1
    hidden: int = 256
    size: int = 64  # input crop size (the flattened features depend on it)
    frame: str = "gravity"  # the frame of rotation and offset (hand.pose_labels.label_frame)
    sees: str = "place"  # "place": a Gaussian at the method's peak (in training the true
    # heatmap, at the grasp its label is measured from), or "heatmap": phi's heatmap
    # (convs, frame and sees: the measured best options, docs/training.md)

    def to_dict(self) -> dict:
        return {**asdict(self), "widths": list(self.widths)}


@dataclass
class SegmenterConfig:
    """The object splitter's (models.segmenter), apart from the four networks."""

    widths: tuple[int, ...] = (8, 16, 32, 64, 64)  # encoder widths, each stage half the size

    def to_dict(self) -> dict:
        return {**asdict(self), "widths": list(self.widths)}


CONFIGS: dict[str, type] = {
    "position": PositionConfig,
    "hand": HandConfig,
    "certainty": CertaintyConfig,
    "pose": PoseConfig,
}
