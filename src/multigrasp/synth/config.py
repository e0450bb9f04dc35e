"""The settings that determine a dataset's bytes (stored in dataset.json)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from multigrasp import compat
from multigrasp.camera import PRESETS, Intrinsics
from multigrasp.conventions import CROP_PX, CROP_SIZE_M, HEATMAP_SIGMA_PX
from multigrasp.errors import MultigraspError
from multigrasp.synth.catalogue import DEFAULT_VAL_TYPES, TYPES
from multigrasp.synth.placements import PLACEMENTS
from multigrasp.synth.sensor import SENSOR_PRESETS, SensorConfig

SENSOR_EFFECTS = ("axial_noise", "lateral_noise", "quantisation", "edges", "shadows", "grazing")
TYPE_ORDERS = ("families", "catalogue")
PHYSICS_MODES = ("off", "label", "keep")


@dataclass
class SynthConfig:
    """Everything that determines a dataset's bytes (stored in dataset.json)."""

    objects: int = 800  # object instances; 800 x 8 views x 3 grasps ~ 19,000 observations
    seed: int = 0
    views: int = 8  # viewing angles per object (paper Sec. 3.2)
    grasps_per_view: int = 3  # observations (one grasp each) per object image
    camera: str = "kinect_v2"  # intrinsics preset (camera.PRESETS)
    distance_m: tuple[float, float] = (0.6, 1.5)
    elevation_deg: tuple[float, float] = (20.0, 65.0)
    crop_size_m: float = CROP_SIZE_M
    crop_px: int = CROP_PX
    heatmap_sigma_px: float = HEATMAP_SIGMA_PX
    noise: bool = True  # the sensor model; False = noise-free depth
    sensor_off: tuple[str, ...] = ()  # sensor effects to switch off, e.g. ("shadows",)
    clutter: float = 0.5  # probability that an object gets 1-3 clutter items
    neighbours: float = 0.5  # probability that it gets 1-2 other objects of its split
    # beside it (scene.add_neighbours; their grasp places are look-alikes)
    items: float = 0.0  # probability that it gets 1-3 loose items beside it: a vessel of
    # its split lying, a pen, knife or spoon, a ball, a box or bottle (synth.items)
    wall: float = 0.3  # probability of a wall behind the object
    backgrounds: str | None = None  # folder of real 16-bit depth PNGs (mm) to overlay on
    types: tuple[str, ...] = tuple(TYPES)
    val_types: tuple[str, ...] = DEFAULT_VAL_TYPES
    split: str = "type"  # "type" (held-out types) or "instance" (held-out instances)
    val_fraction: float = 0.2  # for split = "instance"
    objects_per_shard: int = 8
    max_attempts: int = 8  # grasp attempts per observation before giving up
    physics: str = "keep"  # check each grasp in MuJoCo (multigrasp.physics): "keep" stores
    # only the grasps that hold, "label" stores every one with its outcome, "off" checks none
    # (about twice as fast; 86 % of the per_type grasps hold)
    force_closure: bool = False  # also refuse grasps whose contacts are not in force
    # closure (synth.grasp.closure_quality; "contact" rim grasps are placed off-centre)
    placements: str = "per_type"  # synth.placements.PLACEMENTS: "per_type" draws each kind's
    # placements from distributions searched on the physics protocol, per object type
    # where one was searched; "searched_knobs" (per kind only), "searched" (no knob
    # search), "holding" and "contact" are the earlier generators' (docs/synthesis.md)
    type_order: str = "families"  # object j's type: "families" takes the families in
    # turn, so any 5 objects cover all five; "catalogue" cycles through ``types`` as
    # listed (multigrasp before this field: the shipped model's data)

    def __post_init__(self):
        if self.objects < 1:
            raise MultigraspError("objects must be at least 1")
        unknown = [t for t in (*self.types, *self.val_types) if t not in TYPES]
        if unknown:
            raise MultigraspError(f"unknown object type(s) {unknown}; known: {', '.join(TYPES)}")
        if self.camera not in PRESETS:
            raise MultigraspError(f"unknown camera {self.camera!r}; known: {', '.join(PRESETS)}")
        if self.split not in ("type", "instance"):
            raise MultigraspError("split must be 'type' or 'instance'")
        bad = [k for k in self.sensor_off if k not in SENSOR_EFFECTS]
        if bad:
            raise MultigraspError(
                f"unknown sensor effect(s) {bad}; known: {', '.join(SENSOR_EFFECTS)}"
            )
        if self.type_order not in TYPE_ORDERS:
            raise MultigraspError(
                f"type_order must be one of {TYPE_ORDERS}, not {self.type_order!r}"
            )
        if self.physics not in PHYSICS_MODES:
            raise MultigraspError(f"physics must be one of {PHYSICS_MODES}, not {self.physics!r}")
        if self.placements not in PLACEMENTS:
            raise MultigraspError(
                f"placements must be one of {PLACEMENTS}, not {self.placements!r}"
            )
        for name in ("clutter", "neighbours", "items", "wall"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise MultigraspError(
                    f"{name} is a probability in [0, 1], not {getattr(self, name)}"
                )
        if self.views < 1 or self.grasps_per_view < 1:
            raise MultigraspError("views and grasps_per_view must be at least 1")

    @property
    def num_shards(self) -> int:
        return math.ceil(self.objects / self.objects_per_shard)

    @property
    def intrinsics(self) -> Intrinsics:
        return PRESETS[self.camera]

    @property
    def sensor(self) -> SensorConfig:
        if not self.noise:
            return SensorConfig.noise_free()
        return replace(SENSOR_PRESETS[self.camera], **{k: False for k in self.sensor_off})

    @classmethod
    def from_dict(cls, d: dict) -> SynthConfig:
        """The config of a dataset.json (lists back to tuples; fields it predates take
        the values it was made with: compat.DATASET_CONFIG)."""
        names = {f.name for f in fields(cls)}
        kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in names}
        return cls(**compat.dataset_config(kw))

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def type_cycle(cfg: SynthConfig) -> tuple[str, ...]:
    """The order in which objects take their types (every type equally often)."""
    if cfg.type_order == "catalogue":
        return cfg.types
    by_family: dict[str, list[str]] = {}
    for t in cfg.types:
        by_family.setdefault(TYPES[t].family, []).extend([t] * TYPES[t].weight)
    rounds = max(len(v) for v in by_family.values())
    turns = [fam[r] for r in range(rounds) for fam in by_family.values() if r < len(fam)]
    return tuple(turns)


def object_type(cfg: SynthConfig, j: int) -> str:
    cycle = type_cycle(cfg)
    return cycle[j % len(cycle)]


def object_split(cfg: SynthConfig, j: int, rng: np.random.Generator) -> int:
    """0 = training, 1 = validation."""
    if cfg.split == "type":
        return int(object_type(cfg, j) in cfg.val_types)
    return int(rng.random() < cfg.val_fraction)
