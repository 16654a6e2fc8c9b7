"""`morphdistill explore`, `evolve` and `archive`: thin wrappers over `morphdistill.search`.

Imports nothing heavy at module import; numpy, ribs and matplotlib load inside the commands.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register `explore`, `evolve` and `archive`."""
    from morphdistill.validation import nonneg_int as _nonneg_int
    from morphdistill.validation import positive_int as _positive_int

    p = sub.add_parser("explore", help="MAP-Elites over bodies and Global FC controllers")
    _common(p)
    p.add_argument(
        "--n-random",
        type=_nonneg_int,
        default=None,
        help="random newcomers per generation (default 0)",
    )
    p.set_defaults(func=_explore)

    p = sub.add_parser("evolve", help="AFPO on a fixed body, or several bodies jointly")
    _common(p)
    p.add_argument(
        "--body",
        action="append",
        default=None,
        help="a body name (biped, worm, triped, block) or text form; repeat for joint",
    )
    p.add_argument(
        "--joint",
        choices=("min", "mean", "max"),
        default=None,
        help="combine per-body fitness (default min, as in the paper)",
    )
    p.add_argument(
        "--init-params",
        default=None,
        metavar="FILE",
        help="controller .npz (or pretrained:NAME) to start every individual from (finetuning)",
    )
    p.add_argument(
        "--n-random",
        type=_nonneg_int,
        default=None,
        help="random newcomers per generation (default 1)",
    )
    p.set_defaults(func=_evolve)

    p = sub.add_parser("archive", help="look at a run's map: show, export, plot")
    asub = p.add_subparsers(dest="archive_command", required=True, metavar="COMMAND")
    s = asub.add_parser("show", help="table of cells, bodies and fitness, best first")
    s.add_argument("run", metavar="RUN")
    s.add_argument("--top", type=_positive_int, default=None, help="only the best N rows")
    s.set_defaults(func=_archive_show)
    e = asub.add_parser("export", help="write the map as CSV or NPZ")
    e.add_argument("run", metavar="RUN")
    e.add_argument("--format", choices=("csv", "npz"), default="csv")
    e.add_argument("--output", "-o", default=None, help="file (default RUN/archive.FORMAT)")
    e.set_defaults(func=_archive_export)
    pl = asub.add_parser("plot", help="write RUN/map.png and RUN/fitness.png")
    pl.add_argument("run", metavar="RUN")
    pl.set_defaults(func=_archive_plot)


def _common(p: argparse.ArgumentParser) -> None:
    from morphdistill import options
    from morphdistill import validation as V

    options.add(p, "task", "preset", "config")
    p.add_argument(
        "--generations",
        type=V.positive_int,
        default=None,
        help="generations in total (default: the preset's)",
    )
    options.add(p, "seed")
    p.add_argument(
        "--repeats",
        type=V.positive_int,
        default=None,
        help="episodes per evaluation (default: the preset's; paper 5)",
    )
    options.add(
        p,
        "max_decisions",
        "checkpoint_every",
        "backend",
        *options.EXECUTOR,
        *options.RUN,
        checkpoint_every={"help": "generations between checkpoints (default: the preset's)"},
    )


# Options that define a run; with --resume the run's own config is used instead.
_RUN_OPTIONS = (
    "task",
    "preset",
    "config",
    "seed",
    "repeats",
    "max_decisions",
    "backend",
    "checkpoint_every",
    "body",
    "joint",
    "init_params",
    "n_random",
)


def _overrides(args: argparse.Namespace, kind: str, cls: type) -> dict:
    from morphdistill.options import overrides

    if kind == "explore":
        return overrides(cls, args)
    return overrides(
        cls,
        args,
        bodies=tuple(args.body) if args.body else None,
        init_params=_init_params(args.init_params),
        controller=_init_kind(args.init_params),
    )


def _init_kind(spec: str | None) -> str | None:
    """The kind of the controller every individual starts from: the run evolves that kind."""
    if not spec:
        return None
    from morphdistill.controllers import ControllerFileError, load_controller
    from morphdistill.errors import UsageError

    try:
        return load_controller(spec)[0]
    except ControllerFileError as exc:
        raise UsageError(f"--init-params: {exc}") from None


