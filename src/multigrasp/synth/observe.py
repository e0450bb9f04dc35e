"""Observations: each object's views, and per view the grasps that are closed onto it,
rendered and labelled (one grasp per observation, as in the paper)."""

from __future__ import annotations

from collections import Counter

import numpy as np

from multigrasp.camera import Intrinsics, resample
from multigrasp.conventions import HAND_BACKGROUND_MM, MM_PER_M, depth_to_disk, heatmap_to_disk
from multigrasp.hand import closure, kinematics
from multigrasp.heatmaps import gaussian
from multigrasp.physics import check_grasp
from multigrasp.synth.catalogue import TYPES, make_object
from multigrasp.synth.config import SynthConfig, object_split, object_type
from multigrasp.synth.grasp import synthesise
from multigrasp.synth.items import add_items
from multigrasp.synth.labels import to_crop
from multigrasp.synth.objects import GRASP_KINDS, SynthObject
from multigrasp.synth.render import render_hand
from multigrasp.synth.scene import (
    Backgrounds,
    View,
    add_neighbours,
    add_wall,
    make_scene,
    render_view,
    split_pool,
)


def object_of(cfg: SynthConfig, j: int) -> tuple[SynthObject, np.random.Generator, int]:
    """Object ``j`` of a dataset, exactly as synthesis made it: (object in the world
    frame, the random stream after it, split). Evaluation regenerates objects with it."""
    rng = np.random.default_rng([cfg.seed, j])
    split = object_split(cfg, j, rng)
    return make_object(object_type(cfg, j), rng), rng, split


# the ``physics`` sample array indexes this (synth --physics label|keep)
PHYSICS_OUTCOMES = ("holds", "penetrates_at_start", "knocked_over", "slips", "falls")


def make_object_samples(cfg: SynthConfig, j: int, backgrounds: Backgrounds | None = None):
    """All views and observations of object ``j``: (view arrays, sample arrays, stats)."""
    obj, rng, split = object_of(cfg, j)
    type_name = obj.type_name
    # draw order (clutter, first azimuth, wall) kept: the same seed gives the same bytes
    scene = make_scene(cfg, obj, rng)
    az0 = rng.uniform(0, 2 * np.pi)
    add_wall(scene, cfg, rng)
    neighbours = add_neighbours(cfg, obj, scene, split, rng)
    neighbours += add_items(cfg, obj, scene, split_pool(cfg, split), neighbours, rng)
    stats = {
        "rejections": Counter(),
        "views_skipped": 0,
        "physics": Counter(),
        "physics_first": Counter(),
    }
    views, samples = [], []
    for k in range(cfg.views):
        seen = render_view(cfg, obj, scene, k, az0, rng, backgrounds, neighbours)
        if seen is None:
            stats["views_skipped"] += 1
            continue
        view = seen.arrays
        view.update(object_index=np.int64(j), split=np.uint8(split))
        view["object_type"] = np.int16(list(TYPES).index(type_name))
        v = len(views)
        n_ok = 0
        for _ in range(cfg.grasps_per_view):
            s = observe(cfg, obj, seen, rng, stats)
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


