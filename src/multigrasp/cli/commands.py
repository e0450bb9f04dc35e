"""The subcommands: each turns parsed arguments into one call of the library and prints
what it returns."""

from __future__ import annotations

import sys
from pathlib import Path

from multigrasp.errors import MultigraspError


def synth_cmd(args) -> int:
    from multigrasp.synth.config import SynthConfig
    from multigrasp.synth.generate import generate
    from multigrasp.synth.summary import summary_text

    cfg = SynthConfig(
        objects=args.objects,
        seed=args.seed,
        noise=not args.no_noise,
        sensor_off=tuple(args.sensor_off.split(",")) if args.sensor_off else (),
        camera=args.camera,
        grasps_per_view=args.grasps_per_view,
        split=args.split,
        type_order=args.type_order,
        physics=args.physics,
        force_closure=args.force_closure,
        placements=args.placements,
        neighbours=args.neighbours,
        backgrounds=str(args.backgrounds) if args.backgrounds else None,
        **({"types": tuple(args.types.split(","))} if args.types else {}),
        **({"val_types": tuple(args.val_types.split(","))} if args.val_types else {}),
    )
    summary = generate(cfg, args.out, args.workers, args.shard, args.num_shards, not args.quiet)
    print(summary_text(summary))
    if not summary["complete"]:
        done = summary["shards"]
        print(f"{done['done']}/{done['total']} shards exist; summary.json is written when all do")
    return 0


def train_segmenter_cmd(args) -> int:
    import torch

    from multigrasp.models.segmenter import SegmenterConfig
    from multigrasp.training.segmenter import load_tables, render_tables, train_segmenter

    torch.set_num_threads(1)
    files = render_tables(
        args.out / "tables", args.tables, progress=not args.quiet, workers=args.workers
    )
    items = load_tables(files, progress=not args.quiet)
    path = train_segmenter(
        items,
        args.out,
        args.steps,
        args.batch,
        args.lr,
        args.seed,
        progress=not args.quiet,
        cfg=SegmenterConfig(widths=args.widths),
        init=args.init,
    )
    print(f"wrote {path}; recall with it: --segmenter {path}, or copy it into the model directory")
    return 0


def show_cmd(args) -> int:
    from multigrasp.data import format as fmt
    from multigrasp.synth.summary import summarise, summary_text
    from multigrasp.viz import dataset_preview

    info = fmt.read_dataset_json(args.data)
    shards = fmt.complete_shards(args.data, info["num_shards"])
    if not shards:
        raise MultigraspError(f"{args.data} has no shards yet; run multigrasp synth first")
    arrays, _ = fmt.read_shard(fmt.shard_path(args.data, shards[0]))
    out = Path(args.out) if args.out else Path(args.data) / "preview.png"
    dataset_preview(arrays, info, out, rows=args.rows)
    print(f"wrote {out}")
    print(summary_text(summarise(args.data)))
    return 0


def train_config(args):
    """The TrainConfig that ``multigrasp train`` arguments describe."""
    from multigrasp.models.registry import NETWORKS
    from multigrasp.training import TrainConfig
    from multigrasp.training.config import PAPER_RECIPE

    steps = {
        f"{n}_steps": getattr(args, f"{n}_steps") or args.steps
        for n in NETWORKS
        if getattr(args, f"{n}_steps") or args.steps
    }
    recipe = {"w": args.w, "relaxed_wta": args.relaxed_wta}
    if args.paper:
        recipe = dict(PAPER_RECIPE)
    return TrainConfig(
        data=str(args.data[0]) if len(args.data) == 1 else [str(p) for p in args.data],
        out=str(args.out),
        seed=args.seed,
        device=args.device,
        batch_size=args.batch_size,
        workers=args.workers,
        precision=args.precision,
        lr=args.lr,
        checkpoint_every=args.checkpoint_every,
        teacher_forcing=args.teacher_forcing,
        **recipe,
        wta_warmup_steps=args.wta_warmup,
        certainty_labels=args.certainty_labels,
        init=str(args.init) if args.init else None,
        certainty_extra=not args.no_certainty_extra,
        certainty_tol_px=args.certainty_tol_px,
        certainty_shift_px=args.certainty_shift,
        pose_points=args.pose_points,
        **steps,
        **network_configs(
            args.widths,
            args.channels,
            {"convs": args.pose_convs, "frame": args.pose_frame, "sees": args.pose_sees},
            args.stride,
        ),
    )


def network_configs(
    widths: list[str],
    channels: int | None,
    pose: dict | None = None,
    strides: list[str] = (),
) -> dict:
    """The network config dicts that ``--widths NAME=W1,W2,...``, ``--channels``,
    the pose network's options (``pose``: convs, frame, sees; None where not given) and
    ``--stride NAME=N`` change."""
    from multigrasp.models.registry import NETWORKS
    from multigrasp.training import TrainConfig

    out = {}
    for item in widths:
        name, _, values = item.partition("=")
        if name not in NETWORKS:
            raise MultigraspError(
                f"--widths {item!r}: unknown network {name!r}; known: {', '.join(NETWORKS)}"
            )
        try:
            w = [int(v) for v in values.split(",")]
        except ValueError:
            w = []
        if not w or min(w) < 1:
            raise MultigraspError(
                f"--widths {item!r}: give positive whole numbers, e.g. {name}=4,12,24,32"
            )
        out[name] = {**TrainConfig.defaults()[name], **out.get(name, {}), "widths": w}
    pose = {k: v for k, v in (pose or {}).items() if v is not None}
    if pose.get("convs", 1) < 1:
        raise MultigraspError(f"--pose-convs {pose['convs']}: give a whole number >= 1")
    if pose:
        out["pose"] = {**TrainConfig.defaults()["pose"], **out.get("pose", {}), **pose}
    takes = [n for n in NETWORKS if "stride" in TrainConfig.defaults()[n]]
    for item in strides:
        name, _, value = item.partition("=")
        if name not in takes:
            raise MultigraspError(
                f"--stride {item!r}: {name!r} takes no stride; these do: {', '.join(takes)}"
            )
        if value not in ("1", "2", "4"):
            raise MultigraspError(
                f"--stride {item!r}: give 1, 2 or 4 (the network halves the crop three "
                "times more at that size)"
            )
        out[name] = {**TrainConfig.defaults()[name], **out.get(name, {}), "stride": int(value)}
    if channels:
        out["position"] = {
            **TrainConfig.defaults()["position"],
            **out.get("position", {}),
            "channels": channels,
        }
    return out


