"""`morphdistill unseen`: the distilled controller on bodies the map never saw."""

from __future__ import annotations

import argparse


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register the `unseen` subcommand."""
    p = sub.add_parser("unseen", help="zero-shot control of unseen bodies vs the closest map body")
    p.add_argument("--map", required=True, help="the explore run the student was distilled from")
    p.add_argument("--student", required=True, help="a distill run folder or a controller .npz")
    p.add_argument("--pairs", type=int, default=30, help="elite pairs to interpolate (paper: 30)")
    p.add_argument("--runs", type=int, default=10, help="noisy episodes per body (paper: 10)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-decisions", type=int, default=None)
    p.add_argument("--backend", default=None, help="physics backend: engine or evogym")
    p.add_argument("--executor", default="serial", choices=("serial", "process", "dask"))
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--address", default=None)
    p.add_argument("--out", required=True, help="results folder")
    p.set_defaults(func=_unseen)


def _unseen(args: argparse.Namespace) -> int:
    from morphdistill.controllers import ControllerFileError
    from morphdistill.distill.teachers import TeacherError
    from morphdistill.errors import UsageError
    from morphdistill.evaluation import make_executor
    from morphdistill.experiments.unseen import run_unseen
    from morphdistill.sim import BACKENDS

    if args.pairs < 1 or args.runs < 1:
        raise UsageError("--pairs and --runs must be >= 1")
    if args.backend is not None and args.backend not in BACKENDS:
        raise UsageError(f"unknown backend {args.backend!r}; known: {', '.join(BACKENDS)}")
    try:
        with make_executor(args.executor, workers=args.workers, address=args.address) as ex:
            s = run_unseen(
                args.map,
                args.student,
                args.out,
                pairs=args.pairs,
                runs=args.runs,
                seed=args.seed,
                max_decisions=args.max_decisions,
                executor=ex,
                backend=args.backend,
            )
    except (ControllerFileError, TeacherError, ValueError) as exc:
        raise UsageError(str(exc)) from None
    p = s["p_ttest_greater"]
    print(
        f"{args.out}: {s['unseen_bodies']} unseen bodies from {s['pairs']} pairs; student "
        f"better on {s['student_better']}; mean ratio {s['mean_ratio']:.3f} "
        f"(one-sided t-test > 1: p={'n/a' if p is None else f'{p:.3g}'})"
    )
    return 0
