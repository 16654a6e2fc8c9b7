"""Stages several studies share (the map, the students) and the helpers their summaries use."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill.experiments import plan as P
from morphdistill.experiments.framework import Context, Stage, student_name
from morphdistill.fileio import atomic_write_text
from morphdistill.options import flag

# explore / evolve and distill config keys with a command-line flag of the same name
# (commands.txt shows them as flags; the rest as --config keys)
_SEARCH_FLAGS = (
    "generations",
    "repeats",
    "max_decisions",
    "checkpoint_every",
    "seed",
    "backend",
    "n_random",
    "joint",
    "init_params",
)
_DISTILL_FLAGS = (
    "teachers",
    "model",
    "steps",
    "episodes",
    "seed",
    "max_decisions",
    "val_every",
    "checkpoint_every",
    "backend",
    "recipe",
)


def _flags(values: dict[str, Any], flags: tuple[str, ...]) -> tuple[list[str], dict[str, Any]]:
    """(command-line flags, the keys that have no flag)."""
    out, rest = [], {}
    for k, v in values.items():
        if k == "bodies":
            out += [f"--body {b}" for b in v]
        elif k in flags:
            out.append(f"{flag(k)} {v}")
        else:
            rest[k] = v
    return out, rest


def search_command(ctx: Context, kind: str, folder: Path, overrides: dict[str, Any]) -> str:
    """The `morphdistill explore|evolve` line that makes the same run as `ctx.explore/evolve`."""
    flags, rest = _flags(overrides, _SEARCH_FLAGS)
    extra = f" --config <{', '.join(f'{k} = {v!r}' for k, v in rest.items())}>" if rest else ""
    return (
        f"morphdistill {kind} --task {ctx.task} --preset paper {' '.join(flags)}{extra} "
        f"--out {ctx.rel(folder)}"
    )


def distill_commands(
    ctx: Context, folder: Path, map_run: Path, overrides: dict[str, Any]
) -> tuple[str, ...]:
    """The `morphdistill distill` and `assess` lines of `ctx.distill`."""
    ov = {k: v for k, v in overrides.items() if k != "assess_runs"}
    flags, rest = _flags(ov, _DISTILL_FLAGS)
    extra = f" --config <{', '.join(f'{k} = {v!r}' for k, v in rest.items())}>" if rest else ""
    runs = overrides.get("assess_runs")
    return (
        f"morphdistill distill --map {ctx.rel(map_run)} --preset paper {' '.join(flags)}{extra} "
        f"--out {ctx.rel(folder)}",
        f"morphdistill assess {ctx.rel(folder)}" + (f" --runs {runs}" if runs else ""),
    )


def map_overrides(ctx: Context) -> dict[str, Any]:
    """The shared map's explore config keys (preset paper + [<preset>.map] + the run's seed)."""
    return {**ctx.settings("map"), "seed": ctx.seed}


def map_stage(ctx: Context) -> Stage:
    """The shared MAP-Elites run RUN/map."""
    ov = map_overrides(ctx)
    cost = P.search_s(
        ctx.task, ov.get("generations", 1), ov.get("repeats", 5), ov.get("max_decisions")
    )

    def run(c: Context) -> dict[str, Any]:
        from morphdistill.search.archive_view import load_run_state, read_metrics

        if c.external_map is None:
            c.explore(c.map_dir, ov)
        gen = int(load_run_state(c.map_dir)[2]["generation"])
        rows = [r for r in read_metrics(c.map_dir) if r.get("generation", 0) <= gen]
        last = rows[-1] if rows else {}
        keys = ("filled", "max_fitness", "mean_fitness")
        return {"generation": gen, **{k: last.get(k) for k in keys}}

    if ctx.external_map is not None:
        return Stage("map", run, cost=1.0, commands=(f"# map: the existing run {ctx.map_dir}",))
    return Stage("map", run, cost=cost, commands=(search_command(ctx, "explore", ctx.map_dir, ov),))


def distill_overrides(
    ctx: Context, spec: str, model: str, extra: dict[str, Any] | None = None
) -> dict[str, Any]:
    """A shared student's distill config keys: [<preset>.distill], then [<preset>.distill_<model>]
    (e.g. fewer steps for the slow Global Tx), then teachers, model, seed and `extra`."""
    extra = extra or {}
    ov = {
        **ctx.settings("distill"),
        **ctx.settings(f"distill_{model}"),
        "teachers": spec,
        "model": model,
        "seed": ctx.seed,
        **extra,
    }
    if "recipe" in extra and "model" not in extra:
        del ov["model"]  # a named recipe brings its own student model
    return ov


def recordings_dir(ctx: Context) -> Path:
    """The shared store of teacher recordings (`distill.recordings`): every student of the run
    that has a teacher with the same episodes, seed and episode length reuses its recording."""
    return ctx.root / "recordings"


def student_cost(ctx: Context, ov: dict[str, Any], n_teachers: int) -> float:
    """Projected seconds of a distill stage with overrides `ov` (experiments.plan)."""
    from morphdistill.configs import load_config
    from morphdistill.distill.config import DistillConfig

    keys = {k: v for k, v in ov.items() if k not in ("assess_runs", "recipe", "teachers")}
    cfg = load_config(DistillConfig, "paper", None, {**keys, "recipe": ov.get("recipe")})
    # the run's students share one store of recordings: count a teacher's recording once (the
    # largest selection so far stands for the union; top-k selections are nested)
    key = f"{cfg.episodes}/{cfg.max_decisions}/{cfg.seed}"
    done = ctx.recorded.get(key, 0)
    ctx.recorded[key] = max(done, n_teachers)
    n_new = max(0, n_teachers - done)
    return P.student_s(ctx.task, cfg, n_teachers, int(ov.get("assess_runs") or 10), n_new)


def student_stage(
    ctx: Context,
    spec: str,
    model: str,
    name: str | None = None,
    extra: dict[str, Any] | None = None,
) -> Stage:
    """The shared student RUN/students/<name>: distill `spec` of the map into `model`, assess it.

    `extra` adds distill config keys (e.g. a remedy); give such a student its own `name`.
    """
    name = name or student_name(spec, model)
    folder = ctx.student_dir(name)
    ov = distill_overrides(ctx, spec, model, extra)
    cost = student_cost(ctx, ov, P.n_teachers(ctx, spec))
    store = recordings_dir(ctx)

    def run(c: Context) -> dict[str, Any]:
        doc = c.distill(folder, c.map_dir, ov, recordings=store)
        return {"n_teachers": doc["n_teachers"], **doc["summary"]}

    cmd = distill_commands(ctx, folder, ctx.map_dir, ov)
    # the recordings store is a cache (a missing recording is made), not an input
    return Stage(
        f"students/{name}",
        run,
        cost=cost,
        commands=(f"{cmd[0]} --recordings {ctx.rel(store)}", cmd[1]),
        needs=("map",),
        trains=True,
    )


# ---- summaries --------------------------------------------------------------------------------


def read_assessment(folder: Path) -> dict[str, Any]:
    """A student's assessment.json."""
    return json.loads((Path(folder) / "assessment.json").read_text())


