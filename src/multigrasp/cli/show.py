"""``multigrasp show``: a dataset's preview figure and summary."""

from __future__ import annotations

from pathlib import Path

from multigrasp.cli.options import (
    COUNT,
)
from multigrasp.errors import MultigraspError


def add(sub, fmt) -> None:
    """The ``show`` subcommand's flags (its defaults from the config dataclasses)."""
    s = sub.add_parser("show", help="preview figure and summary of a dataset", formatter_class=fmt)
    s.add_argument("data", type=Path, help="dataset directory")
    s.add_argument("--out", type=Path, help="PNG path (default DATA/preview.png)")
    s.add_argument("--rows", type=COUNT, default=6, help="object images in the figure")
    s.set_defaults(func=run)


def run(args) -> int:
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
