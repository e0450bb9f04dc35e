"""Dataset generation: objects -> views -> grasps -> labelled observations -> shards.

Object ``j`` of a dataset depends only on ``(seed, j)``, so shards can be made in
any order, by any number of worker processes or cluster jobs, and a run that was
stopped resumes by making the shards that are missing.
"""

from __future__ import annotations

import logging
import math
import multiprocessing as mp
import os
import time
from collections import Counter
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import trimesh
from PIL import Image

from multigrasp import __version__
from multigrasp.camera import (
    PRESETS,
    Intrinsics,
    look_at,
    metric_crop,
    object_crop,
    project,
    resample,
    transform,
)
from multigrasp.conventions import (
    CROP_PX,
    CROP_SIZE_M,
    HAND_BACKGROUND_MM,
    HEATMAP_SIGMA_PX,
    depth_to_disk,
    heatmap_to_disk,
)
from multigrasp.data import format as fmt
from multigrasp.synth import hand as handmod
from multigrasp.synth.grasp import synthesise
from multigrasp.synth.labels import (
    MAX_AFFORDED,
    MAX_LOOKALIKES,
    heatmap,
    to_crop,
    view_positions,
)
from multigrasp.synth.objects import (
    DEFAULT_VAL_TYPES,
    GRASP_KINDS,
    LOOKALIKE_KINDS,
    TYPES,
    SynthObject,
    make_object,
)
from multigrasp.synth.render import (
    SENSOR_PRESETS,
    SURFACE_CLUTTER,
    SURFACE_OBJECT,
    Scene,
    SensorConfig,
    render_depth,
    render_hand,
)

log = logging.getLogger(__name__)
SENSOR_EFFECTS = ("axial_noise", "lateral_noise", "quantisation", "edges", "shadows", "grazing")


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
    wall: float = 0.3  # probability of a wall behind the object
    backgrounds: str | None = None  # folder of real 16-bit depth PNGs (mm) to overlay on
    types: tuple[str, ...] = tuple(TYPES)
    val_types: tuple[str, ...] = DEFAULT_VAL_TYPES
    split: str = "type"  # "type" (held-out types) or "instance" (held-out instances)
    val_fraction: float = 0.2  # for split = "instance"
    objects_per_shard: int = 8
    max_attempts: int = 8  # grasp attempts per observation before giving up

    def __post_init__(self):
        if self.objects < 1:
            raise ValueError("objects must be at least 1")
        unknown = [t for t in (*self.types, *self.val_types) if t not in TYPES]
        if unknown:
            raise ValueError(f"unknown object type(s) {unknown}; known: {', '.join(TYPES)}")
        if self.camera not in PRESETS:
            raise ValueError(f"unknown camera {self.camera!r}; known: {', '.join(PRESETS)}")
        if self.split not in ("type", "instance"):
            raise ValueError("split must be 'type' or 'instance'")
        bad = [k for k in self.sensor_off if k not in SENSOR_EFFECTS]
        if bad:
            raise ValueError(f"unknown sensor effect(s) {bad}; known: {', '.join(SENSOR_EFFECTS)}")
        if self.views < 1 or self.grasps_per_view < 1:
            raise ValueError("views and grasps_per_view must be at least 1")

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

    def to_dict(self) -> dict:
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def object_type(cfg: SynthConfig, j: int) -> str:
    return cfg.types[j % len(cfg.types)]  # round robin: every type equally often


def object_split(cfg: SynthConfig, j: int, rng: np.random.Generator) -> int:
    """0 = training, 1 = validation."""
    if cfg.split == "type":
        return int(object_type(cfg, j) in cfg.val_types)
    return int(rng.random() < cfg.val_fraction)


def _clutter(rng: np.random.Generator, obj: SynthObject) -> list[trimesh.Trimesh]:
    items = []
    for _ in range(rng.integers(1, 4)):
        d = rng.uniform(obj.radius + 0.15, 0.4)
        a = rng.uniform(0, 2 * np.pi)
        h = rng.uniform(0.03, 0.2)
        if rng.random() < 0.5:
            m = trimesh.creation.box([rng.uniform(0.04, 0.15), rng.uniform(0.04, 0.15), h])
        else:
            m = trimesh.creation.cylinder(rng.uniform(0.02, 0.06), h, sections=24)
        T = trimesh.transformations.rotation_matrix(rng.uniform(0, np.pi), [0, 0, 1])
        T[:3, 3] = [d * np.cos(a), d * np.sin(a), h / 2]
        items.append(m.apply_transform(T))
    return items


