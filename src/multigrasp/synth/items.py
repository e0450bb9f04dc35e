"""Loose items beside the object of a training view: what real tables and totes hold
besides standing vessels (a vessel lying on its side, a pen, knife or spoon lying flat,
a ball, a box or a bottle), touching the object or a few cm from it.

They carry no afforded place, so a position channel that peaks on one is a negative
for the certainty network, and the hand may not reach into one (``observe``). A lying
vessel is a ``Neighbour`` (its grasp places become look-alikes); the others are
``Item``s, unions of primitive solids with exact signed distances.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from multigrasp.camera import transform
from multigrasp.synth.catalogue import make_object
from multigrasp.synth.labels import Neighbour
from multigrasp.synth.objects import SynthObject
from multigrasp.synth.render import SURFACE_CLUTTER, Scene
from multigrasp.synth.shapes import box_sdf
from multigrasp.synth.tables import Footprint, slide

COUNT = (1, 3)  # items an object gets, when it gets any; both ends included
# what each item is, with its chance
KINDS = {"lying": 0.3, "flat": 0.3, "ball": 0.15, "box": 0.25}
TOUCH_SHARE = 0.4  # share of items placed touching the object
TOUCH_M = 0.002  # between touching footprints
GAP_M = (0.01, 0.08)  # between the footprints of the others and the object's


@dataclass
class Part:
    """A primitive solid: ``shape`` box (``size`` = half sides), capsule along x (half
    length, radius), cylinder along z (radius, half height) or ellipsoid (radii);
    ``T`` world-from-part (4, 4)."""

    shape: str
    size: np.ndarray
    T: np.ndarray

    def mesh(self) -> trimesh.Trimesh:
        s = self.size
        if self.shape == "box":
            m = trimesh.creation.box(2 * s)
        elif self.shape == "capsule":
            m = trimesh.creation.capsule(2 * s[0], s[1], count=[12, 12])
            m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
        elif self.shape == "cylinder":
            m = trimesh.creation.cylinder(s[0], 2 * s[1], sections=32)
        else:
            m = trimesh.creation.icosphere(2, 1.0)
            m.vertices *= s
        return m.apply_transform(self.T)

    def sdf(self, p_world: np.ndarray) -> np.ndarray:
        """Signed distance (m), negative inside (an ellipsoid's is a close bound)."""
        q, s = transform(np.linalg.inv(self.T), p_world), self.size
        if self.shape == "box":
            return box_sdf(q, 0.0, s)
        if self.shape == "capsule":
            axis = np.clip(q[:, 0], -s[0], s[0])
            return np.linalg.norm(q - np.c_[axis, 0 * axis, 0 * axis], axis=-1) - s[1]
        if self.shape == "cylinder":  # a box in (distance from the axis, height)
            return box_sdf(np.c_[np.hypot(q[:, 0], q[:, 1]), q[:, 2]], 0.0, s)
        k0 = np.linalg.norm(q / s, axis=-1)
        k1 = np.maximum(np.linalg.norm(q / s**2, axis=-1), 1e-12)
        return k0 * (k0 - 1.0) / k1


@dataclass
class Item:
    """A loose item in the world frame: its parts and their union's mesh."""

    parts: list[Part]
    mesh: trimesh.Trimesh

    def sdf(self, p_world: np.ndarray) -> np.ndarray:
        return np.min([p.sdf(p_world) for p in self.parts], axis=0)


def _pose(yaw: float = 0.0, at=(0.0, 0.0, 0.0), tilt: float = 0.0) -> np.ndarray:
    """Turned by ``tilt`` about x, then by ``yaw`` about z, then moved to ``at``."""
    T = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1])
    T = T @ trimesh.transformations.rotation_matrix(tilt, [1, 0, 0])
    T[:3, 3] = at
    return T


