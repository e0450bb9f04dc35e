"""``multigrasp bench``: time recall, training and synthesis on this machine."""

from __future__ import annotations

from pathlib import Path

from multigrasp.cli.options import (
    COUNT,
    model_options,
)


def add(sub, fmt) -> None:
    """The ``bench`` subcommand's flags (its defaults from the config dataclasses)."""
    s = sub.add_parser(
        "bench", help="recall latency, training and synthesis speed", formatter_class=fmt
    )
    s.add_argument("--out", type=Path, help="write the results as JSON here")
    model_options(s, backend=False)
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
    s.set_defaults(func=run)


def run(args) -> int:
    from multigrasp.bench import timing as bench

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
