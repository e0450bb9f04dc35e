"""The ``multigrasp`` command line: each subcommand parses arguments and calls the library."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from multigrasp import __version__
from multigrasp.errors import MultigraspError


def _synth(args) -> int:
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


def _show(args) -> int:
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
        data=str(args.data),
        out=str(args.out),
        seed=args.seed,
        device=args.device,
        batch_size=args.batch_size,
        workers=args.workers,
        lr=args.lr,
        checkpoint_every=args.checkpoint_every,
        teacher_forcing=args.teacher_forcing,
        **recipe,
        wta_warmup_steps=args.wta_warmup,
        certainty_labels=args.certainty_labels,
        init=str(args.init) if args.init else None,
        certainty_extra=not args.no_certainty_extra,
        certainty_shift_px=args.certainty_shift,
        **steps,
        **(
            {"position": {**TrainConfig.defaults()["position"], "channels": args.channels}}
            if args.channels
            else {}
        ),
    )


def _train(args) -> int:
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


def _recall(args) -> int:
    import time

    from tqdm import tqdm

    from multigrasp.assets import SAMPLES
    from multigrasp.camera import Intrinsics
    from multigrasp.conventions import MS_PER_S
    from multigrasp.errors import MultigraspError
    from multigrasp.frames import load_depth
    from multigrasp.outputs import depth_files, output_names, write_recall
    from multigrasp.recall import Recaller, set_threads

    threads = set_threads(args.threads)
    recaller = Recaller.load(args.model, backend=args.backend, threads=threads)
    recaller.max_pixels = args.max_pixels
    if args.samples:
        args.inputs = [*args.inputs, SAMPLES]
        args.intrinsics = args.intrinsics or SAMPLES / "intrinsics.json"
    if not args.inputs:
        raise MultigraspError("give depth frames or folders, or --samples for the shipped ones")
    frames = depth_files(args.inputs)
    box = None
    if args.box:
        box = tuple(args.box.split(","))
        if len(box) != 4:
            raise MultigraspError(f"--box {args.box!r}: give four numbers u0,v0,u1,v1")
    out = Path(args.out)
    failed = []
    depths: list = []  # the frames read and not yet written, in order

    def read():  # on the stream's second thread: reading overlaps the networks
        for path in frames:
            try:
                depth = load_depth(path, scale=args.depth_scale, max_pixels=args.max_pixels)
                K = None
                if args.intrinsics:
                    K = Intrinsics.load(args.intrinsics, depth.shape[1], depth.shape[0])
            except MultigraspError as e:
                depths.append(None)
                yield e
                continue
            depths.append(depth)
            yield depth, K

    t0 = time.perf_counter()
    bar = tqdm(total=len(frames), desc="recall", unit="frame", disable=len(frames) < 2)
    results = recaller.stream(
        read(), object_box=box, all_channels=args.all_channels, errors="yield"
    )
    for path, name, r in zip(frames, output_names(frames), results):
        depth = depths.pop(0)
        bar.update(1)
        if not isinstance(r, Exception):
            try:
                d = write_recall(recaller, r, path, depth, out / name, figures=not args.json_only)
            except MultigraspError as e:
                r = e
        if isinstance(r, Exception):
            failed.append(path)
            msg = str(r) if str(path) in str(r) else f"{path}: {r}"
            tqdm.write(f"skipped: {msg}", file=sys.stderr)
            continue
        best = ", ".join(
            f"ch{m.channel} {m.certainty:.2f}{'*' if m.graspable else ''}" for m in r.methods
        )
        tqdm.write(f"{path.name}: {best}  ({MS_PER_S * r.timings['total']:.0f} ms) -> {d}")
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


def _eval(args) -> int:
    from multigrasp.assets import SHIPPED_MODEL
    from multigrasp.errors import MultigraspError
    from multigrasp.evaluation.evaluate import EvalConfig, chosen_threshold, evaluate
    from multigrasp.evaluation.report import (
        markdown_table,
        scanned_table,
        write_eval,
        write_scanned,
    )
    from multigrasp.models.io import set_threshold
    from multigrasp.recall import Recaller, set_threads

    if args.data is None and args.scanned is None:
        raise MultigraspError("give --data DATASET and/or --scanned FOLDER_OF_MESHES")
    if args.write_threshold and args.model is None:
        raise MultigraspError(
            "--write-threshold changes the model it measures: give that model's directory "
            "with --model (the shipped model is never modified)"
        )
    threads = set_threads(args.threads)
    recaller = Recaller.load(args.model, backend=args.backend, threads=threads)
    out = Path(args.out)
    model = str(args.model or SHIPPED_MODEL)
    if args.scanned is not None:
        from multigrasp.evaluation.scanned import evaluate_scanned

        res, recs = evaluate_scanned(
            recaller, args.scanned, args.views, args.tol_px, not args.quiet
        )
        res["model"] = model
        write_scanned(res, recs, out)
        print(scanned_table(res))
    if args.data is None:
        print(f"wrote {out / 'eval_scanned.json'}, {out / 'eval_scanned.md'} and a figure")
        return 0
    cfg = EvalConfig(tol_px=args.tol_px, max_views=args.max_views)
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


def _bench(args) -> int:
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
    )
    print(bench.report(res))
    if args.out:
        print(f"wrote {bench.write(res, args.out)}")
    return 0


def _export(args) -> int:
    from multigrasp.export import export_onnx

    print(f"wrote {export_onnx(args.model, args.onnx)}")
    return 0


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """--help shows each option's default, where it has one worth showing."""

    def _get_help_string(self, action):
        if action.default is None or action.default is False or action.default is argparse.SUPPRESS:
            return action.help
        return super()._get_help_string(action)


