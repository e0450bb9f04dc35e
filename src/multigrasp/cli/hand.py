"""``multigrasp hand``: write the hand as URDF and MJCF."""

from __future__ import annotations

from pathlib import Path

from multigrasp.cli.options import (
    POSITIVE,
)
from multigrasp.errors import MultigraspError


def add(sub, fmt) -> None:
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
    s.set_defaults(func=run)


def run(args) -> int:
    from multigrasp.hand.description import write_hand_files

    if args.urdf is None and args.mjcf is None:
        raise MultigraspError("say where: --urdf DIR and/or --mjcf DIR")
    for path in write_hand_files(args.urdf, args.mjcf, args.scale):
        print(f"wrote {path}")
    return 0
