"""`morphdistill train-td3` and `morphdistill plot-td3`: thin wrappers over `morphdistill.rl`.

Imports nothing heavy at module import; SB3 and torch load inside the command.
"""

from __future__ import annotations

import argparse

# Options that define a run; with --resume the run's own config is used instead.
_RUN_OPTIONS = (
    "task",
    "body",
    "preset",
    "config",
    "seed",
    "eval_every",
    "learning_starts",
    "max_decisions",
    "backend",
    "device",
)


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register `train-td3` and `plot-td3`."""
    from morphdistill import options
    from morphdistill import validation as V

    p = sub.add_parser(
        "train-td3",
        help="train one TD3 policy (Global FC actor) on one or more bodies at once",
        description="TD3 (stable-baselines3) on the given bodies at once, each body one "
        "sub-environment of a vectorised env; one --body is isolated training. Needs the rl "
        "extra: pip install -e '.[rl]'.",
    )
    options.add(p, "task")
    p.add_argument(
        "--body",
        action="append",
        default=None,
        help="a body name (biped, worm, triped, block) or text form; repeat for joint training",
    )
    options.add(
        p,
        "preset",
        "config",
        preset={"help": "budget preset (default paper: CleanRL's defaults, 1e6 steps)"},
    )
    p.add_argument(
        "--steps",
        type=V.positive_int,
        default=None,
        help="environment transitions per body (config budget = 'per_body', the default: a joint "
        "run on K bodies trains K x steps in all); paper preset 1,000,000",
    )
    options.add(p, "seed")
    p.add_argument(
        "--eval-every",
        type=V.positive_int,
        default=None,
        metavar="N",
        help="transitions between per-body evaluations (paper preset 10,000)",
    )
    p.add_argument(
        "--learning-starts",
        type=V.nonneg_int,
        default=None,
        metavar="N",
        help="random-action transitions before learning (CleanRL 25,000)",
    )
    options.add(p, "max_decisions", "backend", "device", *options.RUN)
    p.set_defaults(func=_train_td3)

    q = sub.add_parser(
        "plot-td3",
        help="Fig. 3 (left): per-body TD3 curves, isolated (solid) vs joint (dashed), mean +/- SE",
    )
    q.add_argument("runs", nargs="+", metavar="RUN", help="TD3 run folders (repetitions)")
    q.add_argument("--out", required=True, metavar="FILE.png", help="image to write")
    q.add_argument(
        "--x",
        default="step",
        choices=("step", "body_steps"),
        help="x axis: transitions over all bodies (default) or of the body itself",
    )
    q.set_defaults(func=_plot_td3)


def _one_engine_thread() -> None:
    """NUMBA_NUM_THREADS=1 unless the user set it, before numba loads (see rl.run: numba's
    OpenMP threads spin after every engine call and take the core torch trains on; setting the
    count at run time does not stop all of it). Results do not depend on it."""
    import os
    import sys

    if "numba" not in sys.modules:
        os.environ.setdefault("NUMBA_NUM_THREADS", "1")


def _train_td3(args: argparse.Namespace) -> int:
    from morphdistill.errors import UsageError, reject_options_with_resume

    if (args.out is None) == (args.resume is None):
        raise UsageError("train-td3: give exactly one of --out RUN (new run) or --resume RUN")
    from morphdistill.configs import load_config
    from morphdistill.rl.config import TD3Config
    from morphdistill.rl.run import resume_td3, run_td3

    progress = not args.no_progress
    _one_engine_thread()
    if args.resume:
        reject_options_with_resume(args, _RUN_OPTIONS, "--steps and --no-progress")
        from morphdistill.validation import check_run_folder

        check_run_folder(args.resume, "--resume")
        res = resume_td3(args.resume, steps=args.steps, progress=progress)
    else:
        if not args.body:
            raise UsageError("train-td3: give at least one --body (a name or text form)")
        from morphdistill.validation import check_new_folder, check_writable

        check_new_folder(args.out, "--out")
        check_writable(args.out, "--out", folder=True)
        from morphdistill.options import overrides

        ov = overrides(TD3Config, args)
        cfg = load_config(TD3Config, args.preset or "paper", args.config, ov)
        res = run_td3(args.out, args.task or "walker", args.body, cfg, progress=progress)
    fit = ", ".join(
        f"{b} {'failed' if f is None else format(f, '.4g')}" for b, f in res.fitness.items()
    )
    print(f"{res.run}: step {res.step}; fitness {fit}; actor {res.actor}")
    return 0


def _plot_td3(args: argparse.Namespace) -> int:
    from morphdistill.validation import check_new_file

    check_new_file(args.out, "--out", (".png", ".pdf", ".svg"))
    from morphdistill.rl.plots import plot_td3_curves

    path = plot_td3_curves(args.runs, args.out, x=args.x)
    print(path)
    return 0
