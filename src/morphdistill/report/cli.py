"""`morphdistill render`: a GIF of one robot driven by one controller."""

from __future__ import annotations

import argparse
from pathlib import Path

from morphdistill.runs import CONFIG_FILE, SHOWCASE_FILE, STUDY_FILE, UNSEEN_FILE


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register the `render`, `report` and `showcase` subcommands."""
    from morphdistill import options
    from morphdistill import validation as V

    r = sub.add_parser(
        "report",
        help="one HTML page with figures and robot GIFs of run folders; for a reproduce run, "
        "the paper's Fig. 2-12 with the paper's numbers beside ours",
    )
    r.add_argument(
        "runs",
        nargs="+",
        metavar="RUN",
        help="run folders (explore, evolve, distill), or one reproduce run / study folder",
    )
    r.add_argument("--out", default=None, help="the HTML file (default: FIRST_RUN/report.html)")
    r.add_argument(
        "--gifs", type=V.nonneg_int, default=3, help="GIFs of the best elites (default 3)"
    )
    r.add_argument(
        "--markdown",
        default=None,
        metavar="FILE",
        help="for a reproduce run: also write its figures' verdicts, evidence and the paper's "
        "numbers beside ours as Markdown (the tables of docs/reproduction.md)",
    )
    r.set_defaults(func=_report)
    sc = sub.add_parser(
        "showcase",
        help="a shipped controller (pretrained:NAME) on the bodies shipped with it, some in its "
        "map and some in no map, beside each body's closest map elite: GIFs and fitness",
    )
    sc.add_argument("name", metavar="NAME", help="a shipped controller, e.g. walker")
    sc.add_argument(
        "--episodes",
        type=V.int_range(1, 100),
        default=3,
        help="noisy episodes per body, 1-100 (default 3)",
    )
    options.add(sc, "seed", "max_decisions", "backend", *options.EXECUTOR, **options.EPISODES)
    sc.add_argument("--out", required=True, help="new folder for showcase.json and its GIFs")
    sc.set_defaults(func=_showcase)
    p = sub.add_parser("render", help="write a GIF of a robot driven by a controller")
    options.add(p, "task", **options.EPISODES)
    p.add_argument("--body", required=True, help="a body name or text form")
    options.add(p, "controller", "kind")
    options.add(p, "seed", "max_decisions", "backend", **options.EPISODES)
    p.add_argument(
        "--fps", type=V.int_range(1, 100), default=20, help="frames per second, 1-100 (default 20)"
    )
    p.add_argument("--out", required=True, help="the GIF to write (replaced atomically)")
    p.set_defaults(func=_render)


def _report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from morphdistill.errors import UsageError
    from morphdistill.report.html import build_report
    from morphdistill.report.paper_page import build_paper_report, is_study_run

    if args.gifs < 0:
        raise UsageError(f"--gifs must be an integer >= 0; got {args.gifs}")
    from morphdistill.validation import check_new_file, check_writable

    for run in args.runs:
        if not Path(run).is_dir():
            if not Path(run).exists():
                raise UsageError(f"report: run folder not found: {run}")
            raise UsageError(f"report: RUN {run} must be a run folder; it is a file")
        # `unseen --out` folders hold unseen.json (no config.json); they are results too
        own = (CONFIG_FILE, UNSEEN_FILE, SHOWCASE_FILE)
        results = any((Path(run) / name).is_file() for name in own)
        if not results and not is_study_run(run):
            raise UsageError(
                f"report: {run} is not a run folder (no config.json, unseen.json, showcase.json "
                "or study.json)"
            )
        _check_documents(Path(run))
    out = args.out or str(Path(args.runs[0]) / "report.html")
    check_new_file(out, "--out", (".html", ".htm"), own=args.runs, own_files=("report.html",))
    check_writable(out, "--out")
    if args.markdown is not None:
        check_new_file(args.markdown, "--markdown", (".md",))
        check_writable(args.markdown, "--markdown")
    studies = [r for r in args.runs if is_study_run(r)]
    if studies and len(args.runs) > 1:
        raise UsageError(
            f"a reproduce run or study folder is reported on its own; got {len(args.runs)} "
            f"folders with {studies[0]} among them"
        )
    try:
        if args.markdown is not None and not studies:
            raise UsageError("--markdown is for a reproduce run or study folder")
        if studies:
            path = build_paper_report(studies[0], out, gifs=args.gifs)
            if args.markdown is not None:
                from morphdistill.fileio import atomic_write_text
                from morphdistill.report.paper_page import markdown_summary

                atomic_write_text(Path(args.markdown), markdown_summary(studies[0]))
                print(args.markdown)
        else:
            path = build_report(args.runs, out, gifs=args.gifs)
    except FileNotFoundError as exc:  # its one line, not the OSError form
        raise UsageError(str(exc)) from None
    print(path)
    return 0


def _check_documents(run: Path) -> None:
    """A run's own documents parse as JSON objects: a truncated config.json or study.json is a
    one-line error naming the file and the fix, not an empty page."""
    import json

    from morphdistill.errors import UsageError

    fixes = {
        CONFIG_FILE: "the run's record is damaged: restore the file from a copy (no "
        "command can read or resume the run without it)",
        UNSEEN_FILE: "run the same `morphdistill unseen` command again to rebuild it",
        STUDY_FILE: f"rebuild it with `morphdistill reproduce --resume {run}` (or `study "
        "--resume`)",
    }
    paths = [run / CONFIG_FILE, run / UNSEEN_FILE, run / STUDY_FILE]
    paths += sorted(run.glob("*/study.json"))
    for path in paths:
        if not path.is_file():
            continue
        try:
            doc = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            doc = exc
        if not isinstance(doc, dict):
            why = f"{type(doc).__name__}: {doc}" if isinstance(doc, Exception) else "not an object"
            raise UsageError(f"report: cannot read {path} ({why}); {fixes[path.name]}")


def _render(args: argparse.Namespace) -> int:
    import numpy as np

    from morphdistill.evaluation.cli import resolve_common
    from morphdistill.evaluation.evaluate import item_seed
    from morphdistill.evaluation.policies import make_policy
    from morphdistill.sim import rollout
    from morphdistill.validation import check_new_file, check_writable, max_decisions_arg
    from morphdistill.viz.gif import save_gif

    check_new_file(args.out, "--out", (".gif",))
    check_writable(args.out, "--out")
    task, backend, (body,), kind, params = resolve_common(args, [args.body])
    # The same noise stream as `evaluate --seed S` uses for its first repeat of the first body.
    rng = np.random.default_rng(item_seed(np.random.SeedSequence(args.seed), 0, 0))
    res = rollout(
        task,
        [body],
        make_policy(kind, params[None], [body]),
        [rng],
        backend=backend,
        max_decisions=max_decisions_arg(args.max_decisions),
        record_points=True,
    )
    ground = 0.1 if task.env_id == "Walker-v0" else None  # the bridge moves: not drawn
    path = save_gif(args.out, body, res.points[0], fps=args.fps, ground_y=ground)
    print(f"{path}: {len(res.points[0])} frames, return {res.returns[0]:.4f}")
    return 0


def _showcase(args: argparse.Namespace) -> int:
    from morphdistill.controllers import pretrained as P
    from morphdistill.evaluation import make_executor
    from morphdistill.report.showcase import run_showcase
    from morphdistill.validation import check_new_folder, check_writable, max_decisions_arg

    P.path_of(args.name)  # an unknown name: one line naming the shipped ones
    out = check_new_folder(args.out, "--out")
    if (out / SHOWCASE_FILE).exists():
        from morphdistill.errors import UsageError

        raise UsageError(f"--out {out} already holds a showcase; pick a new folder")
    check_writable(out, "--out", folder=True)
    with make_executor(
        args.executor,
        workers=args.workers,
        address=args.address,
        connect_timeout=args.connect_timeout,
    ) as ex:
        doc = run_showcase(
            args.name,
            out,
            episodes=args.episodes,
            seed=args.seed,
            max_decisions=max_decisions_arg(args.max_decisions),
            executor=ex,
            backend=args.backend,
        )
    for r in doc["bodies"]:

        def f(v):
            return "failed" if v is None else f"{v:.3f}"

        print(
            f"{r['body']} ({r['where']}): {doc['controller']} {f(r['controller_fitness'])}, "
            f"closest elite {f(r['closest_fitness'])} ({r['distance']} voxels away)"
        )
    print(f"{out}: `morphdistill report {out}` shows the GIFs")
    return 0