def _init_params(spec: str | None) -> str | None:
    """A file as an absolute path (every resume needs it, from whatever directory); a shipped
    `pretrained:NAME` as it is."""
    from morphdistill.controllers.pretrained import is_pretrained

    if not spec or is_pretrained(spec):
        return spec or None
    return str(Path(spec).resolve())


def _run(args: argparse.Namespace, kind: str) -> int:
    from morphdistill.configs import load_config
    from morphdistill.errors import UsageError, reject_options_with_resume
    from morphdistill.search.config import EvolveConfig, ExploreConfig
    from morphdistill.search.runner import run_search
    from morphdistill.validation import check_new_folder, check_writable

    if (args.out is None) == (args.resume is None):
        raise UsageError(f"{kind}: give exactly one of --out RUN (new run) or --resume RUN")
    if args.out is not None:
        check_new_folder(args.out, "--out")
        check_writable(args.out, "--out", folder=True)
    cfg = None
    if args.resume:
        reject_options_with_resume(
            args, _RUN_OPTIONS, "--generations, the executor options and --no-progress"
        )
    else:
        from morphdistill.sim import get_task

        cls = ExploreConfig if kind == "explore" else EvolveConfig
        cfg = load_config(cls, args.preset or "paper", args.config, _overrides(args, kind, cls))
        get_task(cfg.task)  # UnknownTaskError: exit 2 with its one line
        if kind == "evolve":
            _check_bodies(cfg.bodies)
    import logging
    import sys

    # warnings and errors (a corrupt checkpoint, failed evaluations) also reach the terminal
    echo = logging.StreamHandler(sys.stderr)
    echo.setLevel(logging.WARNING)
    echo.setFormatter(logging.Formatter("morphdistill: %(message)s"))
    logging.getLogger("morphdistill.search").addHandler(echo)
    try:
        result = _call_run(run_search, kind, args, cfg)
    finally:
        logging.getLogger("morphdistill.search").removeHandler(echo)
    _summary(kind, result)
    return 0


def _call_run(run_search, kind: str, args: argparse.Namespace, cfg):
    return run_search(
        kind,
        args.resume or args.out,
        cfg,
        resume=bool(args.resume),
        generations=args.generations if args.resume else None,
        executor=args.executor,
        workers=args.workers,
        address=args.address,
        connect_timeout=args.connect_timeout,
        progress=False if args.no_progress else None,
    )


def _check_bodies(specs) -> None:
    from morphdistill.bodies import InvalidBodyError, resolve_body
    from morphdistill.errors import UsageError

    for s in specs:
        try:
            resolve_body(s)
        except InvalidBodyError as exc:
            raise UsageError(f"invalid body {s!r}: {exc}") from None


def _summary(kind: str, result) -> None:
    st = result.searcher.stats()
    if kind == "explore":
        print(
            f"{result.run}: generation {result.generation}, {st['filled']} cells "
            f"(coverage {st['coverage']:.3f}), QD score {st['qd_score']:.2f}, "
            f"best {st['max_fitness']:.4f}"
        )
    else:
        print(
            f"{result.run}: generation {result.generation}, best {st['max_fitness']:.4f}, "
            f"population mean {st['mean_fitness']:.4f}"
        )


def _explore(args: argparse.Namespace) -> int:
    return _run(args, "explore")


def _evolve(args: argparse.Namespace) -> int:
    return _run(args, "evolve")


def _wrap(fn):
    from morphdistill.errors import UsageError
    from morphdistill.search.runner import RunError

    try:
        return fn()
    except RunError as exc:
        raise UsageError(str(exc)) from None


def _archive_show(args: argparse.Namespace) -> int:
    from morphdistill.search.archive_view import show

    print(_wrap(lambda: show(args.run, args.top)))
    return 0


def _archive_export(args: argparse.Namespace) -> int:
    from morphdistill.search.archive_view import export
    from morphdistill.validation import check_new_file

    if args.output is not None:
        check_new_file(
            args.output, "--output", own=(args.run,), own_files=(f"archive.{args.format}",)
        )
    path = _wrap(lambda: export(args.run, args.format, args.output))
    print(path)
    return 0


def _archive_plot(args: argparse.Namespace) -> int:
    from morphdistill.search.plots import plot_run

    for path in _wrap(lambda: plot_run(args.run)):
        print(path)
    return 0
