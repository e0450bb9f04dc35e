"""Depth rendering by ray casting (Embree through trimesh), with the depth-sensor model
of ``sensor`` applied to what the rays hit.

The scene is the object and clutter meshes (Embree), the table plane z = 0 and
an optional wall (analytic planes). The hand is rendered analytically from its
capsules, the same geometry its closure collided with. Depth is z-depth in mm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

from multigrasp.camera import Intrinsics, pixel_rays
from multigrasp.conventions import HAND_BACKGROUND_MM, MM_PER_M
from multigrasp.synth.sensor import SensorConfig

SURFACE_NONE, SURFACE_OBJECT, SURFACE_CLUTTER, SURFACE_TABLE, SURFACE_WALL = range(5)


@dataclass
class Scene:
    """What the camera sees: object and clutter meshes, the table, maybe a wall."""

    meshes: list[trimesh.Trimesh]
    labels: list[int]  # SURFACE_* per mesh
    wall: tuple[np.ndarray, float] | None = None  # plane (normal n, offset c): n . x = c
    _mesh: trimesh.Trimesh | None = field(default=None, repr=False)
    _face_label: np.ndarray | None = field(default=None, repr=False)
    _rays: RayMeshIntersector | None = field(default=None, repr=False)

    def _build(self):
        if self._rays is None:
            self._mesh = trimesh.util.concatenate(self.meshes)
            self._face_label = np.concatenate(
                [np.full(len(m.faces), lab, np.uint8) for m, lab in zip(self.meshes, self.labels)]
            )
            self._rays = RayMeshIntersector(self._mesh)
        return self._mesh, self._face_label, self._rays

    def cast(self, origin: np.ndarray, dirs: np.ndarray):
        """First hit of rays from one origin: distance t (inf = miss), normal, surface label."""
        mesh, face_label, rays = self._build()
        n = len(dirs)
        t = np.full(n, np.inf)
        normal = np.zeros((n, 3))
        label = np.zeros(n, np.uint8)
        tri = rays.intersects_first(np.broadcast_to(origin, dirs.shape), dirs)
        hit = tri >= 0
        if hit.any():
            fn = mesh.face_normals[tri[hit]]
            v0 = mesh.vertices[mesh.faces[tri[hit], 0]]
            t[hit] = ((v0 - origin) * fn).sum(1) / (dirs[hit] * fn).sum(1)
            normal[hit] = fn
            label[hit] = face_label[tri[hit]]
        planes = [(np.array([0.0, 0.0, 1.0]), 0.0, SURFACE_TABLE)]
        if self.wall is not None:
            planes.append((*self.wall, SURFACE_WALL))
        for pn, c, lab in planes:
            denom = dirs @ pn
            with np.errstate(divide="ignore", invalid="ignore"):
                tp = (c - origin @ pn) / denom
            closer = (denom < 0) & (tp > 0) & (tp < t)
            t[closer] = tp[closer]
            normal[closer] = pn
            label[closer] = lab
        return t, normal, label

    def occluded(self, points: np.ndarray, towards: np.ndarray) -> np.ndarray:
        """Whether meshes block the segment from each point to ``towards``."""
        _, _, rays = self._build()
        d = towards - points
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return rays.intersects_any(points + 1e-4 * d, d)


@dataclass
class DepthRender:
    """A rendered frame: noisy depth (mm, 0 invalid), clean depth (mm, inf = none), labels."""

    depth_mm: np.ndarray  # (H, W) float32 with sensor model
    clean_mm: np.ndarray  # (H, W) float32 noise-free z-depth, inf where nothing
    label: np.ndarray  # (H, W) uint8 SURFACE_*


def render_depth(
    scene: Scene,
    K: Intrinsics,
    T_wc: np.ndarray,
    window: tuple[int, int, int, int],
    sensor: SensorConfig,
    rng: np.random.Generator,
) -> DepthRender:
    """Ray cast the pixels of ``window`` (u_lo, v_lo, u_hi, v_hi) of a K.width x K.height frame."""
    u_lo, v_lo = max(window[0], 0), max(window[1], 0)
    u_hi, v_hi = min(window[2], K.width), min(window[3], K.height)
    depth = np.zeros((K.height, K.width), np.float32)
    clean = np.full((K.height, K.width), np.inf, np.float32)
    label = np.zeros((K.height, K.width), np.uint8)
    if u_hi <= u_lo or v_hi <= v_lo:
        return DepthRender(depth, clean, label)
    vv, uu = np.mgrid[v_lo:v_hi, u_lo:u_hi].astype(np.float64)
    R, o = T_wc[:3, :3], T_wc[:3, 3]
    d_cam = pixel_rays(K, uu.ravel(), vv.ravel())
    t, normal, lab = scene.cast(o, d_cam @ R.T)
    z_clean = t * d_cam[:, 2]
    shape = uu.shape
    clean[v_lo:v_hi, u_lo:u_hi] = (z_clean * MM_PER_M).reshape(shape)
    label[v_lo:v_hi, u_lo:u_hi] = np.where(np.isfinite(t), lab, SURFACE_NONE).reshape(shape)

    if sensor.lateral_noise:  # jittered rays: the edges wander by sigma_L
        ju = uu.ravel() + rng.normal(0.0, sensor.lateral_sigma_px, uu.size)
        jv = vv.ravel() + rng.normal(0.0, sensor.lateral_sigma_px, vv.size)
        d_cam = pixel_rays(K, ju, jv)
        t, normal, lab = scene.cast(o, d_cam @ R.T)
    z = t * d_cam[:, 2]
    valid = np.isfinite(z) & (z > sensor.min_range_m) & (z < sensor.max_range_m)
    cos_th = np.abs((normal * (d_cam @ R.T)).sum(1))
    theta = np.arccos(np.clip(cos_th, 0.0, 1.0))
    if sensor.axial_noise:
        zz = np.where(valid, z, 1.0)
        th = np.minimum(theta, np.deg2rad(85.0))
        sigma = (
            0.0012 + 0.0019 * (zz - 0.4) ** 2 + 0.0001 / np.sqrt(zz) * th**2 / (np.pi / 2 - th) ** 2
        )
        z = z + rng.normal(0.0, 1.0, z.shape) * sigma
    if sensor.quantisation and sensor.baseline_m > 0:
        fb = K.fx * sensor.baseline_m
        disp = np.round(fb / np.where(valid, z, 1.0) * sensor.subpixel) / sensor.subpixel
        z = np.where(valid & (disp > 0), fb / np.maximum(disp, 1e-9), z)
    if sensor.grazing:
        lo, hi = np.deg2rad(sensor.grazing_start_deg), np.deg2rad(sensor.grazing_max_deg)
        p_drop = np.clip((theta - lo) / (hi - lo), 0.0, 1.0)
        valid &= rng.random(z.shape) >= p_drop
    if sensor.shadows and sensor.baseline_m > 0 and valid.any():
        emitter = o + R[:, 0] * sensor.baseline_m
        pts = o + (d_cam @ R.T)[valid] * t[valid, None]
        idx = np.nonzero(valid)[0]
        valid[idx[scene.occluded(pts, emitter)]] = False
    z_img = np.where(valid, z * MM_PER_M, 0.0).reshape(shape).astype(np.float32)
    if sensor.edges:
        z_img = _drop_edges(z_img, sensor, rng)
    depth[v_lo:v_hi, u_lo:u_hi] = z_img
    return DepthRender(depth, clean, label)


def _drop_edges(z: np.ndarray, sensor: SensorConfig, rng: np.random.Generator) -> np.ndarray:
    """Invalidate pixels next to a depth jump larger than edge_jump_rel of their depth."""
    edge = np.zeros(z.shape, bool)
    for axis in (0, 1):
        dz = np.abs(np.diff(z, axis=axis))
        n = z.shape[axis]
        ref = np.minimum(np.take(z, range(n - 1), axis), np.take(z, range(1, n), axis))
        jump = (dz > sensor.edge_jump_rel * np.maximum(ref, 1.0)) & (ref > 0)
        sl_a = [slice(None)] * 2
        sl_b = [slice(None)] * 2
        sl_a[axis], sl_b[axis] = slice(0, -1), slice(1, None)
        edge[tuple(sl_a)] |= jump
        edge[tuple(sl_b)] |= jump
    drop = edge & (rng.random(z.shape) < sensor.edge_dropout)
    return np.where(drop, 0.0, z).astype(np.float32)


def ray_capsules(d: np.ndarray, ends: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """z-depth (inf = miss) of rays from the origin along d = (x/z, y/z, 1) against capsules.

    ``d`` (N, 3) camera-frame rays with unit z, so the ray parameter is the z-depth;
    ``ends`` (C, 2, 3), ``radii`` (C,) in the camera frame.
    """
    best = np.full(len(d), np.inf)
    dd = (d * d).sum(1)
    for (a, b), r in zip(ends, radii):
        for c in (a, b):  # end spheres: |t d - c|^2 = r^2
            bc = d @ c
            disc = bc * bc - dd * (c @ c - r * r)
            ok = disc >= 0
            t = (bc - np.sqrt(np.where(ok, disc, 0.0))) / dd
            best = np.where(ok & (t > 0), np.minimum(best, t), best)
        axis = b - a
        L = np.linalg.norm(axis)
        if L < 1e-9:
            continue
        e = axis / L
        m = d - (d @ e)[:, None] * e
        n = -a + (a @ e) * e
        qa = (m * m).sum(1)
        qb = 2 * (m @ n)
        qc = n @ n - r * r
        disc = qb * qb - 4 * qa * qc
        ok = (disc >= 0) & (qa > 1e-12)
        t = (-qb - np.sqrt(np.where(ok, disc, 0.0))) / (2 * np.where(qa > 1e-12, qa, 1.0))
        s = t * (d @ e) - a @ e
        ok &= (t > 0) & (s >= 0) & (s <= L)
        best = np.where(ok, np.minimum(best, t), best)
    return best


def render_hand(
    ends_cam: np.ndarray,
    radii: np.ndarray,
    K: Intrinsics,
    scene_clean_mm: np.ndarray,
    window: tuple[int, int, int, int],
) -> tuple[np.ndarray, np.ndarray]:
    """Hand capsules (camera frame, m) -> visible hand depth (mm, HAND_BACKGROUND_MM
    elsewhere) and mask, over ``window``; the hand hides behind nearer scene surfaces."""
    hand = np.full((K.height, K.width), HAND_BACKGROUND_MM, np.float32)
    mask = np.zeros((K.height, K.width), bool)
    z = ends_cam[..., 2]
    if (z <= radii[:, None]).any():
        raise ValueError("hand capsule behind or at the camera")
    uv = np.stack([K.fx * ends_cam[..., 0] / z + K.cx, K.fy * ends_cam[..., 1] / z + K.cy], -1)
    pad = (radii[:, None] * K.fx / (z - radii[:, None])).max(1)
    lo = np.floor(uv.min(1) - pad[:, None]).astype(int)
    hi = np.ceil(uv.max(1) + pad[:, None]).astype(int) + 1
    u0, v0 = max(lo[:, 0].min(), window[0], 0), max(lo[:, 1].min(), window[1], 0)
    u1 = min(hi[:, 0].max(), window[2], K.width)
    v1 = min(hi[:, 1].max(), window[3], K.height)
    if u1 <= u0 or v1 <= v0:
        return hand, mask
    vv, uu = np.mgrid[v0:v1, u0:u1].astype(np.float64)
    d = np.stack([(uu.ravel() - K.cx) / K.fx, (vv.ravel() - K.cy) / K.fy, np.ones(uu.size)], 1)
    zh = ray_capsules(d, ends_cam, radii).reshape(uu.shape) * MM_PER_M
    vis = np.isfinite(zh) & (zh < scene_clean_mm[v0:v1, u0:u1])
    hand[v0:v1, u0:u1] = np.where(vis, zh, HAND_BACKGROUND_MM)
    mask[v0:v1, u0:u1] = vis
    return hand, mask