def _view_pose(cfg: SynthConfig, obj: SynthObject, k: int, az0: float, rng):
    az = az0 + 2 * np.pi * k / cfg.views + rng.uniform(-1, 1) * np.pi / cfg.views / 2
    el = np.deg2rad(rng.uniform(*cfg.elevation_deg))
    dist = rng.uniform(*cfg.distance_m)
    target = np.array([0.0, 0.0, 0.5 * obj.height]) + rng.normal(0, [0.03, 0.03, 0.01])
    eye = target + dist * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return look_at(eye, target, roll=np.deg2rad(rng.uniform(-3, 3))), az


class Backgrounds:
    """Real depth frames (16-bit PNG, mm) to put behind the rendered object."""

    def __init__(self, folder: str | None):
        self.files = sorted(Path(folder).glob("*.png")) if folder else []
        if folder and not self.files:
            raise ValueError(f"no .png depth frames in backgrounds folder {folder}")

    def overlay(self, render, K: Intrinsics, rng) -> None:
        if not self.files:
            return
        bg = np.asarray(Image.open(self.files[rng.integers(len(self.files))]), dtype=np.float32)
        if bg.ndim != 2:
            raise ValueError("background frames must be single-channel 16-bit depth PNGs")
        v0 = rng.integers(0, max(1, bg.shape[0] - K.height + 1))
        u0 = rng.integers(0, max(1, bg.shape[1] - K.width + 1))
        bg = np.pad(
            bg[v0 : v0 + K.height, u0 : u0 + K.width],
            ((0, max(0, K.height - bg.shape[0])), (0, max(0, K.width - bg.shape[1]))),
        )
        behind = (render.label != SURFACE_OBJECT) & (render.depth_mm > 0)
        if not behind.any() or not (bg[behind] > 0).any():
            return
        shift = np.median(render.depth_mm[behind]) - np.median(bg[behind][bg[behind] > 0])
        render.depth_mm[behind] = np.where(bg[behind] > 0, bg[behind] + shift, 0.0)


def render_view(
    cfg: SynthConfig,
    obj: SynthObject,
    scene: Scene,
    k: int,
    az0: float,
    rng,
    backgrounds: Backgrounds | None = None,
):
    """View ``k`` of an object: (view arrays without the object's index, type and split,
    the render, camera-from-world, crop), or None when the object is hardly seen."""
    K = cfg.intrinsics
    sensor = cfg.sensor
    centre_obj = obj.mesh.bounds.mean(axis=0)
    T_wc, az = _view_pose(cfg, obj, k, az0, rng)
    T_cw = np.linalg.inv(T_wc)
    c_cam = transform(T_cw, centre_obj)
    guess = metric_crop(project(c_cam, K), c_cam[2], K, 1.3 * cfg.crop_size_m, cfg.crop_px)
    window = guess.frame_bounds()
    render = render_depth(scene, K, T_wc, window, sensor, rng)
    if backgrounds is not None:
        backgrounds.overlay(render, K, rng)
    mask = render.label == SURFACE_OBJECT
    if mask.sum() < 20:
        return None
    crop = object_crop(mask, render.clean_mm, K, cfg.crop_size_m, cfg.crop_px)
    if rng.random() < sensor.far_cut_prob:  # many captures mask the far range
        far = np.median(render.clean_mm[mask]) + 1000.0 * rng.uniform(*sensor.far_cut_m)
        render.depth_mm[render.depth_mm > far] = 0.0
    obj_depth, _ = resample(render.depth_mm, crop)
    obj_mask, _ = resample(mask.astype(np.float32), crop, invalid=-1.0)
    object_mask = (obj_mask > 0.5).astype(np.uint8)
    view = {
        "object_depth_mm": depth_to_disk(obj_depth),
        "object_mask": object_mask,
        "crop": crop.as_array(),
        "intrinsics": np.array([K.fx, K.fy, K.cx, K.cy, K.width, K.height], np.float64),
        "camera_pose": T_wc,
        "view_azimuth": np.float32(az),
        **view_positions(obj, T_cw, K, crop, az, object_mask),
    }
    return view, render, T_cw, crop


