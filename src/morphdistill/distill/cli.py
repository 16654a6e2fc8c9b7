"""`morphdistill distill` and `morphdistill assess`: thin wrappers over `morphdistill.distill`.

Imports nothing heavy at module import; numpy, h5py, torch and scipy load inside the commands.
"""

from __future__ import annotations

import argparse

from morphdistill.names import DEFAULT_RECIPE, RECIPES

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
    "recipe",
    "recordings",
    "dtype",
    "loss",
    "sampling",
    "dagger_iters",
)


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register `distill`, `assess` and `compare`."""
    from morphdistill import options
    from morphdistill import validation as V

    p = sub.add_parser(
        "distill", help="distill a map's elites (teachers) into one student controller"
    )
    p.add_argument(
        "--map",
        default=None,
        action="append",
        metavar="RUN",
        help="teacher run: an explore map (its elites) or an evolve run (its champion on its "
        "body); repeat to pool several runs",
    )
    p.add_argument(
        "--recordings",
        default=None,
        metavar="DIR",
        help="record each teacher once into this store and build the dataset from it (many "
        "datasets from the same champions)",
    )
    p.add_argument(
        "--recipe",
        default=None,
        help=f"named recipe over the preset: {', '.join(RECIPES)} (default {DEFAULT_RECIPE}; the "
        "tables [recipe.NAME] of presets/distill.toml)",
    )
    p.add_argument("--dtype", default=None, choices=("float64", "float32"))
    options.add(
        p,
        "device",
        device={
            "help": "where the student trains: cpu (default), cuda or auto; checked before "
            "anything is written, and may change on --resume (as may --torch-threads)"
        },
    )
    p.add_argument("--loss", default=None, choices=("all", "actuators"))
    p.add_argument("--sampling", default=None, choices=("pooled", "per_teacher"))
    p.add_argument(
        "--torch-threads",
        type=V.nonneg_int,
        default=None,
        metavar="N",
        help="training threads (default 1; 0: torch's default); a float32 Global Tx on the CPU "
        "splits each batch over N threads",
    )
    p.add_argument(
        "--dagger-iters", type=V.nonneg_int, default=None, metavar="N", help="DAgger rounds"
    )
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
    options.add(p, "preset", "config")
    p.add_argument("--steps", type=V.positive_int, default=None, help="Adam steps (paper 100,000)")
    p.add_argument(
        "--episodes", type=V.positive_int, default=None, help="episodes per teacher (paper 100)"
    )
    options.add(p, "seed", "max_decisions")
    p.add_argument("--val-every", type=V.positive_int, default=None, metavar="N")
    options.add(p, "checkpoint_every", "backend", *options.EXECUTOR, *options.RUN)
    p.set_defaults(func=_distill)

    a = sub.add_parser("assess", help="student against teachers on the teachers' bodies")
    a.add_argument("run", metavar="RUN", help="a distill run folder")
    a.add_argument(
        "--runs",
        type=V.positive_int,
        default=None,
        help="noisy runs per body (default: the run's assess_runs, 10)",
    )
    a.add_argument(
        "--controller",
        default=None,
        help="assess this controller file or pretrained:NAME in place of RUN's student, on the "
        "same bodies and seeds (needs --out; RUN is left as it is)",
    )
    a.add_argument("--out", default=None, help="new folder for --controller's assessment")
    options.add(a, *options.EXECUTOR)
    a.set_defaults(func=_assess)
    from morphdistill.distill import compare

    c = sub.add_parser(
        "compare",
        help="distillation recipes side by side on one map: same dataset, bodies and teacher "
        "runs (docs/distill.md)",
    )
    compare.add_options(c)
    c.set_defaults(func=lambda args: compare.run(args, c.error))


def _distill(args: argparse.Namespace) -> int:
    from morphdistill.errors import UsageError, reject_options_with_resume

    if (args.out is None) == (args.resume is None):
        raise UsageError("distill: give exactly one of --out RUN (new run) or --resume RUN")

    from pathlib import Path

    from morphdistill.configs import load_config
    from morphdistill.distill.config import DistillConfig
    from morphdistill.distill.run import resume_distill, run_distill
    from morphdistill.evaluation.executors import ExecutorError, connect_timeout_default
    from morphdistill.progress import progress
    from morphdistill.runs import CONFIG_FILE, new_run_lock, run_lock
    from morphdistill.validation import check_new_folder, check_writable

    ex = {"executor": args.executor, "workers": args.workers, "address": args.address}
    bars = progress(False if args.no_progress else None)
    try:
        if args.resume:
            reject_options_with_resume(
                args,
                _RUN_OPTIONS,
                "--steps, --device, --torch-threads, the executor options and --no-progress",
            )
            _check_distill_run(args.resume, "--resume")
            with connect_timeout_default(args.connect_timeout), run_lock(args.resume), bars:
                result = resume_distill(
                    args.resume,
                    steps=args.steps,
                    device=args.device,
                    torch_threads=args.torch_threads,
                    **ex,
                )
        else:
            if args.map is None:
                raise UsageError("distill: --map RUN (a MAP-Elites run folder) is required")
            from morphdistill.options import overrides

            ov = overrides(DistillConfig, args)
            cfg = load_config(DistillConfig, args.preset or "paper", args.config, ov)
            maps = args.map[0] if len(args.map) == 1 else args.map
            check_new_folder(args.out, "--out")
            check_writable(args.out, "--out", folder=True)
            if args.recordings is not None:
                check_new_folder(args.recordings, "--recordings")
            with connect_timeout_default(args.connect_timeout), new_run_lock(args.out), bars:
                result = run_distill(args.out, maps, cfg, recordings=args.recordings, **ex)
    except ExecutorError as exc:  # a lost scheduler mid-run: the run can go on
        run = args.resume or args.out
        if (Path(run) / CONFIG_FILE).is_file():
            raise UsageError(f"{exc}; {run} is kept: continue it with --resume {run}") from None
        raise
    print(f"{result.student}: step {result.step}, validation MSE {result.val_loss:.6g}")
    return 0


def _check_distill_run(run: str, option: str) -> None:
    """Before anything is written (the lock file included): `run` is a distillation run folder."""
    from pathlib import Path

    from morphdistill.distill.run import read_run
    from morphdistill.errors import UsageError

    if Path(run).exists() and not Path(run).is_dir():
        raise UsageError(f"{option} {run}: expected a distill run folder; it is a file")
    read_run(run)  # DistillRunError: missing, not a run folder, another kind of run


def _assess(args: argparse.Namespace) -> int:
    from morphdistill.errors import UsageError

    if args.runs is not None and args.runs < 1:
        raise UsageError(f"--runs must be >= 1; got {args.runs}")
    from morphdistill.distill.assess import assess
    from morphdistill.evaluation.executors import make_executor
    from morphdistill.runs import run_lock

    _check_distill_run(args.run, "RUN")
    if (args.controller is None) != (args.out is None):
        raise UsageError("assess: --controller and --out go together")
    if args.out is not None:
        from morphdistill.validation import check_new_folder, check_writable

        check_new_folder(args.out, "--out")
        check_writable(args.out, "--out", folder=True)
    ex = make_executor(
        args.executor,
        workers=args.workers,
        address=args.address,
        connect_timeout=args.connect_timeout,
    )
    try:
        if args.controller is not None:  # RUN is only read
            doc = assess(
                args.run, runs=args.runs, executor=ex, controller=args.controller, out=args.out
            )
        else:
            with run_lock(args.run):  # assess writes assessment.json/png into the run
                doc = assess(args.run, runs=args.runs, executor=ex)
    finally:
        ex.close()
    s = doc["summary"]
    mean = "n/a" if s["mean_ratio"] is None else f"{s['mean_ratio']:.3f}"
    p = "n/a" if s["p_ttest"] is None else f"{s['p_ttest']:.3g}"
    w = s.get("p_signed_rank")
    where = args.run if args.controller is None else f"{args.controller} on {args.run}"
    print(
        f"{where}: {doc['n_teachers']} bodies, mean relative performance {mean} "
        f"(t-test vs 1: p={p}; signed-rank of student - teacher: "
        f"p={'n/a' if w is None else f'{w:.3g}'}); {s['matched']} match, {s['worse']} worse, "
        f"{s['better']} better" + (f", {s['failed']} failed" if s["failed"] else "")
    )
    print(f"  ({doc['ratio']})")
    return 0
