"""`morphdistill evaluate`: fitness of one controller on one or more bodies."""

from __future__ import annotations

import argparse
import json
import sys


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Register the `evaluate` subcommand."""
    from morphdistill import options
    from morphdistill import validation as V

    p = sub.add_parser("evaluate", help="evaluate a controller on bodies in a task")
    options.add(p, "task", **options.EPISODES)
    p.add_argument(
        "--body",
        action="append",
        required=True,
        help="a body name or text form; repeat for several bodies",
    )
    options.add(p, "controller", "kind")
    p.add_argument(
        "--repeats", type=V.positive_int, default=5, help="episodes per body (default 5)"
    )
    options.add(
        p,
        "seed",
        "max_decisions",
        *options.EXECUTOR,
        "timeout",
        "backend",
        **options.EPISODES,
    )
    p.add_argument("--json", action="store_true", help="print a JSON object")
    p.set_defaults(func=_evaluate)


def resolve_common(args: argparse.Namespace, bodies: list[str]):
    """Task, backend, bodies and controller (kind, params) from CLI arguments.

    Raises:
        UsageError: unknown task or backend, invalid body, unusable controller.
    """
    import numpy as np

    from morphdistill import bodies as B
    from morphdistill.controllers import init_params, load_controller
    from morphdistill.errors import UsageError
    from morphdistill.sim import BACKENDS, DEFAULT_BACKEND, get_task

    task = get_task(args.task)  # UnknownTaskError: exit 2 with its one line
    backend = args.backend or DEFAULT_BACKEND
    if backend not in BACKENDS:
        raise UsageError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
    try:
        body_list = [B.resolve_body(b) for b in bodies]
    except B.InvalidBodyError as exc:
        raise UsageError(f"invalid body: {exc}") from None
    if args.controller == "random":
        kind = args.kind or "global_fc"
        params = init_params(kind, np.random.default_rng(args.seed))
    else:
        kind, params, _ = load_controller(args.controller)
        if args.kind is not None and args.kind != kind:
            raise UsageError(
                f"--kind {args.kind} conflicts with {args.controller}, which holds a {kind} "
                "controller (--kind is for --controller random)"
            )
    return task, backend, body_list, kind, params


def _evaluate(args: argparse.Namespace) -> int:
    import numpy as np

    from morphdistill import bodies as B
    from morphdistill.errors import UsageError
    from morphdistill.evaluation import evaluate, make_executor
    from morphdistill.evaluation.executors import ExecutorError
    from morphdistill.validation import max_decisions_arg

    if args.repeats < 1:
        raise UsageError(f"--repeats must be >= 1; got {args.repeats}")
    from morphdistill.validation import MAX_EPISODES_PER_CALL

    if len(args.body) * args.repeats > MAX_EPISODES_PER_CALL:
        raise UsageError(
            f"--body x --repeats must be <= {MAX_EPISODES_PER_CALL:,} episodes; got "
            f"{len(args.body)} x {args.repeats:,}; give fewer repeats"
        )
    task, backend, body_list, kind, params = resolve_common(args, args.body)
    try:
        ex = make_executor(
            args.executor,
            workers=args.workers,
            address=args.address,
            timeout=args.timeout,
            connect_timeout=args.connect_timeout,
        )
    except ExecutorError as exc:
        raise UsageError(str(exc)) from None
    try:
        res = evaluate(
            task,
            body_list,
            np.tile(params, (len(body_list), 1)),
            kind=kind,
            repeats=args.repeats,
            seed=args.seed,
            executor=ex,
            backend=backend,
            max_decisions=max_decisions_arg(args.max_decisions),
        )
    except ExecutorError as exc:
        raise UsageError(str(exc)) from None
    finally:
        ex.close()
    rows = []
    for i, spec in enumerate(args.body):
        rows.append(
            {
                "body": B.format_body(body_list[i]),
                "name": spec,
                "fitness": None if np.isnan(res.fitness[i]) else float(res.fitness[i]),
                "returns": [None if np.isnan(v) else float(v) for v in res.returns[i]],
                "decisions": res.decisions[i].tolist(),
                "reached_goal": res.reached_goal[i].tolist(),
                "unstable": res.unstable[i].tolist(),
                "error": res.errors[i],
            }
        )
    if args.json:
        json.dump(
            {
                "task": task.task_id,
                "controller": args.controller,
                "kind": kind,
                "seed": args.seed,
                "repeats": args.repeats,
                "backend": backend,
                "env_steps": res.env_steps,
                "results": rows,
            },
            sys.stdout,
            indent=2,
        )
        print()
    else:
        for r in rows:
            if r["error"]:
                print(f"{r['name']}: failed: {r['error']}")
                continue
            rets = " ".join(f"{v:.4f}" for v in r["returns"])
            print(f"{r['name']}: fitness {r['fitness']:.4f}  (returns: {rets})")
    return 1 if any(r["error"] for r in rows) else 0