def observe(cfg: SynthConfig, obj: SynthObject, view: View, rng, stats: dict) -> dict | None:
    """One observation of ``view``: a random afforded grasp, closed, rendered and
    labelled (sample arrays), or None after ``cfg.max_attempts`` rejected attempts;
    ``stats["rejections"]`` counts each attempt's outcome."""
    K, render, T_cw, crop = cfg.intrinsics, view.render, view.T_cw, view.crop
    kinds = [k for k in obj.affords if k not in view.blocked]
    if not kinds:
        return None
    checked = False
    for _ in range(cfg.max_attempts):
        kind = kinds[rng.integers(len(kinds))]
        g = synthesise(
            obj,
            kind,
            rng,
            force_closure=cfg.force_closure,
            toward=view.toward,
            placements=cfg.placements,
        )
        if not g.ok:
            stats["rejections"][f"{kind}:{g.closure.failure}"] += 1
            continue
        if _touches(g.closure.pose, view.neighbours):
            stats["rejections"][f"{kind}:neighbour"] += 1
            continue
        ends, radii, _ = kinematics.capsules(g.closure.pose)
        ends_cam = ends @ T_cw[:3, :3].T + T_cw[:3, 3]
        hand_mm, _ = render_hand(ends_cam, radii, K, render.clean_mm, view.window)
        hand_c, frac = resample(hand_mm, crop, invalid=HAND_BACKGROUND_MM)
        if (frac >= 0.5).sum() == 0:
            stats["rejections"][f"{kind}:hidden"] += 1
            continue
        # the check last, as it costs the most: with label, one check per observation
        outcome = _physics(cfg, obj, g, stats, first=not checked)
        checked = True
        if cfg.physics == "keep" and outcome != "holds":
            stats["rejections"][f"{kind}:physics_{outcome}"] += 1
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
        extra = {} if outcome is None else {"physics": np.int8(PHYSICS_OUTCOMES.index(outcome))}
        return {
            **extra,
            "grasp_kind": np.int8(GRASP_KINDS.index(kind)),
            "grasp_uv": centre_uv[0].astype(np.float32),
            "grasp_xyz": centre_cam[0].astype(np.float32),
            "contact_centroid_xyz": contact_cam[0].astype(np.float32),
            "approach": (T_cw[:3, :3] @ g.approach).astype(np.float32),
            "wrist_pose": wrist.astype(np.float32),
            "hand_scale": np.float32(pose.scale),
            "joints": pose.joint_vector().astype(np.float32),
            "n_contacts": np.int16(len(g.closure.contact_links)),
            "visible": np.bool_(visible),
            "heatmap": heatmap_to_disk(gaussian(centre_uv[0], cfg.crop_px, cfg.heatmap_sigma_px)),
            "hand_depth_mm": depth_to_disk(hand_c),
            "hand_mask": (frac >= 0.5).astype(np.uint8),
        }
    return None


def _touches(pose, neighbours) -> bool:
    """Whether the closed hand reaches into any neighbour or loose item (it would push
    it away)."""
    if not neighbours:
        return False
    ends, radii, _ = kinematics.capsules(pose)
    return any(closure.clearance(n.sdf, ends, radii, table=False).min() < 0 for n in neighbours)


def _physics(cfg: SynthConfig, obj: SynthObject, g, stats: dict, first: bool) -> str | None:
    """The physics outcome of a closed grasp ("holds" or the failure), counted per kind
    and type, and apart for an observation's first checked grasp (with ``keep`` a failed
    grasp is drawn again, so the objects it fails on are checked more often than the
    others: the first checks are the generator's own share); None when the config does
    not ask for it."""
    if cfg.physics == "off":
        return None

    r = check_grasp(obj, g.closure.pose)
    outcome = r.failure or "holds"
    key = f"{g.kind}|{obj.type_name}|{outcome}"
    stats["physics"][key] += 1
    if first:
        stats["physics_first"][key] += 1
    return outcome


def _any_visible(points_cam: np.ndarray, K: Intrinsics, clean_mm: np.ndarray) -> bool:
    """Whether any contact point is seen by the camera (not behind a nearer surface)."""
    if not len(points_cam):
        return False
    u = np.rint(K.fx * points_cam[:, 0] / points_cam[:, 2] + K.cx).astype(int)
    v = np.rint(K.fy * points_cam[:, 1] / points_cam[:, 2] + K.cy).astype(int)
    ok = (u >= 0) & (u < K.width) & (v >= 0) & (v < K.height)
    z = points_cam[ok, 2] * MM_PER_M
    return bool(np.any(z <= clean_mm[v[ok], u[ok]] + 5.0))
