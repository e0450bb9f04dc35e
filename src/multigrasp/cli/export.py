"""``multigrasp export``: write the networks as ONNX."""

from __future__ import annotations

from pathlib import Path

from multigrasp.cli.options import (
    model_options,
)


def add(sub, fmt) -> None:
    """The ``export`` subcommand's flags (its defaults from the config dataclasses)."""
    s = sub.add_parser("export", help="write the networks as ONNX")
    s.add_argument(
        "--onnx",
        required=True,
        type=Path,
        help="output directory; a model directory without --model: that model, in place",
    )
    model_options(s, backend=False, segmenter=False)
    s.set_defaults(func=run)


def run(args) -> int:
    from multigrasp.models.onnx import export_onnx

    model = args.model
    if model is None and (Path(args.onnx) / "model.safetensors").exists():
        model = args.onnx  # a model directory: its own networks, beside their weights
    print(f"wrote {export_onnx(model, args.onnx)}")
    return 0
