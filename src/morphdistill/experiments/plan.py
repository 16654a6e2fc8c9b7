"""What a study run will cost, before anything runs: `morphdistill reproduce --plan`.

Every stage's `cost` is its projected wall time in seconds on the machine that measured the unit
costs (`presets/unit_costs.toml`, written by `benchmarks/study_costs.py --write`): episodes,
Adam steps and TD3 transitions counted from the preset's settings, times the measured seconds of
one. Counts that depend on a map that does not exist yet are estimated: the map's cells from its
generations (`expected_cells`, fitted to maps grown here), unseen bodies at the paper's 357 / 30
per pair. The plan is an estimate; `stages.jsonl` records what each stage really took.

With `--workers N` it also projects the wall time of the run on N workers: every stage a task on
one worker (one core) that takes its CPU seconds, started as soon as the stages it needs
(`Stage.needs`) have finished and a worker is free (`schedule`).
"""

from __future__ import annotations

import functools
import heapq
import math
import tomllib
from collections.abc import Mapping, Sequence
from importlib import resources
from typing import Any

UNIT_COSTS_FILE = "unit_costs.toml"
UNSEEN_PER_PAIR = 357 / 30  # the paper's unseen bodies per elite pair
PAPER_CELLS = 296
CELLS_TAU = 126.0  # generations: filled cells ~ 296 (1 - exp(-(g + 8) / tau)), fitted here


@functools.cache
def unit_costs() -> dict[str, dict[str, Any]]:
    """The packaged unit costs (seconds), by section."""
    text = (resources.files("morphdistill") / "presets" / UNIT_COSTS_FILE).read_text()
    return tomllib.loads(text)


def episode_s(task: str, kind: str = "global_fc", max_decisions: int | None = None) -> float:
    """Seconds of one episode of `kind` on `task` (`max_decisions` 0/None: the task's 100)."""
    from morphdistill.sim import get_task

    env = "bridgewalker" if "bridge" in get_task(task).env_id.lower() else "walker"
    ep = unit_costs()["episode"]
    base = kind if kind in ("global_tx", "modular_fc") else "global_fc"
    return float(ep[f"{env}_{base}"]) * (max_decisions or 100) / 100


def train_step_s(model: str, dtype: str) -> float:
    """Seconds of one Adam step (batch 128); an unmeasured model is costed as its closest."""
    tr = unit_costs()["train"]
    key = f"{model}_{dtype}"
    if key in tr:
        return float(tr[key])
    family = "global_tx" if "tx" in model else "modular_fc" if "modular" in model else "global_fc"
    return float(tr.get(f"{family}_{dtype}", tr[f"{family}_float64"]))


def td3_transition_s() -> float:
    return float(unit_costs()["td3"]["transition"])


def stage_overhead_s() -> float:
    return float(unit_costs()["stage"]["overhead"])


def expected_cells(generations: int) -> int:
    """Filled cells of a map after `generations` (an estimate: fitted to maps grown here)."""
    return round(PAPER_CELLS * (1.0 - math.exp(-(generations + 8) / CELLS_TAU)))


def search_s(task: str, generations: int, repeats: int, md: int | None, n_bodies: int = 1) -> float:
    """A MAP-Elites or AFPO run: 16 new individuals (+1 random newcomer for AFPO, counted for
    both) per generation, `repeats` episodes each, on every body."""
    return generations * 17 * repeats * n_bodies * episode_s(task, "global_fc", md)