def train_cmd(args) -> int:
    import torch

    from multigrasp.training import train
    from multigrasp.training.loop import summary_text

    torch.set_num_threads(args.threads)
    cfg = train_config(args)
    summary = train(
        cfg, only=args.only, resume=args.resume, progress=not args.quiet, stop_after=args.stop_after
    )
    print(summary_text(summary))
    return 0


def recall_cmd(args) -> int:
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


def eval_cmd(args) -> int:
    from multigrasp.errors import MultigraspError
    from multigrasp.evaluation.config import EvalConfig
    from multigrasp.evaluation.evaluate import chosen_threshold, evaluate
    from multigrasp.evaluation.report import (
        markdown_table,
        scanned_table,
        write_eval,
        write_scanned,
    )
    from multigrasp.models.io import set_threshold
    from multigrasp.recall.recaller import Recaller, set_threads

    if args.data is None and args.scanned is None and not args.clutter and args.real is None:
        raise MultigraspError(
            "give --data DATASET, --scanned FOLDER_OF_MESHES, --clutter SCENES and/or --real LABELS"
        )
    if args.write_threshold and args.model is None:
        raise MultigraspError(
            "--write-threshold changes the model it measures: give that model's directory "
            "with --model (the shipped model is never modified)"
        )
    threads = set_threads(args.threads)
    recaller = Recaller.load(
        args.model, backend=args.backend, threads=threads, segmenter=args.segmenter
    )
    out = Path(args.out)
    model = str(args.model) if args.model else "the shipped model"
    if args.scanned is not None:
        from multigrasp.evaluation.scanned import evaluate_scanned

        res, recs = evaluate_scanned(
            recaller, args.scanned, args.views, args.tol_px, not args.quiet
        )
        res["model"] = model
        write_scanned(res, recs, out)
        print(scanned_table(res))
        print(f"wrote {out / 'eval_scanned.json'}, {out / 'eval_scanned.md'} and a figure")
    if args.real is not None:
        from multigrasp.evaluation.real import evaluate_real
        from multigrasp.evaluation.report import real_table, write_real

        res, recs = evaluate_real(recaller, args.real, progress=not args.quiet)
        res["model"] = model
        write_real(res, recs, out)
        print(real_table(res))
        print(f"wrote {out / 'eval_real.json'}, {out / 'eval_real.md'} and {len(recs)} figures")
    if args.clutter:
        from multigrasp.evaluation.clutter import clutter_text, evaluate_clutter
        from multigrasp.files import atomic_write_json

        res = evaluate_clutter(recaller, args.clutter, args.seed, progress=not args.quiet)
        res["model"] = model
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_json(out / "clutter.json", res)
        print(clutter_text(res))
        print(f"wrote {out / 'clutter.json'}")
    if args.data is None:
        return 0
    cfg = EvalConfig(
        tol_px=args.tol_px,
        max_views=args.max_views,
        closure_every=args.closure_every,
        physics=args.physics,
        certainty_tol_px=args.certainty_tol_px,
    )
    results, figs = evaluate(recaller, args.data, cfg, progress=not args.quiet)
    results["model"] = model
    write_eval(results, figs, out)
    print(markdown_table(results, f"multigrasp eval of {results['model']}"))
    if args.write_threshold:
        t, split = chosen_threshold(results)
        path = set_threshold(args.model, t)
        print(f"certainty threshold {t:.2f} (best F on the {split} split) -> {path}")
    print(f"wrote {out / 'eval.json'}, {out / 'eval.md'} and figures")
    return 0


def bench_cmd(args) -> int:
    from multigrasp.evaluation import bench

    res = bench.run(
        args.model,
        threads=args.threads,
        iters=args.frames,
        onnx=not args.no_onnx,
        training=not args.recall_only,
        synthesis=not args.recall_only,
        log=print,
        peers=not args.no_peers,
        segmenter=args.segmenter,
    )
    print(bench.report(res))
    if args.out:
        print(f"wrote {bench.write(res, args.out)}")
    return 0


def export_cmd(args) -> int:
    from multigrasp.models.onnx import export_onnx

    model = args.model
    if model is None and (Path(args.onnx) / "model.safetensors").exists():
        model = args.onnx  # a model directory: its own networks, beside their weights
    print(f"wrote {export_onnx(model, args.onnx)}")
    return 0


def hand_cmd(args) -> int:
    from multigrasp.hand.description import write_hand_files

    if args.urdf is None and args.mjcf is None:
        raise MultigraspError("say where: --urdf DIR and/or --mjcf DIR")
    for path in write_hand_files(args.urdf, args.mjcf, args.scale):
        print(f"wrote {path}")
    return 0
