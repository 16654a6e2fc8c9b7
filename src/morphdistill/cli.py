"""The `morphdistill` command: one subcommand per pipeline stage, no logic of its own."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from morphdistill import __version__
from morphdistill.errors import MorphdistillError, UsageError

__all__ = ["MorphdistillError", "UsageError", "build_parser", "main"]


def _body_check(args: argparse.Namespace) -> int:
    from morphdistill import bodies

    try:
        body = bodies.resolve_body(args.body)
    except bodies.InvalidBodyError as exc:
        raise UsageError(f"invalid body: {exc}") from None
    voxels, active = bodies.descriptors(body)
    for row in bodies.format_body(body).split("/"):
        print(" ".join(row))
    print(f"text: {bodies.format_body(body)}")
    print(f"voxels: {voxels}")
    print(f"active: {active}")
    print("valid: yes")
    return 0


def _add_body(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("body", help="inspect 5x5 voxel bodies")
    bsub = p.add_subparsers(dest="body_command", required=True, metavar="COMMAND")
    check = bsub.add_parser("check", help="validate a body and print its grid and descriptors")
    check.add_argument(
        "body", metavar="BODY", help="a name (biped, worm, triped, block) or text form"
    )
    check.set_defaults(func=_body_check)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (subcommands register themselves here)."""
    from morphdistill.validation import ArgumentParser

    parser = ArgumentParser(
        prog="morphdistill",
        description="Grow multi-morphology controllers for voxel soft robots: explore with "
        "MAP-Elites, distill the map into one controller, investigate it.",
    )
    parser.add_argument("--version", action="version", version=f"morphdistill {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_body(sub)
    for add in _EXTRA_COMMANDS:
        add(sub)
    return parser


# Stage modules add their subcommands here (kept as a list so the parser stays in one place).
_EXTRA_COMMANDS: list[Callable[[argparse._SubParsersAction], None]] = []


from morphdistill.evaluation.cli import add_commands as _add_evaluate  # noqa: E402

_EXTRA_COMMANDS.append(_add_evaluate)

from morphdistill.report.cli import add_commands as _add_render  # noqa: E402

_EXTRA_COMMANDS.append(_add_render)


from morphdistill.search.cli import add_commands as _add_search  # noqa: E402

_EXTRA_COMMANDS.append(_add_search)


from morphdistill.distill.cli import add_commands as _add_distill  # noqa: E402

_EXTRA_COMMANDS.append(_add_distill)


from morphdistill.experiments.cli import add_commands as _add_experiments  # noqa: E402

_EXTRA_COMMANDS.append(_add_experiments)

from morphdistill.rl.cli import add_commands as _add_rl  # noqa: E402

_EXTRA_COMMANDS.append(_add_rl)

from morphdistill.serve.cli import add_commands as _add_serve  # noqa: E402

_EXTRA_COMMANDS.append(_add_serve)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script."""
    import logging

    # a log line that cannot be written (disk full) must not print a traceback; the write that
    # fails next reports it as one line
    logging.raiseExceptions = False
    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args) or 0)
    except MorphdistillError as exc:  # bad input or a run that cannot go on: one line
        print(str(exc), file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader went away (`morphdistill archive show RUN | head`): not an error of ours.
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:  # disk full, read-only folder, a file where a folder is expected, ...
        print(f"morphdistill: {_os_error(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("morphdistill: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug of ours: one line, exit 1 (tests require 0 or 2)
        import os

        if os.environ.get("MORPHDISTILL_TRACEBACK"):
            raise
        print(
            f"morphdistill: internal error: {type(exc).__name__}: {exc} (set "
            "MORPHDISTILL_TRACEBACK=1 for the traceback, and please report it)",
            file=sys.stderr,
        )
        return 1


def _os_error(exc: OSError) -> str:
    """One line for a failed read or write: what, which file, why (nothing was half-written)."""
    what = exc.strerror or str(exc)
    name = exc.filename if exc.filename is not None else ""
    if exc.filename2 is not None:
        name = f"{name} -> {exc.filename2}"
    return f"{name}: {what}" if name else what
