"""The ``multigrasp`` arguments: defaults taken from the config dataclasses, shown in
--help."""

from __future__ import annotations

import argparse
from pathlib import Path

from multigrasp import __version__
from multigrasp.cli.commands import (
    bench_cmd,
    eval_cmd,
    export_cmd,
    hand_cmd,
    recall_cmd,
    show_cmd,
    synth_cmd,
    train_cmd,
    train_segmenter_cmd,
)
from multigrasp.cli.options import COUNT, NON_NEGATIVE, POSITIVE, SHARE, WHOLE, Ranged


class _Help(argparse.ArgumentDefaultsHelpFormatter):
    """--help shows each option's default, where it has one worth showing."""

    def _get_help_string(self, action):
        text = action.help or ""
        if isinstance(action.type, Ranged):
            text += f" [{action.type.text}]"
        if action.default is None or action.default is False or action.default is argparse.SUPPRESS:
            return text
        return text + " (default: %(default)s)"


def _widths(text: str) -> tuple[int, ...]:
    """``--widths W1,W2,...`` of train-segmenter."""
    try:
        widths = tuple(int(w) for w in text.split(","))
    except ValueError:
        widths = ()
    if not widths or min(widths) < 1:
        raise argparse.ArgumentTypeError(
            f"{text!r}: give positive whole numbers, comma-separated, e.g. 8,16,32,64,64"
        )
    return widths


def _threads_option(s, default, what: str) -> None:
    s.add_argument(
        "--threads",
        type=COUNT,
        default=default,
        help=f"threads of {what} (1 holds up best when other programs keep a core busy: "
        "docs/recall.md)",
    )


def _model_options(s, backend: bool = True, segmenter: bool = True) -> None:
    s.add_argument("--model", type=Path, help="model directory (default: the shipped one)")
    if segmenter:
        s.add_argument(
            "--segmenter",
            default="auto",
            help="how touching objects are told apart: auto (the model directory's "
            "segmenter.safetensors, else the shipped model's), off (the geometric split) "
            "or a segmenter file (multigrasp train-segmenter)",
        )
    if backend:
        s.add_argument(
            "--backend",
            default="auto",
            choices=["auto", "onnx", "torch"],
            help="auto: ONNX Runtime where the model directory has ONNX files (the shipped "
            "one does; multigrasp export --onnx DIR), else PyTorch",
        )


def _synth(sub, fmt) -> None:
    """The ``synth`` subcommand's flags (its defaults from the config dataclasses)."""
    from multigrasp.synth.config import SENSOR_EFFECTS, SynthConfig
    from multigrasp.synth.grasp import PLACEMENTS

    syn = SynthConfig()
    s = sub.add_parser(
        "synth", help="generate a synthetic dataset of grasp observations", formatter_class=fmt
    )
    s.add_argument("--out", required=True, type=Path, help="dataset directory")
    s.add_argument(
        "--objects",
        type=COUNT,
        default=syn.objects,
        help=f"object instances ({syn.views} views each)",
    )
    s.add_argument("--seed", type=WHOLE, default=syn.seed, help="same seed, same bytes")
    s.add_argument("--workers", type=COUNT, default=1, help="worker processes")
    s.add_argument("--shard", type=WHOLE, default=0, help="this job's index in an array job")
    s.add_argument("--num-shards", type=COUNT, default=1, help="jobs in the array job")
    s.add_argument("--no-noise", action="store_true", help="noise-free depth (no sensor model)")
    s.add_argument(
        "--sensor-off",
        help="comma-separated sensor effects to switch off: " + ", ".join(SENSOR_EFFECTS),
    )
    s.add_argument("--camera", default=syn.camera, help="kinect_v2, kinect_v1 or realsense")
    s.add_argument(
        "--grasps-per-view", type=COUNT, default=syn.grasps_per_view, help="observations per image"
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
    s.add_argument(
        "--physics",
        default=syn.physics,
        choices=["off", "label", "keep"],
        help="check every grasp in MuJoCo (~0.1 s each): keep (the default) stores only "
        "the grasps that hold, label stores every grasp with its outcome, off checks none",
    )
    s.add_argument(
        "--force-closure",
        action="store_true",
        help="also refuse grasps whose contacts are not in force closure (contact "
        "placements: rim grasps placed off-centre); docs/synthesis.md gives what it changes",
    )
    s.add_argument(
        "--placements",
        default=syn.placements,
        choices=PLACEMENTS,
        help="per_type: every kind drawn from distributions searched on the physics "
        "protocol, on each object type where one was searched (synth/type_placements.json), "
        "else as searched_knobs; searched_knobs: side grasps placed and rim, handle, "
        "top-handle and knob grasps drawn from distributions searched on the physics "
        "protocol per kind, so that they hold; "
        "searched: the same but knobs as contact places them; holding: also rims placed "
        "by hand and top handles as contact places them; contact: the first generator's",
    )
    s.add_argument(
        "--neighbours",
        type=SHARE,
        default=syn.neighbours,
        help="probability that an object gets 1-2 other objects beside it, touching or a "
        "few cm away (their grasp places labelled look-alikes); 0 for none",
    )
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=synth_cmd)