def _threads_option(s, default, what: str) -> None:
    s.add_argument(
        "--threads",
        type=int,
        default=default,
        help=f"threads of {what} (1 holds up best when other programs keep a core busy: "
        "docs/recall.md)",
    )


def _model_options(s, backend: bool = True) -> None:
    s.add_argument("--model", type=Path, help="model directory (default: the shipped one)")
    if backend:
        s.add_argument(
            "--backend",
            default="auto",
            choices=["auto", "onnx", "torch"],
            help="auto: ONNX Runtime where the model directory has ONNX files (the shipped "
            "one does; multigrasp export --onnx DIR), else PyTorch",
        )


def build_parser() -> argparse.ArgumentParser:
    from multigrasp.conventions import HIT_TOL_PX
    from multigrasp.frames import MAX_FRAME_PIXELS
    from multigrasp.models.registry import NETWORKS
    from multigrasp.recall import RECALL_THREADS
    from multigrasp.synth.config import SENSOR_EFFECTS, SynthConfig
    from multigrasp.training import TrainConfig
    from multigrasp.training.loop import TRAIN_THREADS

    syn, trn = SynthConfig(), TrainConfig.defaults()
    fmt = _Help
    p = argparse.ArgumentParser(
        prog="multigrasp",
        description="Recall several grasping methods (position, certainty, hand shape) "
        "from one depth image; make the data, train, measure.",
    )
    p.add_argument("--version", action="version", version=f"multigrasp {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser(
        "synth", help="generate a synthetic dataset of grasp observations", formatter_class=fmt
    )
    s.add_argument("--out", required=True, type=Path, help="dataset directory")
    s.add_argument(
        "--objects",
        type=int,
        default=syn.objects,
        help=f"object instances ({syn.views} views each)",
    )
    s.add_argument("--seed", type=int, default=syn.seed, help="same seed, same bytes")
    s.add_argument("--workers", type=int, default=1, help="worker processes")
    s.add_argument("--shard", type=int, default=0, help="this job's index in an array job")
    s.add_argument("--num-shards", type=int, default=1, help="jobs in the array job")
    s.add_argument("--no-noise", action="store_true", help="noise-free depth (no sensor model)")
    s.add_argument(
        "--sensor-off",
        help="comma-separated sensor effects to switch off: " + ", ".join(SENSOR_EFFECTS),
    )
    s.add_argument("--camera", default=syn.camera, help="kinect_v2, kinect_v1 or realsense")
    s.add_argument(
        "--grasps-per-view", type=int, default=syn.grasps_per_view, help="observations per image"
    )
    s.add_argument(
        "--split",
        default=syn.split,
        choices=["type", "instance"],
        help="held-out types or instances",
    )
    s.add_argument("--types", help="comma-separated object types to make (default: all)")
    s.add_argument(
        "--type-order",
        default=syn.type_order,
        choices=["families", "catalogue"],
        help="families: objects take the families in turn; catalogue: the types as listed",
    )
    s.add_argument("--val-types", help="comma-separated validation types (split=type)")
    s.add_argument("--backgrounds", type=Path, help="folder of real 16-bit depth PNGs (mm)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_synth)

    names = list(NETWORKS)
    s = sub.add_parser("train", help=f"train the {', '.join(names)} networks", formatter_class=fmt)
    s.add_argument("--data", required=True, type=Path, help="dataset directory")
    s.add_argument("--out", required=True, type=Path, help="run directory")
    s.add_argument(
        "--steps",
        type=int,
        help="steps for each network (default "
        + "/".join(str(trn[f"{n}_steps"]) for n in names)
        + ")",
    )
    for n in names:
        s.add_argument(f"--{n}-steps", type=int, help=f"steps for the {n} network")
    s.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    s.add_argument(
        "--init", type=Path, help="fine-tune: start every network from this model directory"
    )
    s.add_argument("--only", choices=names, help="train this network alone")
    s.add_argument("--seed", type=int, default=trn["seed"], help="same seed, same weights")
    s.add_argument("--device", default=trn["device"], choices=["auto", "cpu", "cuda"])
    s.add_argument("--batch-size", type=int, default=trn["batch_size"], help="global batch")
    s.add_argument("--lr", type=float, default=trn["lr"], help="AdamW peak learning rate")
    s.add_argument("--workers", type=int, default=trn["workers"], help="data-loading processes")
    s.add_argument(
        "--checkpoint-every", type=int, default=trn["checkpoint_every"], help="steps between saves"
    )
    s.add_argument(
        "--channels",
        type=int,
        help=f"heatmap channels C (default {trn['position']['channels']})",
    )
    s.add_argument("--teacher-forcing", action="store_true", help="psi sees the true heatmap")
    s.add_argument(
        "--relaxed-wta",
        type=float,
        default=trn["relaxed_wta"],
        help="relaxed winner-take-all epsilon (0: Eq. 2's hard choice)",
    )
    s.add_argument("--w", type=float, default=trn["w"], help="weight of Eq. 1's second term")
    s.add_argument(
        "--paper",
        action="store_true",
        help="the paper's setting: w = 1 after the warm-up, hard winner-take-all "
        "(overrides --w and --relaxed-wta; docs/training.md shows what it costs)",
    )
    s.add_argument(
        "--wta-warmup", type=int, default=trn["wta_warmup_steps"], help="steps with w = 0 first"
    )
    s.add_argument(
        "--certainty-labels",
        choices=["auto", "per_type"],
        default=trn["certainty_labels"],
        help="auto: a channel is graspable where its peak is near an afforded place; "
        "per_type: the paper's channels chosen per object family",
    )
    s.add_argument(
        "--no-certainty-extra",
        action="store_true",
        help="train Phi on phi's channels only, not also on true afforded / look-alike heatmaps",
    )
    s.add_argument(
        "--certainty-shift",
        type=int,
        default=trn["certainty_shift_px"],
        help="also train Phi on phi's channels moved by up to N pixels (0: off)",
    )
    s.add_argument("--stop-after", type=int, help="end this call after N steps (resumable)")
    _threads_option(s, TRAIN_THREADS, "the training process (data workers are extra processes)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_train)

    s = sub.add_parser(
        "recall", help="recall grasping methods on depth frames", formatter_class=fmt
    )
    s.add_argument("inputs", nargs="*", type=Path, help="depth frames or folders of them")
    s.add_argument("--samples", action="store_true", help="the sample frames shipped inside")
    s.add_argument("--intrinsics", type=Path, help="JSON with fx, fy, cx, cy [width, height]")
    _model_options(s)
    s.add_argument("--out", type=Path, default=Path("out/recall"), help="one folder per frame")
    s.add_argument("--all-channels", action="store_true", help="hand shape for every channel")
    s.add_argument("--box", help="object box u0,v0,u1,v1 in frame pixels")
    s.add_argument("--depth-scale", type=float, help="PNG units per metre (default 1000)")
    s.add_argument(
        "--max-pixels", type=int, default=MAX_FRAME_PIXELS, help="refuse frames larger than this"
    )
    _threads_option(s, RECALL_THREADS, "the networks")
    s.add_argument(
        "--json-only", action="store_true", help="write recall.json alone (no figures, no PLY)"
    )
    s.set_defaults(func=_recall)

    s = sub.add_parser(
        "eval", help="measure a model like the paper's Fig. 9, and more", formatter_class=fmt
    )
    s.add_argument("--data", type=Path, help="dataset directory (multigrasp synth)")
    s.add_argument("--scanned", type=Path, help="folder of scanned-mesh folders to render")
    s.add_argument("--views", type=int, default=8, help="views per scanned mesh")
    _model_options(s)
    s.add_argument("--out", type=Path, default=Path("out/eval"), help="results folder")
    s.add_argument(
        "--tol-px", type=float, default=HIT_TOL_PX, help="hit tolerance for coverage (crop px)"
    )
    s.add_argument("--max-views", type=int, help="object images per split (default all)")
    s.add_argument(
        "--write-threshold", action="store_true", help="store the best-F threshold in the model"
    )
    _threads_option(s, RECALL_THREADS, "the networks")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=_eval)

    s = sub.add_parser(
        "bench", help="recall latency, training and synthesis speed", formatter_class=fmt
    )
    s.add_argument("--out", type=Path, help="write the results as JSON here")
    _model_options(s, backend=False)
    s.add_argument(
        "--threads",
        type=lambda v: tuple(int(x) for x in v.split(",")),
        default=(1, 2),
        help="thread counts to time, comma-separated (default: 1,2)",
    )
    s.add_argument("--frames", type=int, default=100, help="timed recalls after warm-up")
    s.add_argument("--no-onnx", action="store_true", help="skip the ONNX Runtime backend")
    s.add_argument("--recall-only", action="store_true", help="skip training and synthesis")
    s.add_argument(
        "--no-peers", action="store_true", help="skip timing GG-CNN and GR-ConvNet beside it"
    )
    s.set_defaults(func=_bench)

    s = sub.add_parser("export", help="write the networks as ONNX")
    s.add_argument("--onnx", required=True, type=Path, help="output directory")
    _model_options(s, backend=False)
    s.set_defaults(func=_export)

    s = sub.add_parser("show", help="preview figure and summary of a dataset", formatter_class=fmt)
    s.add_argument("data", type=Path, help="dataset directory")
    s.add_argument("--out", type=Path, help="PNG path (default DATA/preview.png)")
    s.add_argument("--rows", type=int, default=6, help="object images in the figure")
    s.set_defaults(func=_show)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING)
    try:
        return args.func(args)
    except (ValueError, OSError) as e:
        print(f"multigrasp {args.command}: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