def make_object_samples(cfg: SynthConfig, j: int, backgrounds: Backgrounds | None = None):
    """All views and observations of object ``j``: (view arrays, sample arrays, stats)."""
    rng = np.random.default_rng([cfg.seed, j])
    type_name = object_type(cfg, j)
    split = object_split(cfg, j, rng)
    obj = make_object(type_name, rng)
    meshes, labels = [obj.mesh], [SURFACE_OBJECT]
    if rng.random() < cfg.clutter:
        clutter = _clutter(rng, obj)
        meshes += clutter
        labels += [SURFACE_CLUTTER] * len(clutter)
    wall = None
    az0 = rng.uniform(0, 2 * np.pi)
    if rng.random() < cfg.wall:
        a = rng.uniform(0, 2 * np.pi)
        n = np.array([np.cos(a), np.sin(a), 0.0])
        wall = (n, -rng.uniform(0.3, 1.0))  # plane n.x = c behind the object seen from +n
    scene = Scene(meshes, labels, wall)
    K = cfg.intrinsics
    stats = {"rejections": Counter(), "views_skipped": 0}
    views, samples = [], []
    for k in range(cfg.views):
        seen = render_view(cfg, obj, scene, k, az0, rng, backgrounds)
        if seen is None:
            stats["views_skipped"] += 1
            continue
        view, render, T_cw, crop = seen
        view.update(object_index=np.int64(j), split=np.uint8(split))
        view["object_type"] = np.int16(list(TYPES).index(type_name))
        view_window = crop.frame_bounds()
        v = len(views)
        n_ok = 0
        for _ in range(cfg.grasps_per_view):
            s = _observe(cfg, obj, scene, render, T_cw, K, crop, view_window, rng, stats)
            if s is not None:
                s["view"] = np.int32(v)
                samples.append(s)
                n_ok += 1
        if n_ok:
            views.append(view)
        else:
            stats["views_skipped"] += 1
    stats["type"] = type_name
    stats["split"] = split
    return views, samples, stats


def _observe(cfg, obj, scene, render, T_cw, K, crop, window, rng, stats):
    """One observation: a random afforded grasp, closed, rendered and labelled."""
    for _ in range(cfg.max_attempts):
        kind = obj.affords[rng.integers(len(obj.affords))]
        g = synthesise(obj, kind, rng)
        if not g.ok:
            stats["rejections"][f"{kind}:{g.closure.failure}"] += 1
            continue
        ends, radii, _ = handmod.capsules(g.closure.pose)
        ends_cam = ends @ T_cw[:3, :3].T + T_cw[:3, 3]
        hand_mm, _ = render_hand(ends_cam, radii, K, render.clean_mm, window)
        hand_c, frac = resample(hand_mm, crop, invalid=HAND_BACKGROUND_MM)
        if (frac >= 0.5).sum() == 0:
            stats["rejections"][f"{kind}:hidden"] += 1
            continue
        centre_cam, centre_uv = to_crop(g.centre[None], T_cw, K, crop)
        contact_cam, _ = to_crop(g.contact_centroid[None], T_cw, K, crop)
        contacts_cam = to_crop(g.closure.contact_points, T_cw, K, crop)[0]
        visible = _any_visible(contacts_cam, K, render.clean_mm)
        pose = g.closure.pose
        wrist = np.eye(4)
        wrist[:3, :3] = T_cw[:3, :3] @ pose.R
        wrist[:3, 3] = T_cw[:3, :3] @ pose.t + T_cw[:3, 3]
        stats["rejections"][f"{kind}:ok"] += 1
        return {
            "grasp_kind": np.int8(GRASP_KINDS.index(kind)),
            "grasp_uv": centre_uv[0].astype(np.float32),
            "grasp_xyz": centre_cam[0].astype(np.float32),
            "contact_centroid_xyz": contact_cam[0].astype(np.float32),
            "approach": (T_cw[:3, :3] @ g.approach).astype(np.float32),
            "wrist_pose": wrist.astype(np.float32),
            "hand_scale": np.float32(pose.scale),
            "joints": np.array(list(pose.joints().values()), np.float32),
            "n_contacts": np.int16(len(g.closure.contact_links)),
            "visible": np.bool_(visible),
            "heatmap": heatmap_to_disk(heatmap(centre_uv[0], cfg.crop_px, cfg.heatmap_sigma_px)),
            "hand_depth_mm": depth_to_disk(hand_c),
            "hand_mask": (frac >= 0.5).astype(np.uint8),
        }
    return None


