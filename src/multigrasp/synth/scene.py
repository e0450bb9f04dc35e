"""A scene and its views: the object with clutter, a wall, real backgrounds; a camera
pose per view; the rendered frame cut to the object's metric crop and labelled."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import trimesh

from multigrasp.camera import (
    PRESETS,
    Crop,
    Intrinsics,
    look_at,
    metric_crop,
    object_crop,
    project,
    resample,
    transform,
)
from multigrasp.conventions import MM_PER_M, depth_to_disk
from multigrasp.errors import MultigraspError
from multigrasp.frames.depth import load_depth
from multigrasp.synth.catalogue import FIXED_TYPES, make_object
from multigrasp.synth.config import SynthConfig
from multigrasp.synth.labels import Neighbour, camera_azimuth, view_positions
from multigrasp.synth.objects import GRASP_KINDS, SynthObject
from multigrasp.synth.render import (
    SURFACE_CLUTTER,
    SURFACE_OBJECT,
    DepthRender,
    Scene,
    render_depth,
)
from multigrasp.synth.sensor import SENSOR_PRESETS, SensorConfig


def clutter_items(rng: np.random.Generator, obj: SynthObject) -> list[trimesh.Trimesh]:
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


NEIGHBOURS = (1, 2)  # how many neighbours an object gets, when it gets any
NEIGHBOUR_GAP_M = (0.002, 0.04)  # between the bodies (rims where wider); half touch
NEIGHBOUR_TRIES = 6  # placements tried, each 1 cm further out, before one is dropped
CLEAR_M = 0.001  # surfaces of two objects at least this far apart
CLEAR_POINTS = 1500  # surface points of each mesh checked against the other's solid
CLUTTER_OBJECTS = (2, 6)  # objects per scene, both ends included
CLUTTER_TOUCH_SHARE = 0.5  # share of objects placed touching a neighbour
CLUTTER_GAP_M_TOUCH = 0.002  # between touching bodies
CLUTTER_GAP_M = (0.01, 0.06)  # between the others' bodies
MIN_SEEN_PX = 10  # a view whose object has fewer crop cells with depth is skipped


def _footprint(obj: SynthObject) -> float:
    """The body's widest radius (its rim where that is wider than mid height)."""
    rim = obj.regions.get("rim")
    return max(obj.radius, rim.size if rim is not None else 0.0)


def _surface_points(mesh: trimesh.Trimesh, rng) -> np.ndarray:
    v = mesh.vertices
    return v[rng.choice(len(v), CLEAR_POINTS, replace=False)] if len(v) > CLEAR_POINTS else v


def _clear(a_sdf, a_mesh, b_sdf, b_mesh, rng) -> bool:
    """Whether two solids (world-frame sdf and mesh each) do not overlap."""
    return bool(
        a_sdf(_surface_points(b_mesh, rng)).min() > CLEAR_M
        and b_sdf(_surface_points(a_mesh, rng)).min() > CLEAR_M
    )


def split_pool(cfg: SynthConfig, split: int) -> list[str]:
    """The types an object of ``split`` may have beside it: those of its own split, so
    that no held-out type is seen in training."""
    pool = list(cfg.types)
    if cfg.split == "type":
        pool = [t for t in pool if (t in cfg.val_types) == bool(split)] or pool
    return pool


def add_neighbours(
    cfg: SynthConfig, obj: SynthObject, scene: Scene, split: int, rng
) -> list[Neighbour]:
    """With probability ``cfg.neighbours``, 1-2 other objects (of the types of the same
    split) standing by ``obj``, touching it or a few cm away, clear of it and of each
    other; added to the scene as clutter. None drawn when ``cfg.neighbours`` is 0."""
    if not cfg.neighbours or rng.random() >= cfg.neighbours:
        return []
    pool = split_pool(cfg, split)
    out: list[Neighbour] = []
    for _ in range(rng.integers(NEIGHBOURS[0], NEIGHBOURS[1] + 1)):
        nb = make_object(pool[rng.integers(len(pool))], rng)
        a, yaw = rng.uniform(0, 2 * np.pi, 2)
        gap = rng.uniform(*NEIGHBOUR_GAP_M)
        for _ in range(NEIGHBOUR_TRIES):
            d = _footprint(obj) + _footprint(nb) + gap
            T = placed(d * np.array([np.cos(a), np.sin(a)]), yaw)
            n = Neighbour(nb, T, nb.mesh.copy().apply_transform(T))
            others = [(obj.sdf, obj.mesh)] + [(m.sdf, m.mesh) for m in out]
            if all(_clear(n.sdf, n.mesh, s, m, rng) for s, m in others):
                out.append(n)
                scene.meshes.append(n.mesh)
                scene.labels.append(SURFACE_CLUTTER)
                break
            gap += 0.01
    return out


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
            raise MultigraspError(f"no .png depth frames in backgrounds folder {folder}")
        for f in self.files:  # each checked before the first is used: 16-bit, plausible depth
            load_depth(f)

    def overlay(self, render, K: Intrinsics, rng) -> None:
        if not self.files:
            return
        bg = load_depth(self.files[rng.integers(len(self.files))])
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