def _train_segmenter(sub, fmt) -> None:
    """The ``train-segmenter`` subcommand's flags (its defaults from the config dataclasses)."""
    from multigrasp.models.segmenter import SegmenterConfig

    s = sub.add_parser(
        "train-segmenter",
        help="render cluttered tables and train the segmenter that tells touching objects apart",
        formatter_class=fmt,
    )
    s.add_argument(
        "--out",
        required=True,
        type=Path,
        help="run directory: OUT/tables (rendered, kept), OUT/segmenter.safetensors",
    )
    s.add_argument("--tables", type=COUNT, default=3200, help="rendered tables of 2-6 objects")
    s.add_argument(
        "--workers", type=COUNT, default=1, help="processes rendering the tables side by side"
    )
    s.add_argument("--steps", type=COUNT, default=6000, help="training steps")
    s.add_argument("--batch", type=COUNT, default=8, help="crops per step")
    s.add_argument("--lr", type=POSITIVE, default=2e-3, help="peak learning rate (cosine)")
    s.add_argument("--seed", type=WHOLE, default=0, help="training seed (tables: seed 1)")
    s.add_argument(
        "--widths",
        type=_widths,
        default=",".join(map(str, SegmenterConfig().widths)),
        help="the network's encoder widths, comma-separated, each stage half the size "
        "(ignored with --init, whose network keeps its own)",
    )
    s.add_argument(
        "--init",
        type=Path,
        help="start from this segmenter file's weights (fine-tuning) instead of random ones",
    )
    s.add_argument("--quiet", action="store_true", help="no progress bars")
    s.set_defaults(func=train_segmenter_cmd)


