"""`morphdistill distill` and `morphdistill assess`: thin wrappers over `morphdistill.distill`.

Imports nothing heavy at module import; numpy, h5py, torch and scipy load inside the commands.
"""

from __future__ import annotations

import argparse

# Options that define a run; with --resume the run's own config is used instead.
_RUN_OPTIONS = (
    "map",
    "teachers",
    "model",
    "preset",
    "config",
    "episodes",
    "seed",
    "max_decisions",
    "val_every",
    "checkpoint_every",
    "backend",
)


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register `distill` and `assess`."""
    p = sub.add_parser(
        "distill", help="distill a map's elites (teachers) into one student controller"
    )
    p.add_argument("--map", default=None, metavar="RUN", help="MAP-Elites run folder (explore)")
    p.add_argument(
        "--teachers",
        default=None,
        help="all (default), top:K%% (e.g. top:10%%), best:N or spread:N",
    )
    p.add_argument(
        "--model",
        default=None,
        help="student: global_fc (default), global_tx or modular_fc",
    )
    p.add_argument(
        "--preset",
        default=None,
        choices=("smoke", "demo", "paper"),
        help="budget preset (default paper)",
    )
    p.add_argument(
        "--config", default=None, metavar="FILE.toml", help="TOML file of DistillConfig keys"
    )
    p.add_argument("--steps", type=int, default=None, help="Adam steps (paper 100,000)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per teacher (paper 100)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument(
        "--max-decisions", type=int, default=None, help="decisions per episode (default 100)"
    )
    p.add_argument("--val-every", type=int, default=None, metavar="N")
    p.add_argument("--checkpoint-every", type=int, default=None, metavar="N")
    p.add_argument("--backend", default=None, help="physics backend: evogym (default) or engine")
    _executor_options(p)
    p.add_argument("--out", default=None, metavar="RUN", help="new run folder")
    p.add_argument(
        "--resume", default=None, metavar="RUN", help="continue the run in RUN from its own config"
    )
    p.set_defaults(func=_distill)

    a = sub.add_parser("assess", help="student against teachers on the teachers' bodies")
    a.add_argument("run", metavar="RUN", help="a distill run folder")
    a.add_argument("--runs", type=int, default=None, help="noisy runs per body (default 10)")
    _executor_options(a)
    a.set_defaults(func=_assess)


def _executor_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--executor", default="serial", choices=("serial", "process", "dask"))
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--address", default=None, help="Dask scheduler address")


def _errors():
    from morphdistill.controllers import ControllerFileError
    from morphdistill.distill.config import DistillConfigError
    from morphdistill.distill.dataset import DatasetError
    from morphdistill.distill.run import DistillRunError
    from morphdistill.distill.teachers import TeacherError
    from morphdistill.distill.train import TrainError

    return (
        DistillConfigError,
        DistillRunError,
        TeacherError,
        DatasetError,
        TrainError,
        ControllerFileError,
    )


def _distill(args: argparse.Namespace) -> int:
    from morphdistill.errors import UsageError, reject_options_with_resume

    if (args.out is None) == (args.resume is None):
        raise UsageError("distill: give exactly one of --out RUN (new run) or --resume RUN")
    from morphdistill.distill.config import build_config
    from morphdistill.distill.run import resume_distill, run_distill

    ex = {"executor": args.executor, "workers": args.workers, "address": args.address}
    try:
        if args.resume:
            reject_options_with_resume(
                args, _RUN_OPTIONS, "--steps and --executor/--workers/--address"
            )
            result = resume_distill(args.resume, steps=args.steps, **ex)
        else:
            if args.map is None:
                raise UsageError("distill: --map RUN (a MAP-Elites run folder) is required")
            overrides = {
                "teachers": args.teachers,
                "model": args.model,
                "steps": args.steps,
                "episodes": args.episodes,
                "seed": args.seed,
                "max_decisions": args.max_decisions,
                "val_every": args.val_every,
                "checkpoint_every": args.checkpoint_every,
                "backend": args.backend,
            }
            cfg = build_config(args.preset or "paper", args.config, overrides)
            result = run_distill(args.out, args.map, cfg, **ex)
    except _errors() as exc:
        raise UsageError(str(exc)) from None
    print(f"{result.student}: step {result.step}, validation MSE {result.val_loss:.6g}")
    return 0


def _assess(args: argparse.Namespace) -> int:
    from morphdistill.errors import UsageError

    if args.runs is not None and args.runs < 1:
        raise UsageError(f"--runs must be >= 1; got {args.runs}")
    from morphdistill.distill.assess import assess
    from morphdistill.evaluation.executors import make_executor

    ex = make_executor(args.executor, workers=args.workers, address=args.address)
    try:
        doc = assess(args.run, runs=args.runs, executor=ex)
    except _errors() as exc:
        raise UsageError(str(exc)) from None
    finally:
        ex.close()
    s = doc["summary"]
    mean = "n/a" if s["mean_ratio"] is None else f"{s['mean_ratio']:.3f}"
    p = "n/a" if s["p_ttest"] is None else f"{s['p_ttest']:.3g}"
    print(
        f"{args.run}: {doc['n_teachers']} bodies, mean relative performance {mean} "
        f"(t-test vs 1: p={p}); {s['matched']} match, {s['worse']} worse, {s['better']} better"
        + (f", {s['failed']} failed" if s["failed"] else "")
    )
    return 0
