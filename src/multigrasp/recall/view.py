"""``multigrasp view``: a recall's output folder as a 3-D scene in the browser (viser,
whose viewer ships inside its wheel, so the page needs no internet). Every object's
points, the table's and each graspable method's posed hand, read from the
``scene.glb`` and ``recall.json`` that recall wrote; one toggle per method, named by
its channel and certainty."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh

from multigrasp.errors import MultigraspError
from multigrasp.recall.scene import OBJECT_RGBA, TABLE_RGBA, hand_node

POINT_SIZE_M = {"points": 0.004, "table": 0.002}  # the object's larger than the table's
EYE_M = (0.2, 0.18, 0.3)  # where the view opens, from the first frame's object (y up)


@dataclass
class ObjectView:
    """One recalled object: its name (the folder below the output folder), its points,
    the table's, and its hands as (label, mesh, rgb)."""

    name: str
    points: np.ndarray
    table: np.ndarray
    hands: list[tuple[str, trimesh.Trimesh, tuple[int, int, int]]]


def _labels(recall_json: Path) -> dict[str, str]:
    """Each hand's label in scene.glb -> the label a toggle shows."""
    if not recall_json.is_file():
        return {}
    methods = json.loads(recall_json.read_text()).get("methods", [])
    out = {}
    for m in methods:
        key = hand_node(m["channel"], m["certainty"])
        folded = [c for c in m.get("channels", []) if c != m["channel"]]
        also = f", also channel {', '.join(map(str, folded))}" if folded else ""
        if (m.get("configuration") or {}).get("clear") is False:
            also += ", not clear of what the camera sees"  # back-off could not clear it
        out[key] = f"channel {m['channel']}: certainty {m['certainty']:.2f}{also}"
    return out


def load_views(out_dir: Path) -> dict[str, list[ObjectView]]:
    """Every ``scene.glb`` under ``out_dir`` (one per recalled object), by frame: the
    folder that holds an object's folder names its frame."""
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise MultigraspError(f"{out_dir} is not a folder: give the --out folder of recall")
    glbs = sorted(out_dir.rglob("scene.glb"))
    if not glbs:
        raise MultigraspError(
            f"no scene.glb under {out_dir}: run `multigrasp recall FRAME --out {out_dir}` first"
        )
    frames: dict[str, list[ObjectView]] = {}
    for glb in glbs:
        frame = glb.parent.parent  # out_dir itself, or out_dir's parent, is the one frame
        name = (
            out_dir.name if frame in (out_dir, out_dir.parent) else str(frame.relative_to(out_dir))
        )
        frames.setdefault(name, []).append(_object_view(glb))
    return frames


def _object_view(glb: Path) -> ObjectView:
    try:
        scene = trimesh.load(glb, force="scene")
    except Exception as e:
        raise MultigraspError(f"{glb} is not a readable glTF file ({e}): recall again") from e
    labels = _labels(glb.parent / "recall.json")
    pts = {"object": np.zeros((0, 3)), "table": np.zeros((0, 3))}
    hands = []
    for node in scene.graph.nodes_geometry:
        T, geom = scene.graph[node]
        g = scene.geometry[geom].copy()
        g.apply_transform(T)
        if isinstance(g, trimesh.PointCloud):
            pts[node if node in pts else "object"] = np.asarray(g.vertices)
        else:
            rgb = tuple(int(c) for c in g.visual.face_colors[0][:3])
            hands.append((labels.get(node, node), g, rgb))
    order = list(labels.values())  # recall.json's order: the most certain first
    hands.sort(key=lambda h: order.index(h[0]) if h[0] in order else len(order))
    return ObjectView(glb.parent.name, pts["object"], pts["table"], hands)


def serve(out_dir: Path, host: str = "127.0.0.1", port: int = 8080):
    """A viser server showing ``out_dir``'s scenes, one frame at a time (returned; it
    serves until stopped)."""
    import viser

    frames = load_views(out_dir)
    server = viser.ViserServer(host=host, port=port, label="multigrasp", verbose=False)
    server.scene.set_up_direction("+y")  # scene.glb is y-up (camera y down turned over)
    names = list(frames)
    pick = server.gui.add_dropdown("frame", tuple(names), initial_value=names[0])
    shown = {}
    for j, (name, views) in enumerate(frames.items()):
        root = server.scene.add_frame(f"/frame_{j}", show_axes=False, visible=j == 0)
        folder = server.gui.add_folder(name, visible=j == 0)
        shown[name] = (root, folder)
        with folder:
            for i, v in enumerate(views):
                _add_object(server, f"/frame_{j}/object_{i}", v)
    first = np.concatenate([v.points for v in frames[names[0]]] or [np.zeros((1, 3))])
    centre = first.mean(0) if len(first) else np.zeros(3)
    server.initial_camera.look_at = centre
    server.initial_camera.position = centre + np.array(EYE_M)

    @pick.on_update
    def _(_event) -> None:
        for name, (root, folder) in shown.items():
            root.visible = folder.visible = name == pick.value

    return server


def _add_object(server, node: str, v: ObjectView) -> None:
    """An object's points, the table's and its hands, with a toggle per hand."""
    for part, pts, rgba in (("points", v.points, OBJECT_RGBA), ("table", v.table, TABLE_RGBA)):
        if len(pts):
            server.scene.add_point_cloud(
                f"{node}/{part}", pts, rgba[:3], point_size=POINT_SIZE_M[part]
            )
    server.gui.add_markdown(f"**{v.name}**" + ("" if v.hands else ": no graspable method"))
    for k, (label, mesh, rgb) in enumerate(v.hands):
        handle = server.scene.add_mesh_simple(
            f"{node}/hand_{k}", mesh.vertices, mesh.faces, color=rgb
        )
        box = server.gui.add_checkbox(label, True)
        box.on_update(lambda _, h=handle, b=box: setattr(h, "visible", b.value))