def make_scene(cfg: SynthConfig, obj: SynthObject, rng: np.random.Generator) -> Scene:
    """The object, maybe with 1-3 clutter items beside it and a wall behind it."""
    meshes, labels = [obj.mesh], [SURFACE_OBJECT]
    if rng.random() < cfg.clutter:
        items = clutter_items(rng, obj)
        meshes += items
        labels += [SURFACE_CLUTTER] * len(items)
    return Scene(meshes, labels, None)


def add_wall(scene: Scene, cfg: SynthConfig, rng: np.random.Generator) -> None:
    """With probability ``cfg.wall``, a vertical plane n.x = c behind the object."""
    if rng.random() < cfg.wall:
        a = rng.uniform(0, 2 * np.pi)
        n = np.array([np.cos(a), np.sin(a), 0.0])
        scene.wall = (n, -rng.uniform(0.3, 1.0))  # seen from +n


@dataclass
class View:
    """One rendered view of an object: the view's arrays (as stored in a shard, less the
    object's index, type and split), the whole render, camera-from-world, the crop."""

    arrays: dict[str, np.ndarray]
    render: DepthRender
    T_cw: np.ndarray
    crop: Crop
    neighbours: list[Neighbour]
    toward: float  # the camera's azimuth seen from the object (labels.camera_azimuth)
    blocked: tuple[str, ...]  # afforded kinds a neighbour blocks (labels.blocked_kinds)

    @property
    def window(self) -> tuple[int, int, int, int]:
        """The frame pixels the crop covers (where the hand is rendered)."""
        return self.crop.frame_bounds()


def render_view(
    cfg: SynthConfig,
    obj: SynthObject,
    scene: Scene,
    k: int,
    az0: float,
    rng,
    backgrounds: Backgrounds | None = None,
    neighbours: list[Neighbour] = (),
) -> View | None:
    """View ``k`` of an object (``neighbours``: those ``add_neighbours`` put in the
    scene), or None when the object is hardly seen."""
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
        far = np.median(render.clean_mm[mask]) + MM_PER_M * rng.uniform(*sensor.far_cut_m)
        render.depth_mm[render.depth_mm > far] = 0.0
    obj_depth, _ = resample(render.depth_mm, crop)
    obj_mask, _ = resample(mask.astype(np.float32), crop, invalid=-1.0)
    object_mask = (obj_mask > 0.5).astype(np.uint8)
    if np.count_nonzero((obj_depth > 0) & (object_mask > 0)) < MIN_SEEN_PX:
        return None  # in view but not in depth: nearer than the sensor's range, or lost
    view = {
        "object_depth_mm": depth_to_disk(obj_depth),
        "object_mask": object_mask,
        "crop": crop.as_array(),
        "intrinsics": np.array([K.fx, K.fy, K.cx, K.cy, K.width, K.height], np.float64),
        "camera_pose": T_wc,
        "view_azimuth": np.float32(az),
        **view_positions(obj, T_cw, K, crop, az, object_mask, neighbours),
    }
    afforded = {GRASP_KINDS[i] for i in view["afforded_kind"] if i >= 0}
    blocked = tuple(k for k in obj.regions if k not in afforded)  # by a neighbour
    return View(view, render, T_cw, crop, list(neighbours), camera_azimuth(T_cw), blocked)


def _user_camera(target, camera: str, noise: bool, distance_m, elevation_deg, azimuth_deg):
    """(world-from-camera pose, sensor) of a whole frame's camera looking at ``target``
    from ``distance_m`` at the given elevation and azimuth (degrees)."""
    az, el = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    eye = target + distance_m * np.array(
        [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
    )
    sensor = SENSOR_PRESETS[camera] if noise else SensorConfig.noise_free()
    return look_at(eye, target), replace(sensor, far_cut_prob=0.0)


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
    target = np.array([0.0, 0.0, 0.5 * obj.height])
    T_wc, sensor = _user_camera(target, camera, noise, distance_m, elevation_deg, azimuth_deg)
    r = render_depth(
        Scene([obj.mesh], [SURFACE_OBJECT]), K, T_wc, (0, 0, K.width, K.height), sensor, rng
    )
    return depth_to_disk(r.depth_mm), K, T_wc, obj


def render_group(
    placements,
    seed: int = 0,
    camera: str = "kinect_v2",
    noise: bool = True,
    distance_m: float = 0.9,
    elevation_deg: float = 40.0,
    azimuth_deg: float = 30.0,
):
    """Several objects on the table in one frame, each where ``placements`` puts it:
    a list of (type name, (x, y) m, yaw rad). The camera looks at their middle.

    Returns (depth uint16 mm (H, W), intrinsics, world-from-camera pose, the objects,
    instances (H, W) uint8: i + 1 where object i is seen, 0 elsewhere). For tests and
    benchmarks of finding touching objects.
    """
    rng = np.random.default_rng([seed, 104729])
    objects = [make_object(name, rng) for name, _, _ in placements]
    poses = [placed(xy, yaw) for _, xy, yaw in placements]
    view = (camera, noise, distance_m, elevation_deg, azimuth_deg)
    return render_placed(objects, poses, rng, *view)


def placed(xy, yaw: float) -> np.ndarray:
    """World-from-object pose (4, 4) of an object standing at (x, y) turned by ``yaw``."""
    T = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1])
    T[:3, 3] = [xy[0], xy[1], 0.0]
    return T


