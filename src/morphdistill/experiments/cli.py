"""`morphdistill unseen`, `study` and `reproduce`: thin wrappers over `morphdistill.experiments`."""

from __future__ import annotations

import argparse
from contextlib import contextmanager
from pathlib import Path

from morphdistill.names import STUDY_PRESETS
from morphdistill.runs import CONFIG_FILE


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register `unseen`, `study` and `reproduce`."""
    _add_studies(sub)
    p = sub.add_parser("unseen", help="zero-shot control of unseen bodies vs the closest map body")
    p.add_argument("--map", required=True, help="the explore run the student was distilled from")
    p.add_argument(
        "--student",
        required=True,
        help="a distill run folder, a controller .npz or pretrained:NAME",
    )
    from morphdistill import options
    from morphdistill import validation as V

    p.add_argument(
        "--pairs",
        type=V.positive_int,
        default=30,
        help="elite pairs to interpolate (default 30, as the paper)",
    )
    p.add_argument(
        "--runs",
        type=V.positive_int,
        default=10,
        help="noisy episodes per body (default 10, as the paper)",
    )
    options.add(
        p,
        "seed",
        "max_decisions",
        "backend",
        *options.EXECUTOR,
        **options.EPISODES,
        backend={
            "help": f"physics backend: {' or '.join(V.BACKENDS)} (default: the student's run's, "
            f"else {V.DEFAULT_BACKEND})"
        },
    )
    p.add_argument("--out", required=True, help="results folder (new, or an earlier unseen run)")
    p.set_defaults(func=_unseen)


def _unseen(args: argparse.Namespace) -> int:
    from morphdistill.distill.unseen import run_unseen
    from morphdistill.errors import UsageError
    from morphdistill.evaluation import make_executor
    from morphdistill.validation import (
        check_new_folder,
        check_writable,
        max_decisions_arg,
        run_lock,
    )

    out = check_new_folder(args.out, "--out")
    from morphdistill.controllers.pretrained import is_pretrained

    for opt, path in (("--map", args.map), ("--student", args.student)):
        if not (opt == "--student" and is_pretrained(path)) and not Path(path).exists():
            raise UsageError(f"{opt} {path}: no such run folder or file")
    if not Path(args.map).is_dir():
        raise UsageError(f"--map {args.map}: expected an explore run folder; it is a file")
    student_cfg = Path(args.student) / CONFIG_FILE
    if Path(args.student).is_dir() and student_cfg.is_file():
        import json

        try:
            kind = json.loads(student_cfg.read_text()).get("kind")
        except (OSError, ValueError, AttributeError):
            kind = None
        if kind != "distill":
            raise UsageError(
                f"--student {args.student} is a {kind!r} run; expected a distill run folder or a "
                "controller .npz"
            )
    check_writable(out, "--out", folder=True)
    try:
        with (
            make_executor(
                args.executor,
                workers=args.workers,
                address=args.address,
                connect_timeout=args.connect_timeout,
            ) as ex,
            _locked_out(out, run_lock),
        ):
            s = run_unseen(
                args.map,
                args.student,
                args.out,
                pairs=args.pairs,
                runs=args.runs,
                seed=args.seed,
                max_decisions=max_decisions_arg(args.max_decisions),
                executor=ex,
                backend=args.backend,
            )
    except ValueError as exc:  # also a plain one from the inputs, not only our errors
        raise UsageError(str(exc)) from None
    p = s["p_ttest_greater"]
    mean = "n/a" if s["mean_ratio"] is None else f"{s['mean_ratio']:.3f}"
    print(
        f"{args.out}: {s['unseen_bodies']} unseen bodies from {s['pairs']} pairs; student "
        f"better on {s['student_better']}; mean ratio {mean} "
        f"(one-sided t-test > 1: p={'n/a' if p is None else f'{p:.3g}'}; {s['ratio']})"
    )
    return 0


@contextmanager
def _locked_out(out: Path, run_lock):
    """Lock `out` while writing into it, if it exists (run_unseen checks everything first)."""
    if out.is_dir():
        with run_lock(out):
            yield
    else:
        yield


# ---- study / reproduce ---------------------------------------------------------------------------


def _study_options(p: argparse.ArgumentParser) -> None:
    from morphdistill import options

    options.add(
        p,
        "task",
        "preset",
        "seed",
        *options.EXECUTOR,
        "device",
        preset={"choices": STUDY_PRESETS, "help": "budget (default smoke)"},
        device={
            "help": "where every student and TD3 run trains: cpu (default), cuda or auto (cuda "
            "when torch sees a GPU); recorded in RUN/config.json. cuda needs a GPU here, or with "
            "--parallel-stages workers that declare one (`dask worker --resources GPU=1`), which "
            "then take the training stages"
        },
    )
    p.add_argument(
        "--map",
        default=None,
        metavar="MAP",
        help="use this finished explore run (read-only) instead of growing RUN/map",
    )
    p.add_argument(
        "--parallel-stages",
        action="store_true",
        help="with --executor dask: every stage a task on a Dask worker (of one thread), stages "
        "that need nothing of each other at the same time, their episodes on that worker; the "
        "same tables as a serial run",
    )
    p.add_argument(
        "--remedies",
        default=None,
        metavar="R,S",
        help="also distil full-map Global FC students with these recipes (presets/distill.toml: "
        "e.g. wider, augment, dagger_between) and compare them side by side in the unseen and "
        "scaling studies, on the same bodies, runs and seeds",
    )
    options.add(p, "out", "resume", resume={"help": "continue the run in RUN"})
    p.add_argument(
        "--plan",
        action="store_true",
        help="print each stage's projected time and the total, from the measured unit costs "
        "(presets/unit_costs.toml); with --workers N also the projected wall time on N workers "
        "(stages that need nothing of each other at the same time); runs and writes nothing",
    )


def _add_studies(sub: argparse._SubParsersAction) -> None:
    from morphdistill.experiments.registry import STUDIES

    p = sub.add_parser("study", help="one of the paper's studies as a run: figures, tables, stats")
    p.add_argument("name", metavar="NAME", nargs="?", default=None, help=", ".join(STUDIES))
    _study_options(p)
    p.set_defaults(func=_study)
    p = sub.add_parser(
        "reproduce", help="every study in dependency order, one map and its students shared"
    )
    p.add_argument(
        "--studies",
        default=None,
        metavar="A,B",
        help="only these studies (default: all that exist), in registry order",
    )
    _study_options(p)
    p.set_defaults(func=_reproduce)


def _run_studies(args: argparse.Namespace, kind: str, names: list[str] | None) -> int:
    from morphdistill.errors import UsageError, reject_options_with_resume
    from morphdistill.experiments.framework import run_studies

    if args.plan:
        return _print_plan(args, kind, names)
    if (args.out is None) == (args.resume is None):
        raise UsageError(f"{kind}: give exactly one of --out RUN (new run) or --resume RUN")
    ex = {
        "executor": args.executor,
        "workers": args.workers,
        "address": args.address,
        "connect_timeout": getattr(args, "connect_timeout", None),
    }
    if args.resume:
        reject_options_with_resume(
            args,
            ("task", "preset", "seed", "map", "device", "remedies"),
            "--executor/--workers/--address",
        )
        if kind == "study" and args.name is not None:
            raise UsageError("study --resume RUN: drop NAME (the run knows its study)")
        run_studies(args.resume, resume=True, executor=ex, parallel_stages=args.parallel_stages)
        root = args.resume
    else:
        run_studies(
            args.out,
            names,
            kind=kind,
            preset=args.preset or "smoke",
            task=args.task or (None if args.map else "walker"),
            seed=0 if args.seed is None else args.seed,
            executor=ex,
            map_run=args.map,
            parallel_stages=args.parallel_stages,
            device=args.device or "cpu",
            remedies=_remedies(args),
        )
        root = args.out
    print(f"{root}: done; `morphdistill report {root}` writes the page")
    return 0


def _remedies(args: argparse.Namespace) -> tuple[str, ...]:
    """The recipe names of --remedies (none when it is not given)."""
    return tuple(r.strip() for r in (args.remedies or "").split(",") if r.strip())


def _print_plan(args: argparse.Namespace, kind: str, names: list[str] | None) -> int:
    from morphdistill.errors import UsageError
    from morphdistill.experiments.plan import format_plan, make_plan

    if args.out is not None or args.resume is not None:
        raise UsageError(f"{kind} --plan runs nothing: drop --out / --resume")
    preset, task = args.preset or "smoke", args.task or "walker"
    rows = make_plan(
        list(names or []),
        kind=kind,
        preset=preset,
        task=task,
        seed=0 if args.seed is None else args.seed,
        map_run=args.map,
        remedies=_remedies(args),
    )
    print(format_plan(rows, preset, task, workers=args.workers))
    return 0


def _study(args: argparse.Namespace) -> int:
    from morphdistill.errors import UsageError
    from morphdistill.experiments.registry import STUDIES

    if args.resume is None:
        if args.name is None:
            raise UsageError(f"study: NAME is required; one of {', '.join(STUDIES)}")
        if args.name not in STUDIES:
            raise UsageError(f"study: unknown NAME {args.name!r}; known: {', '.join(STUDIES)}")
    return _run_studies(args, "study", None if args.resume else [args.name])


def _reproduce(args: argparse.Namespace) -> int:
    from morphdistill.errors import UsageError
    from morphdistill.experiments.framework import available_studies
    from morphdistill.experiments.registry import STUDIES

    names = available_studies()
    if args.studies is not None:
        want = [s.strip() for s in args.studies.split(",") if s.strip()]
        bad = [s for s in want if s not in STUDIES]
        if bad or not want:
            raise UsageError(
                f"--studies: expected names from {', '.join(STUDIES)}; got {args.studies!r}"
            )
        names = [s for s in STUDIES if s in want]
    return _run_studies(args, "reproduce", names)
