"""What recall writes for each frame: ``recall.json`` (numbers), ``recall.png`` (the
paper's Fig. 10 / 14), ``cloud.ply`` (object blue, recalled hand points yellow) and the
3-D scene ``scene.glb`` + ``scene.png`` (``scene.py``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from multigrasp.camera import Intrinsics
from multigrasp.errors import MultigraspError
from multigrasp.files import atomic_write_json
from multigrasp.frames.depth import MAX_FRAME_PIXELS, load_depth
from multigrasp.recall.recaller import Recaller
from multigrasp.recall.results import RecallResult
from multigrasp.recall.scene import write_scene
from multigrasp.viz import recall_figure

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

    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(
        out / "recall.json", {"frame": str(frame), "model": recaller.identity, **result.to_dict()}
    )
    if not figures:
        return out
    recall_figure(result, out / "recall.png", depth_mm)
    obj = result.object_points()
    hands = [m.hand_points_m for m in result.methods if m.graspable and m.hand_points_m is not None]
    if len(obj):
        pts = np.vstack([obj, *hands]) if hands else obj
        colours = np.vstack(
            [np.tile(OBJECT_RGBA, (len(obj), 1))] + [np.tile(HAND_RGBA, (len(h), 1)) for h in hands]
        )
        trimesh.PointCloud(pts, colors=colours).export(out / "cloud.ply")
        write_scene(result, out)
    return out


def recall_files(
    recaller: Recaller,
    frames: list[Path],
    out: Path,
    intrinsics: Path | None = None,
    depth_scale: float | None = None,
    max_pixels: int = MAX_FRAME_PIXELS,
    object_box=None,
    all_channels: bool = False,
    figures: bool = True,
    all_objects: bool = False,
    object_pixel=None,
):
    """Recall on depth files, streamed without figures (``Recaller.stream``: the next
    file is read and cropped while the networks run), each frame's results written to
    its own folder of ``out`` (``output_names``). Yields (path, folder, result) per
    frame in order, or (path, None, the MultigraspError) for a frame that could not be
    used: the others go on. ``all_objects``: every object of each frame
    (``Recaller.recall_objects``), one (path, folder/object_ID, result) per object;
    else the object in ``object_box``, at ``object_pixel``, or nearest the centre."""

    def load(path):
        return _read_frame(path, intrinsics, depth_scale, max_pixels)

    if all_objects or figures or object_pixel is not None:
        # a frame's figures take about a second and hold the GIL: streamed, they would
        # slow the next frame's object finding several times over and its timings with it
        one = (object_box, object_pixel)
        yield from _one_at_a_time(
            recaller, frames, out, load, one, all_channels, figures, all_objects
        )
        return
    depths: list = []  # the frames read and not yet written, in order

    def read():  # on the stream's second thread
        for path in frames:
            try:
                depth, K = load(path)
            except MultigraspError as e:
                depths.append(None)
                yield e
                continue
            depths.append(depth)
            yield depth, K

    results = recaller.stream(
        read(), object_box=object_box, all_channels=all_channels, errors="yield"
    )
    for path, name, r in zip(frames, output_names(frames), results):
        depth = depths.pop(0)
        if isinstance(r, Exception):
            yield path, None, r
            continue
        try:
            yield path, write_recall(recaller, r, path, depth, out / name, figures), r
        except MultigraspError as e:
            yield path, None, e


def _read_frame(path: Path, intrinsics: Path | None, depth_scale, max_pixels: int):
    """A depth file in mm and its intrinsics (None without a file of them)."""
    depth = load_depth(path, scale=depth_scale, max_pixels=max_pixels)
    K = Intrinsics.load(intrinsics, depth.shape[1], depth.shape[0]) if intrinsics else None
    return depth, K


def _one_at_a_time(recaller, frames, out, load, one, all_channels, figures, all_objects):
    """``recall_files`` frame after frame, unstreamed (``load``: path -> depth mm,
    intrinsics; ``one``: the object's box and pixel; with ``all_objects``, one result
    per object, in ``folder/object_ID``)."""
    object_box, object_pixel = one
    for path, name in zip(frames, output_names(frames)):
        try:
            depth, K = load(path)
            if all_objects:
                found = [
                    (out / name / f"object_{r.object_id}", r)
                    for r in recaller.recall_objects(depth, K, all_channels)
                ]
            else:
                r = recaller.recall(depth, K, object_box, object_pixel, all_channels)
                found = [(out / name, r)]
            for folder, r in found:
                yield path, write_recall(recaller, r, path, depth, folder, figures), r
        except MultigraspError as e:
            yield path, None, e