def assessment_arrays(doc: dict[str, Any]) -> dict[str, np.ndarray]:
    """Per-body arrays of an assessment document: student/teacher fitness (T,), returns (T, R),
    cells (T, 2), map fitness (T,), rank-sum verdicts (T,) str."""

    def arr(key: str) -> np.ndarray:
        return np.array([np.nan if b[key] is None else b[key] for b in doc["bodies"]], float)

    def rets(key: str) -> np.ndarray:
        return np.array(
            [[np.nan if x is None else x for x in b[key]] for b in doc["bodies"]], float
        )

    return {
        "student": arr("student_fitness"),
        "teacher": arr("teacher_fitness"),
        "student_returns": rets("student_returns"),
        "teacher_returns": rets("teacher_returns"),
        "map_fitness": arr("map_fitness"),
        "cells": np.array([b["cell"] for b in doc["bodies"]], np.int64).reshape(-1, 2),
        "verdict": np.array([b["verdict"] for b in doc["bodies"]]),
        "body": np.array([b["body"] for b in doc["bodies"]]),
    }


def fmt(v: Any, digits: int = 6) -> str:
    """A table cell: floats with `digits` significant digits, NaN/None empty."""
    if v is None:
        return ""
    if isinstance(v, float | np.floating):
        v = float(v)
        return "" if not np.isfinite(v) else f"{v:.{digits}g}"
    return str(v)