def student_s(
    task: str, cfg: Any, n_teachers: int, assess_runs: int, n_recorded: int | None = None
) -> float:
    """One distill stage: record the teachers, train, run DAgger rounds, assess.

    `cfg` is the resolved DistillConfig; `n_recorded` the teachers this stage records itself
    (default all: students of a run share one store of recordings, so later ones record fewer)."""
    md = cfg.max_decisions or None
    n_rec = n_teachers if n_recorded is None else n_recorded
    record = n_rec * cfg.episodes * episode_s(task, "global_fc", md)
    train = cfg.steps * train_step_s(cfg.model, cfg.dtype)
    if cfg.dagger_iters:
        # the bodies between teachers: about UNSEEN_PER_PAIR a pair (as the unseen study's)
        bodies = {
            "teachers": n_teachers,
            "between": UNSEEN_PER_PAIR * cfg.dagger_pairs,
            "both": n_teachers + UNSEEN_PER_PAIR * cfg.dagger_pairs,
        }[cfg.dagger_bodies]
        ep = cfg.dagger_episodes * bodies * episode_s(task, cfg.model, md)
        train += cfg.dagger_iters * cfg.dagger_steps * train_step_s(cfg.model, cfg.dtype)
        record += cfg.dagger_iters * ep
    if cfg.augment:
        record += cfg.augment * n_teachers * cfg.augment_episodes * episode_s(task, "global_fc", md)
    per_body = episode_s(task, cfg.model, md) + episode_s(task, "global_fc", md)
    return record + train + n_teachers * assess_runs * per_body