def _parts(kind: str, rng) -> list[Part]:
    """An item's parts in its own frame, the table at z = 0."""
    if kind == "ball":
        r = rng.uniform(0.02, 0.06)
        return [Part("ellipsoid", np.full(3, r), _pose(at=(0, 0, r)))]
    if kind == "box":
        if rng.random() < 0.6:  # a book or carton
            half = rng.uniform([0.02, 0.01, 0.015], [0.125, 0.1, 0.125])
            return [Part("box", half, _pose(at=(0, 0, half[2])))]
        r, half_h = rng.uniform(0.025, 0.05), rng.uniform(0.06, 0.14)
        if rng.random() < 0.5:  # a bottle standing or a flashlight lying
            return [Part("cylinder", np.array([r, half_h]), _pose(at=(0, 0, half_h)))]
        return [Part("cylinder", np.array([r, half_h]), _pose(at=(0, 0, r), tilt=np.pi / 2))]
    half_len = rng.uniform(0.05, 0.125)
    pick = rng.integers(3)
    if pick == 0:  # a pen or marker
        r = rng.uniform(0.005, 0.012)
        return [Part("capsule", np.array([half_len, r]), _pose(at=(0, 0, r)))]
    if pick == 1:  # a knife or scissors
        half = np.array([half_len, rng.uniform(0.0075, 0.03), rng.uniform(0.002, 0.01)])
        return [Part("box", half, _pose(at=(0, 0, half[2])))]
    r = rng.uniform(0.02, 0.04)  # a spoon: a handle and a shallow bowl at one end
    handle = np.array([half_len, rng.uniform(0.005, 0.01), 0.003])
    bowl = np.array([r, r, r * rng.uniform(0.3, 0.6)])
    return [
        Part("box", handle, _pose(at=(0, 0, handle[2]))),
        Part("ellipsoid", bowl, _pose(at=(half_len + 0.8 * r, 0, bowl[2]))),
    ]


def _lying(pool, rng) -> tuple[SynthObject, np.ndarray]:
    """A vessel of ``pool``'s types on its side: (object, world-from-object pose with
    its lowest point on the table and its footprint centred on 0)."""
    obj = make_object(str(pool[rng.integers(len(pool))]), rng)
    T = _pose(yaw=rng.uniform(0, 2 * np.pi), tilt=np.pi / 2) @ _pose(yaw=rng.uniform(0, 2 * np.pi))
    v = trimesh.transform_points(obj.mesh.vertices, T)
    lo, hi = v.min(axis=0), v.max(axis=0)
    T[:3, 3] -= [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]]
    return obj, T


def _moved(T: np.ndarray, xy) -> np.ndarray:
    out = T.copy()
    out[:2, 3] += xy
    return out


def add_items(cfg, obj: SynthObject, scene: Scene, pool, others, rng) -> list[Neighbour | Item]:
    """With probability ``cfg.items``, ``COUNT`` loose items of ``KINDS`` beside ``obj``
    (lying vessels of ``pool``'s types), each slid in toward the object until its
    footprint is ``TOUCH_M`` or ``GAP_M`` from the object's and clear of the footprints
    of ``others`` (neighbours) and of the items before it; added to the scene as
    clutter. None drawn when ``cfg.items`` is 0."""
    if not cfg.items or rng.random() >= cfg.items:
        return []
    kinds, p = list(KINDS), np.array(list(KINDS.values()))
    target = Footprint([obj.mesh])
    placed = [target] + [Footprint([n.mesh]) for n in others]
    out: list[Neighbour | Item] = []
    for _ in range(rng.integers(COUNT[0], COUNT[1] + 1)):
        kind = kinds[rng.choice(len(kinds), p=p / p.sum())]
        if kind == "lying":
            vessel, T = _lying(pool, rng)
            mesh = vessel.mesh.copy().apply_transform(T)
        else:
            yaw = _pose(yaw=rng.uniform(0, 2 * np.pi))
            parts = [Part(q.shape, q.size, yaw @ q.T) for q in _parts(kind, rng)]
            mesh = trimesh.util.concatenate([q.mesh() for q in parts])
        gap = TOUCH_M if rng.random() < TOUCH_SHARE else rng.uniform(*GAP_M)
        at = slide(Footprint([mesh]), placed, rng, gap, toward=target)
        if at is None:
            continue
        mesh.apply_translation([at[0], at[1], 0.0])
        if kind == "lying":
            item = Neighbour(vessel, _moved(T, at), mesh)
        else:
            item = Item([Part(q.shape, q.size, _moved(q.T, at)) for q in parts], mesh)
        placed.append(Footprint([item.mesh]))
        scene.meshes.append(item.mesh)
        scene.labels.append(SURFACE_CLUTTER)
        out.append(item)
    return out
