"""``multigrasp train``: train the networks."""

from __future__ import annotations

from pathlib import Path

from multigrasp.cli.options import (
    COUNT,
    NON_NEGATIVE,
    POSITIVE,
    WHOLE,
    threads_option,
)
from multigrasp.errors import MultigraspError


def add(sub, fmt) -> None:
    """The ``train`` subcommand's flags (its defaults from the config dataclasses)."""
    from multigrasp.conventions import TRAIN_THREADS
    from multigrasp.models.configs import CONFIGS
    from multigrasp.training.config import TrainConfig

    trn = TrainConfig.defaults()
    names = list(CONFIGS)
    s = sub.add_parser("train", help=f"train the {', '.join(names)} networks", formatter_class=fmt)
    s.add_argument(
        "--data",
        required=True,
        type=Path,
        nargs="+",
        help="dataset directory; several are trained on as one (same types and crop)",
    )
    s.add_argument("--out", required=True, type=Path, help="run directory")
    _run_flags(s.add_argument_group("the run"), trn, names)
    _network_flags(s.add_argument_group("the networks"), trn, names)
    _loss_flags(s.add_argument_group("the losses (Eq. 1-4)"), trn)
    s.add_argument("--stop-after", type=COUNT, help="end this call after N steps (resumable)")
    threads_option(s, TRAIN_THREADS, "the training process (data workers are extra processes)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=run)


def _run_flags(s, trn: dict, names: list) -> None:
    """Steps, start, seed, device, batch, learning rate, precision, checkpoints."""
    from multigrasp.training.config import PRECISIONS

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
        choices=PRECISIONS,
        default=trn["precision"],
        help="bf16: forward pass and losses under autocast; auto: bf16 on a GPU that "
        "computes it and on a CPU with AVX-512 BF16 or AMX, else fp32 (docs/training.md)",
    )
    s.add_argument(
        "--checkpoint-every",
        type=COUNT,
        default=trn["checkpoint_every"],
        help="steps between saves",
    )


def _network_flags(s, trn: dict, names: list) -> None:
    """Each network's shape: channels, widths, strides, the pose network's options."""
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


def _loss_flags(s, trn: dict) -> None:
    """Eq. 1 and 2's terms, psi's depth term (Eq. 3), Phi's labels (Eq. 4) and the pose
    loss."""
    from multigrasp.losses import HAND_DEPTH_LOSSES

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
        help="the paper's setting: w = 1 after the warm-up, hard winner-take-all, Eq. 3's "
        "squared depth term (overrides --w, --relaxed-wta and --hand-depth-loss; "
        "docs/training.md shows what it costs)",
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
        "--hand-depth-loss",
        choices=HAND_DEPTH_LOSSES,
        default=trn["hand_depth_loss"],
        help="psi's depth term: l1, the absolute relative error (the median hand of a "
        "place); eq3, the paper's squared relative error (the mean hand)",
    )
    s.add_argument(
        "--pose-points",
        type=NON_NEGATIVE,
        default=trn["pose_points"],
        metavar="W",
        help="weight of the pose loss on the hand's joint points (0: off)",
    )


def train_config(args):
    """The TrainConfig that ``multigrasp train`` arguments describe."""
    from multigrasp.models.configs import CONFIGS
    from multigrasp.training.config import PAPER_RECIPE, TrainConfig

    steps = {
        f"{n}_steps": getattr(args, f"{n}_steps") or args.steps
        for n in CONFIGS
        if getattr(args, f"{n}_steps") or args.steps
    }
    recipe = {
        "w": args.w,
        "relaxed_wta": args.relaxed_wta,
        "hand_depth_loss": args.hand_depth_loss,
    }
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


def default_steps_note(args) -> str | None:
    """What the networks not given steps will do, when steps are given for some only
    (they train their default steps, unless ``--only`` names one)."""
    from multigrasp.models.configs import CONFIGS
    from multigrasp.training.config import TrainConfig

    if args.only or args.steps:
        return None
    given = [n for n in CONFIGS if getattr(args, f"{n}_steps")]
    rest = [n for n in CONFIGS if n not in given]
    if not given or not rest:
        return None
    d = TrainConfig.defaults()
    return (
        f"steps given for {', '.join(given)} only: "
        + ", ".join(f"{n} trains its default {d[f'{n}_steps']}" for n in rest)
        + " (--only NAME trains one network alone)"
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
    from multigrasp.models.configs import CONFIGS
    from multigrasp.training.config import TrainConfig

    out = {}
    for item in widths:
        name, _, values = item.partition("=")
        if name not in CONFIGS:
            raise MultigraspError(
                f"--widths {item!r}: unknown network {name!r}; known: {', '.join(CONFIGS)}"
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
    takes = [n for n in CONFIGS if "stride" in TrainConfig.defaults()[n]]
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


def run(args) -> int:
    import torch

    from multigrasp.training.log import summary_text
    from multigrasp.training.loop import train

    torch.set_num_threads(args.threads)
    cfg = train_config(args)
    note = default_steps_note(args)
    if note:
        print(note)
    summary = train(
        cfg, only=args.only, resume=args.resume, progress=not args.quiet, stop_after=args.stop_after
    )
    print(summary_text(summary))
    return 0