def _train(sub, fmt) -> None:
    """The ``train`` subcommand's flags (its defaults from the config dataclasses)."""
    from multigrasp.conventions import TRAIN_THREADS
    from multigrasp.models.registry import NETWORKS
    from multigrasp.training import TrainConfig

    trn = TrainConfig.defaults()
    names = list(NETWORKS)
    s = sub.add_parser("train", help=f"train the {', '.join(names)} networks", formatter_class=fmt)
    s.add_argument(
        "--data",
        required=True,
        type=Path,
        nargs="+",
        help="dataset directory; several are trained on as one (same types and crop)",
    )
    s.add_argument("--out", required=True, type=Path, help="run directory")
    s.add_argument(
        "--steps",
        type=COUNT,
        help="steps for each network (default "
        + "/".join(str(trn[f"{n}_steps"]) for n in names)
        + ")",
    )
    for n in names:
        s.add_argument(f"--{n}-steps", type=COUNT, help=f"steps for the {n} network")
    s.add_argument("--resume", action="store_true", help="continue from the last checkpoint")
    s.add_argument(
        "--init", type=Path, help="fine-tune: start every network from this model directory"
    )
    s.add_argument("--only", choices=names, help="train this network alone")
    s.add_argument("--seed", type=WHOLE, default=trn["seed"], help="same seed, same weights")
    s.add_argument("--device", default=trn["device"], choices=["auto", "cpu", "cuda"])
    s.add_argument("--batch-size", type=COUNT, default=trn["batch_size"], help="global batch")
    s.add_argument("--lr", type=POSITIVE, default=trn["lr"], help="AdamW peak learning rate")
    s.add_argument("--workers", type=WHOLE, default=trn["workers"], help="data-loading processes")
    s.add_argument(
        "--precision",
        choices=["fp32", "bf16"],
        default=trn["precision"],
        help="bf16: forward pass and losses under autocast (faster on CPUs with AVX-512 BF16 "
        "and on GPUs; docs/training.md)",
    )
    s.add_argument(
        "--checkpoint-every",
        type=COUNT,
        default=trn["checkpoint_every"],
        help="steps between saves",
    )
    s.add_argument(
        "--channels",
        type=COUNT,
        help=f"heatmap channels C (default {trn['position']['channels']})",
    )
    s.add_argument(
        "--widths",
        action="append",
        default=[],
        metavar="NAME=W1,W2,...",
        help="a network's layer widths (repeatable; default: "
        + "; ".join(f"{n}={','.join(map(str, trn[n]['widths']))}" for n in names)
        + ")",
    )
    s.add_argument(
        "--stride",
        action="append",
        default=[],
        metavar="NAME=N",
        help="a network sees the crop at 1/N of its size, N x N times fewer pixels a layer "
        "(repeatable; default: "
        + "; ".join(f"{n}={trn[n]['stride']}" for n in names if "stride" in trn[n])
        + ")",
    )
    s.add_argument(
        "--pose-convs",
        type=COUNT,
        metavar="N",
        help=f"3x3 convolutions per stage of the pose network (default {trn['pose']['convs']})",
    )
    s.add_argument(
        "--pose-frame",
        choices=("crop", "gravity"),
        help="the frame of the pose network's rotation and offset: the crop's, or the "
        f"table's up and the crop's ray made horizontal (default {trn['pose']['frame']})",
    )
    s.add_argument(
        "--pose-sees",
        choices=("heatmap", "place"),
        help="what the pose network sees of a method: phi's heatmap, or a Gaussian at its "
        f"peak (the true heatmap in training) (default {trn['pose']['sees']})",
    )
    s.add_argument(
        "--teacher-forcing", action="store_true", help="psi and pose see the true heatmap"
    )
    s.add_argument(
        "--relaxed-wta",
        type=NON_NEGATIVE,
        default=trn["relaxed_wta"],
        help="relaxed winner-take-all epsilon (0: Eq. 2's hard choice)",
    )
    s.add_argument("--w", type=NON_NEGATIVE, default=trn["w"], help="weight of Eq. 1's second term")
    s.add_argument(
        "--paper",
        action="store_true",
        help="the paper's setting: w = 1 after the warm-up, hard winner-take-all "
        "(overrides --w and --relaxed-wta; docs/training.md shows what it costs)",
    )
    s.add_argument(
        "--wta-warmup", type=WHOLE, default=trn["wta_warmup_steps"], help="steps with w = 0 first"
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
        "--certainty-tol-px",
        type=NON_NEGATIVE,
        default=trn["certainty_tol_px"],
        metavar="PX",
        help="Phi's label: a channel is graspable where its peak lies this close to an "
        "afforded place (crop pixels)",
    )
    s.add_argument(
        "--certainty-shift",
        type=WHOLE,
        default=trn["certainty_shift_px"],
        help="also train Phi on phi's channels moved by up to N pixels (0: off)",
    )
    s.add_argument(
        "--pose-points",
        type=NON_NEGATIVE,
        default=trn["pose_points"],
        metavar="W",
        help="weight of the pose loss on the hand's joint points (0: off)",
    )
    s.add_argument("--stop-after", type=COUNT, help="end this call after N steps (resumable)")
    _threads_option(s, TRAIN_THREADS, "the training process (data workers are extra processes)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=train_cmd)


def _recall(sub, fmt) -> None:
    """The ``recall`` subcommand's flags (its defaults from the config dataclasses)."""
    from multigrasp.conventions import MAX_FRAME_PIXELS, RECALL_THREADS

    s = sub.add_parser(
        "recall", help="recall grasping methods on depth frames", formatter_class=fmt
    )
    s.add_argument("inputs", nargs="*", type=Path, help="depth frames or folders of them")
    s.add_argument("--samples", action="store_true", help="the sample frames shipped inside")
    s.add_argument("--intrinsics", type=Path, help="JSON with fx, fy, cx, cy [width, height]")
    _model_options(s)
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
    _threads_option(s, RECALL_THREADS, "the networks")
    s.add_argument(
        "--json-only", action="store_true", help="write recall.json alone (no figures, no PLY)"
    )
    s.set_defaults(func=recall_cmd)


def _eval(sub, fmt) -> None:
    """The ``eval`` subcommand's flags (its defaults from the config dataclasses)."""
    from multigrasp.conventions import HIT_TOL_PX, RECALL_THREADS
    from multigrasp.evaluation.config import EvalConfig

    s = sub.add_parser(
        "eval", help="measure a model like the paper's Fig. 9, and more", formatter_class=fmt
    )
    s.add_argument("--data", type=Path, help="dataset directory (multigrasp synth)")
    s.add_argument("--scanned", type=Path, help="folder of scanned-mesh folders to render")
    s.add_argument("--views", type=COUNT, default=8, help="views per scanned mesh")
    s.add_argument(
        "--clutter",
        type=COUNT,
        metavar="SCENES",
        help="also recall on this many synthetic tables of 2-6 objects (clutter.json)",
    )
    s.add_argument("--seed", type=WHOLE, default=0, help="the clutter scenes' seed")
    s.add_argument(
        "--real",
        type=Path,
        metavar="LABELS",
        help="real depth frames labelled by eye: a labels.json, or the folder holding it "
        "(eval_real.json, eval_real.md, one figure per frame)",
    )
    _model_options(s)
    s.add_argument("--out", type=Path, default=Path("out/eval"), help="results folder")
    s.add_argument(
        "--tol-px", type=POSITIVE, default=HIT_TOL_PX, help="hit tolerance for coverage (crop px)"
    )
    s.add_argument(
        "--certainty-tol-px",
        type=NON_NEGATIVE,
        metavar="PX",
        help="score the certainty against labels of this tolerance (crop px; default: the "
        "one the model was trained with)",
    )
    s.add_argument("--max-views", type=COUNT, help="object images per split (default all)")
    s.add_argument(
        "--closure-every",
        type=WHOLE,
        default=EvalConfig.closure_every,
        help="closure from recall on every n-th observation (0: off)",
    )
    s.add_argument(
        "--physics",
        action="store_true",
        help="also run the MuJoCo protocol on those (recalled and true configurations)",
    )
    s.add_argument(
        "--write-threshold", action="store_true", help="store the best-F threshold in the model"
    )
    _threads_option(s, RECALL_THREADS, "the networks")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=eval_cmd)