def _any_visible(points_cam: np.ndarray, K: Intrinsics, clean_mm: np.ndarray) -> bool:
    """Whether any contact point is seen by the camera (not behind a nearer surface)."""
    if not len(points_cam):
        return False
    u = np.rint(K.fx * points_cam[:, 0] / points_cam[:, 2] + K.cx).astype(int)
    v = np.rint(K.fy * points_cam[:, 1] / points_cam[:, 2] + K.cy).astype(int)
    ok = (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
    z = points_cam[ok, 2] * 1000.0
    return bool(np.any(z <= clean_mm[v[ok], u[ok]] + 5.0))


def _stack(items: list[dict], fields: dict, cfg: SynthConfig) -> dict[str, np.ndarray]:
    sizes = {
        "S": cfg.crop_px,
        "A": MAX_AFFORDED,
        "L": MAX_LOOKALIKES,
        "J": len(handmod.JOINT_NAMES),
    }
    out = {}
    for name, (dtype, shape) in fields.items():
        shp = tuple(sizes.get(s, s) for s in shape)
        out[name] = (
            np.stack([it[name] for it in items]).astype(dtype)
            if items
            else np.zeros((0, *shp), dtype)
        )
    return out


def make_shard(cfg: SynthConfig, root: Path, index: int) -> dict:
    """Make and atomically write shard ``index``; returns its statistics."""
    t0 = time.perf_counter()
    backgrounds = Backgrounds(cfg.backgrounds) if cfg.backgrounds else None
    views, samples, rejections = [], [], Counter()
    per_type, skipped = Counter(), 0
    first = index * cfg.objects_per_shard
    for j in range(first, min(first + cfg.objects_per_shard, cfg.objects)):
        v, s, st = make_object_samples(cfg, j, backgrounds)
        for x in s:
            x["view"] = np.int32(x["view"] + len(views))
        views += v
        samples += s
        rejections.update(st["rejections"])
        per_type[st["type"]] += len(s)
        skipped += st["views_skipped"]
    meta = {
        "shard": index,
        "objects": list(range(first, min(first + cfg.objects_per_shard, cfg.objects))),
        "rejections": dict(sorted(rejections.items())),
        "samples_per_type": dict(sorted(per_type.items())),
        "views_skipped": skipped,
    }
    arrays = {**_stack(views, fmt.VIEW_FIELDS, cfg), **_stack(samples, fmt.SAMPLE_FIELDS, cfg)}
    fmt.write_shard(root, index, arrays, meta)
    meta["seconds"] = time.perf_counter() - t0
    meta["samples"] = len(samples)
    return meta


def dataset_info(cfg: SynthConfig) -> dict:
    types = [
        {
            "name": t,
            "family": TYPES[t].family,
            "index": i,
            "split": "validation" if (cfg.split == "type" and t in cfg.val_types) else "training",
        }
        for i, t in enumerate(TYPES)
    ]
    return {
        "format": fmt.FORMAT_NAME,
        "version": fmt.FORMAT_VERSION,
        "generator": f"multigrasp {__version__}",
        "config": cfg.to_dict(),
        "num_shards": cfg.num_shards,
        "object_types": types,
        "grasp_kinds": list(GRASP_KINDS),
        "lookalike_kinds": list(LOOKALIKE_KINDS),
        "joint_names": list(handmod.JOINT_NAMES),
        "intrinsics": cfg.intrinsics.to_dict(),
        "sensor": cfg.sensor.to_dict(),
        "hand_background_mm": HAND_BACKGROUND_MM,
    }


def _worker(args):
    cfg, root, index = args
    return make_shard(cfg, root, index)


def generate(
    cfg: SynthConfig,
    out: str | Path,
    workers: int = 1,
    shard: int = 0,
    num_shards: int = 1,
    progress: bool = True,
) -> dict:
    """Make every missing shard assigned to this job (shard % num_shards), then the summary.

    Returns the summary dict (also written to ``out/summary.json`` once all shards exist).
    """
    root = Path(out)
    if num_shards < 1 or not 0 <= shard < num_shards:
        raise ValueError(
            f"need 0 <= shard < num_shards, got shard={shard}, num_shards={num_shards}"
        )
    if workers < 1:
        raise ValueError("workers must be at least 1")
    try:
        root.mkdir(parents=True, exist_ok=True)
        probe = root / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise ValueError(f"cannot write to {root}: {e}") from e
    info = dataset_info(cfg)
    existing = root / "dataset.json"
    if existing.exists():
        old = fmt.read_dataset_json(root)
        if old["config"] != info["config"]:
            raise ValueError(
                f"{root} holds a dataset made with other settings; resume with the same "
                "settings or choose a new --out"
            )
    else:
        fmt.atomic_write_json(existing, info)
    todo = [i for i in range(cfg.num_shards) if i % num_shards == shard]
    todo = [i for i in todo if not fmt.shard_path(root, i).exists()]
    from tqdm import tqdm

    bar = tqdm(total=len(todo), desc="synth shards", unit="shard", disable=not progress)
    t0 = time.perf_counter()
    n_samples = 0
    jobs = [(cfg, root, i) for i in todo]
    if workers == 1:
        results = map(_worker, jobs)
    else:
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")  # one core per worker; workers give the parallelism
        pool = mp.get_context("spawn").Pool(workers)
        results = pool.imap_unordered(_worker, jobs)
    try:
        for meta in results:
            n_samples += meta["samples"]
            bar.update(1)
            bar.set_postfix(
                obs=n_samples, obs_per_s=f"{n_samples / (time.perf_counter() - t0):.1f}"
            )
    finally:
        bar.close()
        if workers > 1:
            pool.close()
            pool.join()
    elapsed = time.perf_counter() - t0
    summary = summarise(root)
    summary["this_run"] = {
        "shards_made": len(todo),
        "observations": n_samples,
        "seconds": elapsed,
        "workers": workers,
    }
    if summary["complete"]:
        fmt.atomic_write_json(root / "summary.json", summary)
    return summary


def summarise(root: str | Path) -> dict:
    """Counts per type, split and grasp kind, rejections and depth ranges of a dataset."""
    root = Path(root)
    info = fmt.read_dataset_json(root)
    names = [t["name"] for t in info["object_types"]]
    done = fmt.complete_shards(root, info["num_shards"])
    per_type, per_split, per_kind, rejections = Counter(), Counter(), Counter(), Counter()
    views = samples = visible = 0
    depth_lo, depth_hi, hand_px = [], [], []
    for i in done:
        a, meta = fmt.read_shard(fmt.shard_path(root, i))
        rejections.update(meta["rejections"])
        views += len(a["split"])
        samples += len(a["view"])
        visible += int(a["visible"].sum())
        sv = a["split"][a["view"]]
        for t, s in zip(a["object_type"][a["view"]], sv):
            per_type[names[t]] += 1
            per_split["validation" if s else "training"] += 1
        for k in a["grasp_kind"]:
            per_kind[info["grasp_kinds"][k]] += 1
        d = a["object_depth_mm"].astype(np.float32)
        d[d == 0] = np.nan
        if len(d):
            depth_lo.append(np.nanmin(d))
            depth_hi.append(np.nanmax(d))
        hand_px.append(a["hand_mask"].reshape(len(a["view"]), -1).sum(1))
    hp = np.concatenate(hand_px) if hand_px else np.zeros(0)
    attempts = sum(v for k, v in rejections.items())
    accepted = sum(v for k, v in rejections.items() if k.endswith(":ok"))
    return {
        "complete": len(done) == info["num_shards"],
        "shards": {"done": len(done), "total": info["num_shards"]},
        "views": views,
        "observations": samples,
        "observations_per_type": dict(sorted(per_type.items())),
        "observations_per_split": dict(sorted(per_split.items())),
        "observations_per_grasp_kind": dict(sorted(per_kind.items())),
        "grasp_attempts": attempts,
        "grasp_acceptance": accepted / attempts if attempts else 0.0,
        "rejections": {k: v for k, v in sorted(rejections.items()) if not k.endswith(":ok")},
        "object_depth_mm": {
            "min": float(min(depth_lo)) if depth_lo else None,
            "max": float(max(depth_hi)) if depth_hi else None,
        },
        "hand_pixels": {
            "mean": float(hp.mean()) if len(hp) else 0.0,
            "min": int(hp.min()) if len(hp) else 0,
        },
        "contacts_visible_fraction": visible / samples if samples else 0.0,
    }


__all__ = ["SynthConfig", "generate", "make_object_samples", "make_shard", "summarise"]


def render_frame(
    type_name: str,
    seed: int = 0,
    camera: str = "kinect_v2",
    noise: bool = True,
    distance_m: float = 0.9,
    elevation_deg: float = 40.0,
    azimuth_deg: float = 30.0,
):
    """One whole depth frame of an object on the table, as a user's camera would give it.

    Returns (depth uint16 mm (H, W), intrinsics, world-from-camera pose, the object).
    Used for the shipped sample frames and for tests with known geometry.
    """
    rng = np.random.default_rng([seed, 7919])
    obj = make_object(type_name, rng)
    K = PRESETS[camera]
    az, el = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    target = np.array([0.0, 0.0, 0.5 * obj.height])
    eye = target + distance_m * np.array(
        [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
    )
    T_wc = look_at(eye, target)
    sensor = SENSOR_PRESETS[camera] if noise else SensorConfig.noise_free()
    sensor = replace(sensor, far_cut_prob=0.0)
    r = render_depth(
        Scene([obj.mesh], [SURFACE_OBJECT]), K, T_wc, (0, 0, K.width, K.height), sensor, rng
    )
    return depth_to_disk(r.depth_mm), K, T_wc, obj
