"""The ``multigrasp`` command line: one module per subcommand (its flags, ``add``, and
its one call of the library, ``run``), ``options`` (every number's range, the shared
flags), ``parser`` (them put together). Bad input ends with a one-line message and exit
code 2."""

from __future__ import annotations

import logging
import sys

from multigrasp.cli.parser import build_parser
from multigrasp.cli.train import train_config


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        args = build_parser(argv).parse_args(argv)
    except SystemExit as e:  # --help (0) or an argument refused (2), already printed
        return int(e.code or 0)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING)
    try:
        return args.func(args)
    except (ValueError, OSError) as e:
        print(f"multigrasp {args.command}: error: {e}", file=sys.stderr)
        return 2


__all__ = ["build_parser", "main", "train_config"]