def render_placed(
    objects,
    poses,
    rng: np.random.Generator,
    camera: str = "kinect_v2",
    noise: bool = True,
    distance_m: float = 0.9,
    elevation_deg: float = 40.0,
    azimuth_deg: float = 30.0,
    shown=None,
):
    """``render_group`` of objects already made, at world-from-object ``poses``; only the
    objects with indices in ``shown`` (default all) are on the table, the camera aimed
    as if all were (the same view of one object alone). Returns (depth uint16 mm,
    intrinsics, world-from-camera pose, the objects, instances: i + 1 where object i is
    seen)."""
    shown = range(len(objects)) if shown is None else shown
    xy = np.mean([T[:2, 3] for T in poses], axis=0)
    target = np.array([xy[0], xy[1], 0.5 * max(o.height for o in objects)])
    meshes = {i: objects[i].mesh.copy().apply_transform(poses[i]) for i in shown}
    view = (camera, noise, distance_m, elevation_deg, azimuth_deg)
    depth, K, T_wc, inst = render_meshes(meshes, target, rng, *view)
    return depth, K, T_wc, objects, inst


def render_meshes(
    meshes: dict[int, trimesh.Trimesh],
    target: np.ndarray,
    rng: np.random.Generator,
    camera: str = "kinect_v2",
    noise: bool = True,
    distance_m: float = 0.9,
    elevation_deg: float = 40.0,
    azimuth_deg: float = 30.0,
):
    """A whole frame of world-frame ``meshes`` on the table (instance index -> mesh,
    indices under 245), the camera aimed at ``target``. Returns (depth uint16 mm,
    intrinsics, world-from-camera pose, instances: i + 1 where mesh i is seen)."""
    K = PRESETS[camera]
    T_wc, sensor = _user_camera(target, camera, noise, distance_m, elevation_deg, azimuth_deg)
    first = 10  # surface labels 10, 11, ... name the instances
    scene = Scene(list(meshes.values()), [first + i for i in meshes])
    r = render_depth(scene, K, T_wc, (0, 0, K.width, K.height), sensor, rng)
    inst = np.where(r.label >= first, r.label - first + 1, 0).astype(np.uint8)
    inst[r.depth_mm <= 0] = 0
    return depth_to_disk(r.depth_mm), K, T_wc, inst


def clutter_table(rng: np.random.Generator, types=None):
    """A cluttered table (the clutter benchmark's, and the segmenter's training data):
    (objects, world-from-object poses, camera (distance, elevation, azimuth)). Each
    object after the first stands by a random one already placed, its body touching
    (``CLUTTER_GAP_M_TOUCH``) or ``CLUTTER_GAP_M`` from that one's and clear of every
    other's."""
    names = list(types or FIXED_TYPES)
    n = int(rng.integers(CLUTTER_OBJECTS[0], CLUTTER_OBJECTS[1] + 1))
    objects = [make_object(str(rng.choice(names)), rng) for _ in range(n)]
    xy = [np.zeros(2)]
    for obj in objects[1:]:
        for _ in range(50):
            j = int(rng.integers(len(xy)))
            gap = (
                CLUTTER_GAP_M_TOUCH
                if rng.random() < CLUTTER_TOUCH_SHARE
                else rng.uniform(*CLUTTER_GAP_M)
            )
            a = rng.uniform(0, 2 * np.pi)
            p = xy[j] + (objects[j].radius + obj.radius + gap) * np.array([np.cos(a), np.sin(a)])
            clear = all(
                np.linalg.norm(p - q) >= objects[k].radius + obj.radius + 0.001
                for k, q in enumerate(xy)
            )
            if clear:
                break
        xy.append(p)
    poses = [placed(p, rng.uniform(0, 2 * np.pi)) for p in xy]
    view = (rng.uniform(0.8, 1.3), rng.uniform(30.0, 60.0), rng.uniform(0.0, 360.0))
    return objects, poses, view
