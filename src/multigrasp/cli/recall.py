"""``multigrasp recall``: recall grasping methods on depth frames."""

from __future__ import annotations

import sys
from pathlib import Path

from multigrasp.cli.options import (
    COUNT,
    POSITIVE,
    model_options,
    threads_option,
)
from multigrasp.errors import MultigraspError


def add(sub, fmt) -> None:
    """The ``recall`` subcommand's flags (its defaults from the config dataclasses)."""
    from multigrasp.conventions import MAX_FRAME_PIXELS, RECALL_THREADS

    s = sub.add_parser(
        "recall", help="recall grasping methods on depth frames", formatter_class=fmt
    )
    s.add_argument("inputs", nargs="*", type=Path, help="depth frames or folders of them")
    s.add_argument("--samples", action="store_true", help="the sample frames shipped inside")
    s.add_argument("--intrinsics", type=Path, help="JSON with fx, fy, cx, cy [width, height]")
    model_options(s)
    s.add_argument(
        "--out",
        type=Path,
        default=Path("out/recall"),
        help="one folder per frame, and in it one per object (object_0 nearest the centre)",
    )
    s.add_argument("--all-channels", action="store_true", help="hand shape for every channel")
    s.add_argument(
        "--box",
        help="recall on the one object in this box, u0,v0,u1,v1 in frame pixels (default: "
        "every object standing on the support, each in FRAME/object_ID)",
    )
    s.add_argument(
        "--pixel", help="recall on the one object at this frame pixel u,v (default: every object)"
    )
    s.add_argument("--depth-scale", type=POSITIVE, help="PNG units per metre (default 1000)")
    s.add_argument(
        "--max-pixels", type=COUNT, default=MAX_FRAME_PIXELS, help="refuse frames larger than this"
    )
    threads_option(s, RECALL_THREADS, "the networks")
    s.add_argument(
        "--json-only", action="store_true", help="write recall.json alone (no figures, no PLY)"
    )
    s.set_defaults(func=run)


def run(args) -> int:
    import math
    import time

    from tqdm import tqdm

    from multigrasp.assets import SAMPLES
    from multigrasp.conventions import MS_PER_S
    from multigrasp.recall.outputs import depth_files, recall_files
    from multigrasp.recall.recaller import Recaller, set_threads

    threads = set_threads(args.threads)
    recaller = Recaller.load(
        args.model, backend=args.backend, threads=threads, segmenter=args.segmenter
    )
    recaller.max_pixels = args.max_pixels
    if args.samples:
        args.inputs = [*args.inputs, SAMPLES]
        args.intrinsics = args.intrinsics or SAMPLES / "intrinsics.json"
    if not args.inputs:
        raise MultigraspError("give depth frames or folders, or --samples for the shipped ones")
    frames = depth_files(args.inputs)
    box = pixel = None
    if args.box:
        box = tuple(args.box.split(","))
        if len(box) != 4:
            raise MultigraspError(f"--box {args.box!r}: give four numbers u0,v0,u1,v1")
    if args.pixel:
        try:
            pixel = tuple(float(x) for x in args.pixel.split(","))
        except ValueError:
            pixel = ()
        if len(pixel) != 2 or not all(math.isfinite(x) for x in pixel):
            raise MultigraspError(f"--pixel {args.pixel!r}: give two numbers u,v")
    if box is not None and pixel is not None:
        raise MultigraspError("give --box or --pixel, not both: each picks one object")
    failed = []
    t0 = time.perf_counter()
    bar = tqdm(total=len(frames), desc="recall", unit="frame", disable=len(frames) < 2)
    for path, folder, r in recall_files(
        recaller,
        frames,
        Path(args.out),
        args.intrinsics,
        args.depth_scale,
        args.max_pixels,
        box,
        args.all_channels,
        figures=not args.json_only,
        all_objects=box is None and pixel is None,
        object_pixel=pixel,
    ):
        bar.update(1)
        if isinstance(r, Exception):
            failed.append(path)
            msg = str(r) if str(path) in str(r) else f"{path}: {r}"
            tqdm.write(f"skipped: {msg}", file=sys.stderr)
            continue
        best = ", ".join(
            f"ch{m.channel} {m.certainty:.2f}{'*' if m.graspable else ''}" for m in r.methods
        )
        tqdm.write(f"{path.name}: {best}  ({MS_PER_S * r.timings['total']:.0f} ms) -> {folder}")
        for w in r.warnings:
            tqdm.write(f"warning: {path.name}: {w}", file=sys.stderr)
    bar.close()
    dt = time.perf_counter() - t0
    done = len(frames) - len(failed)
    print(f"{done} frame(s) in {dt:.2f} s ({done / dt:.1f} frames/s); * = graspable")
    if failed:
        print(
            f"{len(failed)} of {len(frames)} frame(s) failed: see the messages above",
            file=sys.stderr,
        )
        return 1
    return 0
