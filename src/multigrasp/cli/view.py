"""``multigrasp view``: a recall's output folder as a 3-D scene in the browser."""

from __future__ import annotations

from pathlib import Path

from multigrasp.cli.options import PORT


def add(sub, fmt) -> None:
    """The ``view`` subcommand's flags."""
    s = sub.add_parser(
        "view",
        help="show a recall's points and posed hands in the browser (3-D, local)",
        formatter_class=fmt,
    )
    s.add_argument("out", type=Path, help="the --out folder of multigrasp recall")
    s.add_argument("--host", default="127.0.0.1", help="address to serve on")
    s.add_argument("--port", type=PORT, default=8080, help="port to serve on")
    s.set_defaults(func=run)


def run(args) -> int:
    from multigrasp.recall.view import serve

    server = serve(args.out, args.host, args.port)
    # viser takes the next free port when the one asked for is taken
    print(f"open http://{args.host}:{server.get_port()} in a browser (Ctrl-C stops)")
    try:
        server.sleep_forever()
    except KeyboardInterrupt:
        server.stop()
    return 0
