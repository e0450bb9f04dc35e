"""``multigrasp train-segmenter``: render cluttered tables, train the segmenter."""

from __future__ import annotations

from pathlib import Path

from multigrasp.cli.options import (
    COUNT,
    POSITIVE,
    WHOLE,
    widths_type,
)


def add(sub, fmt) -> None:
    """The ``train-segmenter`` subcommand's flags (its defaults from the config dataclasses)."""
    from multigrasp.models.configs import SegmenterConfig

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
    s.add_argument(
        "--tables", type=COUNT, default=3200, help="rendered tables of 2-6 upright vessels"
    )
    s.add_argument(
        "--mixed-tables",
        type=WHOLE,
        default=0,
        help="rendered tables of 2-7 items besides: vessels upright, lying and stacked, "
        "flat utensils, boxes and bottles",
    )
    s.add_argument(
        "--workers", type=COUNT, default=1, help="processes rendering the tables side by side"
    )
    s.add_argument("--steps", type=COUNT, default=6000, help="training steps")
    s.add_argument("--batch", type=COUNT, default=8, help="crops per step")
    s.add_argument("--lr", type=POSITIVE, default=2e-3, help="peak learning rate (cosine)")
    s.add_argument("--seed", type=WHOLE, default=0, help="training seed (tables: seed 1)")
    s.add_argument(
        "--widths",
        type=widths_type,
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
    s.set_defaults(func=run)


def run(args) -> int:
    import torch

    from multigrasp.models.configs import SegmenterConfig
    from multigrasp.training.segmenter import load_tables, render_tables, train_segmenter

    torch.set_num_threads(1)
    files = render_tables(
        args.out / "tables",
        args.tables,
        progress=not args.quiet,
        workers=args.workers,
        mixed=args.mixed_tables,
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