def td3_s(
    steps_per_body: int,
    n_bodies: int,
    eval_every: int,
    eval_episodes: int,
    task: str,
    md: int | None,
) -> float:
    """A TD3 run with a per-body budget: transitions, then its evaluations."""
    evals = (steps_per_body // max(eval_every, 1) + 1) * eval_episodes * n_bodies
    return steps_per_body * n_bodies * td3_transition_s() + evals * episode_s(task, "global_fc", md)


def map_cells(ctx: Any) -> int:
    """The shared map's filled cells: counted if the map has a checkpoint, else estimated. Read
    once per run context (every student stage asks; the map is not read again for each)."""
    if ctx.planned_cells is None:
        from morphdistill.runs import CKPT_DIR
        from morphdistill.search.checkpoint import list_checkpoints

        if list_checkpoints(ctx.map_dir / CKPT_DIR):
            from morphdistill.distill.teachers import load_map

            ctx.planned_cells = len(load_map(ctx.map_dir))
        else:
            ctx.planned_cells = expected_cells(int(ctx.settings("map").get("generations", 20_000)))
    return ctx.planned_cells


def n_teachers(ctx: Any, spec: str) -> int:
    """How many teachers a selection (`top:P%`, `spread:N`, `best:N`, `all`) takes of the map."""
    cells = map_cells(ctx)
    s = spec.strip()
    if s == "all":
        return cells
    kind, _, arg = s.partition(":")
    if kind == "top":
        return max(1, math.floor(cells * float(arg.rstrip("%")) / 100))
    return min(cells, int(arg))


def plan_rows(ctx: Any) -> list[dict[str, Any]]:
    """One row per stage of the run's studies: {"study", "stage", "seconds", "needs", "part_of"}
    (seconds with the overhead; needs the stage names it reads; part_of the stage it is a shard
    of, or ""), in run order; stages shared by studies count once, under the first study that
    needs them.

    Raises:
        StudyError: the stages' graph has an unknown need or a cycle (`stage_order`).
    """
    from morphdistill.experiments.framework import _finish_stage, stage_order, study_module

    seen: set[str] = set()
    rows = []
    for name in ctx.studies:
        mod = study_module(name)
        own = list(mod.stages(ctx))
        for s in [*own, _finish_stage(mod, own, [])]:
            if s.name in seen:
                continue
            seen.add(s.name)
            rows.append(
                {
                    "study": name,
                    "stage": s.name,
                    "seconds": s.cost + stage_overhead_s(),
                    "needs": list(s.needs),
                    "part_of": s.part_of,
                }
            )
    stage_order({r["stage"]: r["needs"] for r in rows})  # checked as a run checks it
    return rows


def make_plan(
    studies: list[str],
    *,
    kind: str = "reproduce",
    preset: str = "smoke",
    task: str = "walker",
    seed: int = 0,
    map_run: str | None = None,
    remedies: tuple[str, ...] = (),
) -> list[dict[str, Any]]:
    """`plan_rows` of a run that is not made: nothing is written."""
    from pathlib import Path

    from morphdistill.experiments.framework import (
        Context,
        _check_map,
        load_settings,
        study_module,
        with_remedies,
    )

    for s in studies:
        study_module(s)
    if map_run is not None:  # a finished explore run of the task, as a real run requires
        map_run, task = _check_map(Path(map_run), task)
    settings = with_remedies(load_settings(preset), remedies)
    ctx = Context(Path("RUN"), kind, tuple(studies), preset, task, seed, settings)
    if map_run is not None:
        ctx.external_map = Path(map_run)
    return plan_rows(ctx)


def _graph(
    costs: Mapping[str, float], needs: Mapping[str, Sequence[str]]
) -> tuple[list[str], dict[str, list[str]], dict[str, float]]:
    """(a checked topological order, stage -> the stages that need it, stage -> the longest path
    from its start to the end of the run, its own cost included)."""
    from morphdistill.experiments.framework import StudyError, remaining_path, stage_order

    if set(costs) != set(needs):
        odd = sorted(set(costs) ^ set(needs))
        raise StudyError(f"costs and needs must name the same stages; only one names {odd}")
    order = stage_order(needs)
    users: dict[str, list[str]] = {n: [] for n in order}
    for n in order:
        for w in dict.fromkeys(needs[n]):
            users[w].append(n)
    return order, users, remaining_path(costs, needs)


def critical_path(
    costs: Mapping[str, float], needs: Mapping[str, Sequence[str]]
) -> tuple[float, list[str]]:
    """The longest chain of stages, each needing the one before: (its summed cost, its stages).
    No number of workers runs the graph in less time.

    Args:
        costs: stage -> its cost (any unit, >= 0), in serial order.
        needs: stage -> the stages it needs (`Stage.needs`).
    """
    order, users, tail = _graph(costs, needs)
    if not order:
        return 0.0, []
    index = {n: i for i, n in enumerate(order)}
    n = max(order, key=lambda x: (tail[x], -index[x]))
    chain = [n]
    while users[n]:
        n = max(users[n], key=lambda x: (tail[x], -index[x]))
        chain.append(n)
    return tail[chain[0]], chain


def schedule(
    costs: Mapping[str, float], needs: Mapping[str, Sequence[str]], workers: int
) -> dict[str, tuple[float, float]]:
    """List scheduling of a stage graph on `workers` identical workers.

    A stage runs on one worker for its cost, from the moment every stage it needs has finished and
    a worker is free; of the stages ready at once, the one with the longest path to the end of the
    run goes first (ties: the serial order). The makespan is the largest finish.

    Args:
        costs: stage -> its cost (any unit, >= 0), in serial order.
        needs: stage -> the stages it needs (`Stage.needs`).
        workers: how many stages may run at the same time, >= 1.

    Returns:
        stage -> (start, finish), in the unit of `costs`.

    Raises:
        StudyError: workers < 1; an unknown need or a cycle.
    """
    from morphdistill.experiments.framework import StudyError

    if not isinstance(workers, int) or workers < 1:
        raise StudyError(f"workers must be an integer >= 1; got {workers!r}")
    order, users, tail = _graph(costs, needs)
    index = {n: i for i, n in enumerate(costs)}
    waiting = {n: len(set(needs[n])) for n in order}
    ready = [(-tail[n], index[n], n) for n in order if waiting[n] == 0]
    heapq.heapify(ready)
    running: list[tuple[float, int, str]] = []  # (finish, index, stage)
    out: dict[str, tuple[float, float]] = {}
    t, free = 0.0, workers
    while ready or running:
        while free and ready:
            _, i, n = heapq.heappop(ready)
            out[n] = (t, t + float(costs[n]))
            heapq.heappush(running, (out[n][1], i, n))
            free -= 1
        t = running[0][0]
        while running and running[0][0] <= t:  # every stage that ends now frees its worker
            _, _, n = heapq.heappop(running)
            free += 1
            for u in users[n]:
                waiting[u] -= 1
                if waiting[u] == 0:
                    heapq.heappush(ready, (-tail[u], index[u], u))
    return out


def projection(rows: list[dict[str, Any]], workers: int) -> dict[str, Any]:
    """The plan on `workers` one-core workers: every stage on one worker for its CPU seconds
    (its projected seconds x the measuring machine's cores), scheduled by `schedule`.

    Returns:
        {"workers", "wall_s" (the makespan), "studies" (study -> seconds until its last stage
        ends), "critical_s", "critical" (its stages), "bound_s" (CPU seconds / workers)}.
    """
    cores = int(unit_costs()["machine"]["cores"])
    costs = {r["stage"]: r["seconds"] * cores for r in rows}
    needs = {r["stage"]: r.get("needs", []) for r in rows}
    times = schedule(costs, needs, workers)
    studies: dict[str, float] = {}
    for r in rows:
        studies[r["study"]] = max(studies.get(r["study"], 0.0), times[r["stage"]][1])
    crit_s, crit = critical_path(costs, needs)
    return {
        "workers": workers,
        "wall_s": max((f for _, f in times.values()), default=0.0),
        "studies": studies,
        "critical_s": crit_s,
        "critical": crit,
        "bound_s": sum(costs.values()) / workers,
    }


def _fmt_h(seconds: float) -> str:
    h = seconds / 3600
    return f"{h:.2f} h" if h >= 0.1 else f"{seconds / 60:.1f} min"


def _stage_lines(rows: list[dict[str, Any]]) -> list[tuple[str, list[dict[str, Any]]]]:
    """The plan's lines of one study: (label, rows) per stage; consecutive shards of one stage
    (rows of one `part_of`) make one line, labelled `<whole>/<first>..<last>`."""
    out: list[tuple[str, list[dict[str, Any]]]] = []
    for r in rows:
        whole = r.get("part_of", "")
        if whole and out and out[-1][1][-1].get("part_of") == whole:
            out[-1][1].append(r)
        else:
            out.append((r["stage"], [r]))
    for j, (name, group) in enumerate(out):
        if len(group) > 1:
            whole = group[0]["part_of"]
            last = group[-1]["stage"].removeprefix(whole + "/")
            out[j] = (f"{name}..{last}", group)
    return out


def format_plan(
    rows: list[dict[str, Any]], preset: str, task: str, workers: int | None = None
) -> str:
    """The plan as text: per study its stages, then per study and in total the projected time on
    the measuring machine and its CPU hours (time x cores); with `workers`, then per study and in
    total the projected wall time on that many one-core workers (`projection`)."""
    costs = unit_costs()["machine"]
    cores = int(costs["cores"])
    out = [
        f"plan: preset {preset}, task {task}; projected on the {cores}-core machine that measured "
        f"the unit costs ({costs['measured']}, `{costs['command']}`)",
    ]
    totals: dict[str, float] = {}
    for r in rows:
        totals[r["study"]] = totals.get(r["study"], 0.0) + r["seconds"]
    for study, total in totals.items():
        out.append(f"  {study}: {_fmt_h(total)} ({total * cores / 3600:.4g} CPU h)")
        for name, group in _stage_lines([r for r in rows if r["study"] == study]):
            seconds = sum(r["seconds"] for r in group)
            many = f"  ({len(group)} stages)" if len(group) > 1 else ""
            out.append(f"    {name:48s} {_fmt_h(seconds):>10s}{many}")
    total = sum(totals.values())
    out.append(f"  total: {_fmt_h(total)} on {cores} cores ({total * cores / 3600:.4g} CPU h)")
    out.append(
        f"  (on {cores} cores means every episode batch spread over them: run with --executor "
        f"process --workers {cores}; the default serial executor uses one core and takes about "
        f"{cores}x as long; docs/reproduction.md sets the plan beside measured runs)"
    )
    if workers is not None:
        pr = projection(rows, workers)
        out.append(
            f"on {workers} workers (one core each; a stage runs on one worker for its CPU time, "
            "once the stages it needs are done, the longest remaining path first):"
        )
        for study, end in pr["studies"].items():
            out.append(f"  {study}: done after {_fmt_h(end)}")
        out.append(
            f"  total: {_fmt_h(pr['wall_s'])} (critical path {_fmt_h(pr['critical_s'])}: "
            f"{' -> '.join(pr['critical'])}; CPU time / workers {_fmt_h(pr['bound_s'])})"
        )
    return "\n".join(out)
