"""The settings of a training run (saved in RUN/config.json and in model.json)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, fields

from multigrasp.conventions import BINARY_THRESHOLD, CERTAINTY_TOL_PX
from multigrasp.errors import MultigraspError
from multigrasp.losses import HAND_DEPTH_LOSSES
from multigrasp.models.configs import CONFIGS
from multigrasp.models.normalise import InputNorm


class TrainingError(MultigraspError):
    """A run that cannot go on; the message says why and what to do."""


CERTAINTY_LABELS = ("auto", "per_type")
# Eq. 1 with w = 1 (after the warm-up), hard Eq. 2, Eq. 3's squared depth term
PAPER_RECIPE = {"w": 1.0, "relaxed_wta": 0.0, "hand_depth_loss": "eq3"}


PRECISIONS = ("auto", "fp32", "bf16")  # what `train --precision` takes


@dataclass
class TrainConfig:
    """Everything that determines a training run. Each network of the registry has a
    ``NAME_steps`` field and a ``NAME`` config dict."""

    data: str | list[str]  # a dataset directory, or several trained on as one
    out: str
    # steps of each network; the measured best recipe (docs/training.md)
    position_steps: int = 6000
    hand_steps: int = 4000
    certainty_steps: int = 3000
    pose_steps: int = 3000
    batch_size: int = 64  # global batch (split over ranks under torchrun)
    lr: float = 2e-3  # AdamW peak learning rate
    weight_decay: float = 1e-4
    warmup_steps: int = 200  # linear learning-rate warm-up, then cosine decay to 5 %
    seed: int = 0
    init: str | None = None  # a model directory whose weights each network starts from
    device: str = "auto"  # auto | cpu | cuda
    workers: int = 0  # data-loading processes: on 2 cores none is fastest (docs/training.md)
    # one of PRECISIONS; bf16: the forward pass and losses under autocast; auto: bf16
    # where the device computes it natively (training.loop.precision), else fp32
    precision: str = "auto"
    checkpoint_every: int = 500
    log_every: int = 25
    augment: bool = True  # paper Sec. 3.2 augmentation of training samples
    # Eq. 1 and 2. The defaults are the measured best recipe (docs/training.md): relaxed
    # winner-take-all and no second term; PAPER_RECIPE is the paper's setting
    w: float = 0.0  # weight of Eq. 1's second term (the paper: 1)
    eps: float = 1e-6
    binary_threshold: float = BINARY_THRESHOLD  # Binary() of Eq. 2
    wta_warmup_steps: int = 1000  # w = 0 for these first steps: the channels become
    # distinct by Eq. 2 alone before the second term acts (docs/training.md)
    relaxed_wta: float = 0.05  # > 0: relaxed winner-take-all epsilon (the paper: 0, hard)
    # Eq. 3
    teacher_forcing: bool = False  # psi sees the true heatmap instead of phi(x)^k
    # one of losses.HAND_DEPTH_LOSSES; l1, the measured best (docs/training.md): the
    # median hand of a place where Eq. 3's squared term (eq3, the paper's) gives their mean
    hand_depth_loss: str = "l1"
    # Eq. 4
    certainty_tol_px: float = CERTAINTY_TOL_PX  # graspable if its peak is this close
    certainty_extra: bool = True  # also train on true afforded / look-alike heatmaps
    certainty_shift_px: int = 0  # > 0: also train Phi on phi's channels moved by up to
    # this many pixels, labelled by where their peak lands: negatives beside the object
    # and off its parts that phi itself rarely makes on the training types
    certainty_labels: str = "auto"  # auto: y = 1 where a channel's peak is near an
    # afforded place; per_type: the paper's Sec. 2.3 rule, y = 1 for the channels chosen
    # in advance for the object's family (stages.per_type_channels)
    # the pose network: weight of the loss on the hand's joint points (losses.pose_loss)
    pose_points: float = 1.0
    norm: dict = field(default_factory=lambda: InputNorm().to_dict())
    position: dict = field(default_factory=lambda: CONFIGS["position"]().to_dict())
    hand: dict = field(default_factory=lambda: CONFIGS["hand"]().to_dict())
    certainty: dict = field(default_factory=lambda: CONFIGS["certainty"]().to_dict())
    pose: dict = field(default_factory=lambda: CONFIGS["pose"]().to_dict())

    def __post_init__(self):
        for name in [f"{n}_steps" for n in CONFIGS] + ["warmup_steps", "wta_warmup_steps"]:
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 0:
                raise MultigraspError(
                    f"{name} must be a whole number >= 0, not {getattr(self, name)}"
                )
        for name in ("batch_size", "checkpoint_every", "log_every"):
            if getattr(self, name) < 1:
                raise MultigraspError(f"{name} must be at least 1, not {getattr(self, name)}")
        if self.precision not in PRECISIONS:
            raise MultigraspError(
                f"precision must be one of {', '.join(PRECISIONS)}, not {self.precision!r}"
            )
        if self.workers < 0:
            raise MultigraspError(f"workers must be >= 0, not {self.workers}")
        for name in (
            "lr",
            "weight_decay",
            "w",
            "eps",
            "relaxed_wta",
            "certainty_tol_px",
            "pose_points",
        ):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0:
                raise MultigraspError(f"{name} must be a finite number >= 0, not {v}")
        if not 0 < self.binary_threshold < 1:
            raise MultigraspError(
                f"binary_threshold must lie in (0, 1), not {self.binary_threshold}"
            )
        if self.hand_depth_loss not in HAND_DEPTH_LOSSES:
            raise MultigraspError(
                f"hand_depth_loss must be one of {', '.join(HAND_DEPTH_LOSSES)}, "
                f"not {self.hand_depth_loss!r}"
            )
        if self.certainty_labels not in CERTAINTY_LABELS:
            raise MultigraspError(
                f"certainty_labels must be auto or per_type, not {self.certainty_labels!r}"
            )

    def steps(self, network: str) -> int:
        return getattr(self, f"{network}_steps")

    def network(self, name: str) -> dict:
        """The config dict of network ``name``."""
        return getattr(self, name)

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def defaults(cls) -> dict:
        """Every field's default (``data`` and ``out`` empty), for --help and old runs."""
        return asdict(cls(data="", out=""))

    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in fields(cls)]
