"""A frame's recall as a 3-D scene: ``scene.glb`` (glTF, via trimesh) with the object's
points, the table's in another colour, and each graspable method's articulated hand
(the synthesis hand's capsules at the recalled configuration) in its own colour, named
by its channel and certainty; ``scene.png`` draws the same from two viewpoints."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from multigrasp.hand.kinematics import capsules
from multigrasp.recall.results import GraspMethod, RecallResult
from multigrasp.viz import pyplot, save_figure

OBJECT_RGBA = (40, 110, 220, 255)
TABLE_RGBA = (150, 150, 150, 255)
METHOD_RGBA = ((230, 80, 40, 255), (40, 170, 70, 255), (200, 60, 200, 255), (240, 180, 0, 255))


def hand_node(channel: int, certainty: float) -> str:
    """A method's hand's node name in scene.glb (``view`` finds the hands by it)."""
    return f"channel {channel} (certainty {certainty:.2f})"


def method_colour(i: int) -> tuple[int, int, int, int]:
    return METHOD_RGBA[i % len(METHOD_RGBA)]


def hand_mesh(m: GraspMethod):
    """The method's hand as one triangle mesh (camera frame), or None without a
    configuration."""

    if m.configuration is None:
        return None
    ends, radii, _ = capsules(m.configuration.hand_pose())
    parts = []
    for (a, b), r in zip(ends, radii):
        d = b - a
        length = float(np.linalg.norm(d))
        cap = trimesh.creation.capsule(height=length, radius=float(r), count=[8, 8])
        T = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], d / max(length, 1e-9))
        T[:3, 3] = (a + b) / 2
        cap.apply_transform(T)
        parts.append(cap)
    return trimesh.util.concatenate(parts)


def _layers(result: RecallResult):
    """(object points, table points, [(method, hand mesh)]) in the camera frame."""
    allpts = result.object_points()
    obj = result.object_points(only_object=True)
    if result.object_mask is None or not len(obj):
        table = np.zeros((0, 3))
    else:  # the crop's points that are not the object's
        rows = {tuple(p) for p in np.round(obj, 6)}
        table = np.array([p for p in allpts if tuple(np.round(p, 6)) not in rows]).reshape(-1, 3)
    hands = [(m, hand_mesh(m)) for m in result.methods if m.graspable]
    return obj if len(obj) else allpts, table, [(m, h) for m, h in hands if h is not None]


def write_scene(result: RecallResult, out: Path) -> list[Path]:
    """``out/scene.glb`` and ``out/scene.png``; nothing when there are no intrinsics."""

    if result.intrinsics is None:
        return []
    obj, table, hands = _layers(result)
    scene = trimesh.Scene()
    # glTF is y-up: turn the camera frame (y down, z forward) so viewers show it upright
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    for name, pts, rgba in (("object", obj, OBJECT_RGBA), ("table", table, TABLE_RGBA)):
        if len(pts):
            cloud = trimesh.PointCloud(pts, colors=np.tile(rgba, (len(pts), 1)))
            scene.add_geometry(cloud, node_name=name, geom_name=name, transform=flip)
    for i, (m, mesh) in enumerate(hands):
        mesh.visual.face_colors = method_colour(i)
        name = hand_node(m.channel, m.certainty)
        scene.add_geometry(mesh, node_name=name, geom_name=name, transform=flip)
    glb = Path(out) / "scene.glb"
    glb.write_bytes(scene.export(file_type="glb"))
    return [glb, scene_figure(obj, table, hands, Path(out) / "scene.png")]


def shaded_hands(hands, axes: tuple[int, int], extent, size_px: int = 320) -> np.ndarray:
    """The hands' meshes ray cast orthographically along the axis that is not in
    ``axes`` (from its low side), shaded by a light at the eye: an RGBA image of
    (rows = ``axes[1]``, columns = ``axes[0]``) over ``extent`` (lo_i, hi_i, lo_j, hi_j)."""
    i, j = axes
    k = 3 - i - j
    lo_i, hi_i, lo_j, hi_j = extent
    w = size_px
    h = max(1, round(size_px * (hi_j - lo_j) / max(hi_i - lo_i, 1e-9)))
    img = np.zeros((h, w, 4))
    meshes = [mesh for _, mesh in hands]
    if not meshes:
        return img
    whole = trimesh.util.concatenate(meshes)
    owner = np.repeat(np.arange(len(meshes)), [len(m.faces) for m in meshes])
    u, v = np.meshgrid(np.linspace(lo_i, hi_i, w), np.linspace(lo_j, hi_j, h))
    origins = np.zeros((u.size, 3))
    origins[:, i], origins[:, j] = u.ravel(), v.ravel()
    origins[:, k] = whole.bounds[0, k] - 0.1
    d = np.zeros(3)
    d[k] = 1.0
    tri, ray = whole.ray.intersects_id(origins, np.tile(d, (len(origins), 1)), multiple_hits=False)[
        :2
    ]
    light = -d + np.eye(3)[j] * -0.4  # at the eye, a little above (rows grow downwards)
    light /= np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.abs(whole.face_normals[tri] @ light)
    rgb = np.array([method_colour(n)[:3] for n in range(len(meshes))]) / 255.0
    flat = img.reshape(-1, 4)
    flat[ray, :3] = rgb[owner[tri]] * shade[:, None]
    flat[ray, 3] = 1.0
    return img


def scene_figure(obj, table, hands, out: Path) -> Path:
    """The scene from the camera and from the side: the points, and each hand's mesh
    ray cast and shaded in its method's colour over them."""

    plt = pyplot()
    fig, axs = plt.subplots(1, 2, figsize=(9, 4.2))
    views = [("from the camera", 0, 1), ("from the side", 2, 1)]
    every = np.vstack([p for p in (table, obj, *(m.vertices for _, m in hands)) if len(p)])
    for ax, (title, i, j) in zip(axs, views):
        for pts, rgba, label in ((table, TABLE_RGBA, "table"), (obj, OBJECT_RGBA, "object")):
            if len(pts):
                ax.scatter(pts[:, i], pts[:, j], s=0.4, color=np.array(rgba) / 255, label=label)
        lo, hi = every.min(0) - 0.01, every.max(0) + 0.01
        extent = (lo[i], hi[i], lo[j], hi[j])
        ax.imshow(shaded_hands(hands, (i, j), extent), extent=extent, origin="lower", zorder=3)
        for k, (m, _) in enumerate(hands):  # legend entries for the hands
            colour = np.array(method_colour(k)) / 255
            ax.scatter([], [], s=20, color=colour, label=f"ch{m.channel} {m.certainty:.2f}")
        ax.set_xlim(lo[i], hi[i])
        ax.set_ylim(hi[j], lo[j])  # image rows: y grows downwards
        ax.set_title(title, fontsize=9)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
    axs[0].legend(fontsize=7, markerscale=2, loc="lower left")
    return save_figure(fig, out)
