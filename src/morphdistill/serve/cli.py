"""`morphdistill serve`: the playground web app over run folders."""

from __future__ import annotations

import argparse


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register the `serve` subcommand."""
    from morphdistill import validation as V

    p = sub.add_parser(
        "serve",
        help="a local web app: draw a body, watch controllers walk it, browse a run's map",
        description="Serve the playground page at http://HOST:PORT/. The page names runs and "
        "controllers only from the folders given here.",
    )
    p.add_argument(
        "runs",
        nargs="*",
        metavar="RUN",
        help="explore runs (maps), distill runs (students; their maps come along), evolve runs "
        "or folders of controller .npz files; none: only the random controller",
    )
    p.add_argument("--port", type=V.int_range(1, 65535), default=8000, help="default 8000")
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to listen on (default 127.0.0.1, this machine only; 0.0.0.0 opens it to "
        "the network)",
    )
    p.add_argument(
        "--workers",
        type=V.int_range(1, 64),
        default=2,
        help="simulation worker processes (episodes at once; default 2)",
    )
    p.add_argument(
        "--queue",
        type=V.int_range(0, 1000),
        default=8,
        help="requests that may wait for a worker; more are refused as busy (default 8)",
    )
    p.add_argument(
        "--timeout",
        type=V.positive_float,
        default=60.0,
        help="seconds an episode may run before its worker is stopped (default 60)",
    )
    p.set_defaults(func=_serve)


def _serve(args: argparse.Namespace) -> int:
    from morphdistill.errors import UsageError
    from morphdistill.serve.app import build, serve
    from morphdistill.serve.catalog import ServeError

    try:
        app = build(args.runs, args.host, args.port, args.workers, args.queue, args.timeout)
    except ServeError as exc:
        raise UsageError(str(exc)) from None
    host = f"[{args.host}]" if ":" in args.host else args.host
    print(f"morphdistill serve: http://{host}:{args.port}/ (Ctrl-C stops)", flush=True)
    serve(app, args.host, args.port)
    return 0
