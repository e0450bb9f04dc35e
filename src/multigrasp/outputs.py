"""What recall writes for each frame: ``recall.json`` (numbers), ``recall.png`` (the
paper's Fig. 10 / 14), ``cloud.ply`` and ``cloud.png`` (object blue, hands yellow)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from multigrasp.errors import MultigraspError
from multigrasp.files import atomic_write_json
from multigrasp.recall import Recaller, RecallResult

OBJECT_RGBA = (40, 90, 255, 255)
HAND_RGBA = (255, 210, 0, 255)
DEPTH_SUFFIXES = (".png", ".npy", ".tif", ".tiff")


def depth_files(inputs: list[Path]) -> list[Path]:
    """The depth frames named by ``inputs``: files as given, and in each folder its depth
    files (sorted; colour images named ``*rgb*`` left out)."""
    frames: list[Path] = []
    for p in inputs:
        if p.is_dir():
            frames += sorted(
                x for x in p.iterdir() if x.suffix.lower() in DEPTH_SUFFIXES and "rgb" not in x.name
            )
        else:
            frames.append(p)
    if not frames:
        raise MultigraspError("no depth frames found in the inputs")
    return frames


def output_names(frames: list[Path]) -> list[str]:
    """One distinct folder name per frame: its stem, and where two frames share a stem
    (``a/frame.png`` and ``b/frame.png``, or ``x.png`` and ``x.npy``) the path below their
    common folder with the suffix, so no frame's results overwrite another's."""
    stems = [f.stem for f in frames]
    if len(set(stems)) == len(stems):
        return stems
    parts = [f.resolve().parts for f in frames]
    common = 0
    while all(len(p) > common + 1 and p[common] == parts[0][common] for p in parts):
        common += 1
    names = []
    for f, p in zip(frames, parts):
        if stems.count(f.stem) == 1:
            names.append(f.stem)
        else:
            names.append("__".join([*p[common:-1], f.stem + "_" + f.suffix.lstrip(".")]))
    if len(set(names)) < len(names):  # a name made above equals another frame's stem
        names = [f"{i:04d}_{n}" for i, n in enumerate(names)]
    return names


def write_recall(
    recaller: Recaller,
    result: RecallResult,
    frame: Path,
    depth_mm: np.ndarray,
    out: Path,
    figures: bool = True,
) -> Path:
    """Every file of one frame's recall into folder ``out`` (``figures=False``: the
    JSON alone)."""
    import trimesh

    from multigrasp.viz import point_cloud_views, recall_figure

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(
        out / "recall.json", {"frame": str(frame), "model": recaller.identity, **result.to_dict()}
    )
    if not figures:
        return out
    recall_figure(result, out / "recall.png", depth_mm)
    obj = recaller.object_points(result)
    hands = [m.hand_points_m for m in result.methods if m.graspable and m.hand_points_m is not None]
    if len(obj):
        pts = np.vstack([obj, *hands]) if hands else obj
        colours = np.vstack(
            [np.tile(OBJECT_RGBA, (len(obj), 1))] + [np.tile(HAND_RGBA, (len(h), 1)) for h in hands]
        )
        trimesh.PointCloud(pts, colors=colours).export(out / "cloud.ply")
        point_cloud_views(obj, hands, out / "cloud.png")
    return out