def write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> Path:
    """A CSV table, atomically; floats with 6 significant digits."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([fmt(v) for v in r])
    return atomic_write_text(path, buf.getvalue())


def student_comparison(doc: dict[str, Any], label: str) -> dict[str, Any]:
    """The paper's statistics of one assessed student: relative performance (paper ratio or the
    named fallback), t-test vs 1, signed-rank of student - teacher, rank-sum verdict counts."""
    from morphdistill import stats as S

    a = assessment_arrays(doc)
    rel = S.relative_performance(a["student"], a["teacher"])
    t = S.ttest_1samp(rel.values, 1.0, name=f"{label}: ratio vs 1")
    w = S.signed_rank(a["student"], a["teacher"], name=f"{label}: student - teacher")
    v = list(a["verdict"])
    return {
        "arrays": a,
        "rel": rel,
        "ttest": t,
        "signed_rank": w,
        "match": v.count("match"),
        "worse": v.count("worse"),
        "better": v.count("better"),
        "failed": v.count("failed"),
        "n": len(v),
    }


def plt():
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as pyplot

    return pyplot


def save(fig: Any, path: Path) -> str:
    """Save a figure atomically, close it; returns the path relative to its study folder."""
    from morphdistill.fileio import save_figure

    path.parent.mkdir(parents=True, exist_ok=True)
    for ax in fig.axes:  # plain tick labels: no "+1" offset above the axis
        try:
            ax.ticklabel_format(axis="y", useOffset=False)
        except AttributeError:  # an axis without a scalar formatter (e.g. a colour bar's)
            pass
    fig.tight_layout()
    save_figure(fig, path)
    plt().close(fig)
    return f"{path.parent.name}/{path.name}"


def strip_plot(ax: Any, cmp: dict[str, Any], title: str) -> None:
    """Per body (teacher fitness, best left): each student run relative to the teacher's mean,
    coloured by the teacher's fitness; the body's mean an x; dashed line at 1 (paper Fig. 6
    right)."""
    from morphdistill import stats as S

    a = cmp["arrays"]
    order = np.argsort(-a["teacher"], kind="stable")
    rel = cmp["rel"]
    t = a["teacher"][order]
    runs = a["student_returns"][order]
    per_run = (
        S.paper_ratio(runs, t[:, None])
        if rel.kind == "paper"
        else S.shifted_ratio(runs, t[:, None], rel.offset)
    )
    x = np.repeat(np.arange(len(t))[:, None], runs.shape[1], axis=1)
    sc = ax.scatter(x.ravel(), per_run.ravel(), c=np.repeat(t, runs.shape[1]), s=8, cmap="viridis")
    ax.scatter(np.arange(len(t)), rel.values[order], marker="x", c="k", s=25)
    ax.axhline(1.0, ls=":", c="k", lw=1)
    ax.set_xlabel("teacher body (best teacher left)")
    ax.set_ylabel("relative performance" + (" (shifted)" if rel.kind == "shifted" else ""))
    ax.set_title(title, fontsize=9)
    ax.figure.colorbar(sc, ax=ax, label="teacher fitness")


def map_plot(ax: Any, map_run: Path, marked: np.ndarray | None = None, title: str = "") -> None:
    """The map's fitness heatmap (voxels x active), `marked` (K, 2) cells with an x."""
    from morphdistill.distill.teachers import load_map
    from morphdistill.search.plots import fitness_grid

    el = load_map(map_run)
    grid = fitness_grid(el.cells[:, 0], el.cells[:, 1], el.fitness)
    im = ax.imshow(grid, origin="lower", extent=(0.5, 25.5, 0.5, 25.5), cmap="viridis")
    ax.figure.colorbar(im, ax=ax, label="fitness")
    if marked is not None and len(marked):
        ax.scatter(marked[:, 0], marked[:, 1], marker="x", c="r", s=20)
    ax.set_xlabel("voxels")
    ax.set_ylabel("active voxels")
    ax.set_title(title, fontsize=9)


def comparison_rows(name: str, cmp: dict[str, Any]) -> list[list[Any]]:
    """Per-body rows of a student table."""
    a = cmp["arrays"]
    return [
        [
            name,
            a["body"][i],
            int(a["cells"][i, 0]),
            int(a["cells"][i, 1]),
            a["teacher"][i],
            a["student"][i],
            cmp["rel"].values[i],
            a["verdict"][i],
        ]
        for i in range(cmp["n"])
    ]


COMPARISON_HEADER = [
    "student",
    "body",
    "voxels",
    "active",
    "teacher_fitness",
    "student_fitness",
    "relative_performance",
    "ranksum_verdict",
]


def counts_text(cmp: dict[str, Any]) -> str:
    return f"{cmp['match']} / {cmp['worse']} / {cmp['better']}"


def standing_still(ctx: Context, max_decisions: int | None = None) -> float:
    """The standing-still return of the run's task: its penalty (-0.05) for each decision of an
    episode of `max_decisions` (default: the students' episodes; 0 or None: the task's 100)."""
    from morphdistill.sim import get_task

    task = get_task(ctx.task)
    if max_decisions is None:
        max_decisions = ctx.settings("distill").get("max_decisions")
    return -task.decision_penalty * (max_decisions or task.max_decisions)