def _bench(sub, fmt) -> None:
    """The ``bench`` subcommand's flags (its defaults from the config dataclasses)."""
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
    s.add_argument("--frames", type=COUNT, default=100, help="timed recalls after warm-up")
    s.add_argument("--no-onnx", action="store_true", help="skip the ONNX Runtime backend")
    s.add_argument("--recall-only", action="store_true", help="skip training and synthesis")
    s.add_argument(
        "--no-peers", action="store_true", help="skip timing GG-CNN and GR-ConvNet beside it"
    )
    s.set_defaults(func=bench_cmd)


def _export(sub, fmt) -> None:
    """The ``export`` subcommand's flags (its defaults from the config dataclasses)."""
    s = sub.add_parser("export", help="write the networks as ONNX")
    s.add_argument(
        "--onnx",
        required=True,
        type=Path,
        help="output directory; a model directory without --model: that model, in place",
    )
    _model_options(s, backend=False, segmenter=False)
    s.set_defaults(func=export_cmd)


def _hand(sub, fmt) -> None:
    """The ``hand`` subcommand's flags (its defaults from the config dataclasses)."""
    s = sub.add_parser(
        "hand", help="write the kinematic hand as URDF and/or MuJoCo MJCF", formatter_class=fmt
    )
    s.add_argument("--urdf", type=Path, help="folder for multigrasp_hand.urdf")
    s.add_argument("--mjcf", type=Path, help="folder for multigrasp_hand.xml")
    s.add_argument(
        "--scale",
        type=POSITIVE,
        default=1.0,
        help="hand size (recall.json's hand_scale; 1 = 0.18 m)",
    )
    s.set_defaults(func=hand_cmd)


def _show(sub, fmt) -> None:
    """The ``show`` subcommand's flags (its defaults from the config dataclasses)."""
    s = sub.add_parser("show", help="preview figure and summary of a dataset", formatter_class=fmt)
    s.add_argument("data", type=Path, help="dataset directory")
    s.add_argument("--out", type=Path, help="PNG path (default DATA/preview.png)")
    s.add_argument("--rows", type=COUNT, default=6, help="object images in the figure")
    s.set_defaults(func=show_cmd)


HELP = {  # shown by multigrasp --help without building every subcommand
    "synth": "generate a synthetic dataset of grasp observations",
    "train-segmenter": "render cluttered tables and train the segmenter that tells touching "
    "objects apart",
    "train": "train the position, hand, certainty, pose networks",
    "recall": "recall grasping methods on depth frames",
    "eval": "measure a model like the paper's Fig. 9, and more",
    "bench": "recall latency, training and synthesis speed",
    "export": "write the networks as ONNX",
    "hand": "write the kinematic hand as URDF and/or MuJoCo MJCF",
    "show": "preview figure and summary of a dataset",
}


VERBS = {  # each subcommand's one-line help, and the function that adds its flags
    "synth": _synth,
    "train-segmenter": _train_segmenter,
    "train": _train,
    "recall": _recall,
    "eval": _eval,
    "bench": _bench,
    "export": _export,
    "hand": _hand,
    "show": _show,
}


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The ``multigrasp`` parser. With ``argv``, only the subcommand it names gets its
    flags (the others their one-line help): the flags' defaults import the networks,
    the generator and OpenCV, which ``multigrasp --help`` does not need."""
    p = argparse.ArgumentParser(
        prog="multigrasp",
        description="Recall several grasping methods (position, certainty, hand shape) "
        "from one depth image; make the data, train, measure.",
    )
    p.add_argument("--version", action="version", version=f"multigrasp {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = p.add_subparsers(dest="command", required=True)
    named = None if argv is None else next((a for a in argv if a in VERBS), "")
    for name, add in VERBS.items():
        if named is None or named == name:
            add(sub, _Help)
        else:
            sub.add_parser(name, help=HELP[name])
    return p
