"""Study `finetune` (the paper's Fig. 12): is the distilled controller a better start for AFPO?

For each of `bodies` unseen bodies (those of the `unseen` study, evenly spread over its list; 0 =
all of them, the paper's 357) and each task (Walker, and BridgeWalker: transfer to a task the
controllers never saw), two AFPO runs finetune a controller on that one body, exactly as
`morphdistill evolve --body B --init-params C` does (every initial individual and every newcomer
starts from C):

* from the Global FC distilled from the full map (`RUN/students/full_global_fc/student.npz`);
* from the controller of the closest map body (the baseline; same architecture).

Both runs of a (body, task) share their seed. Speed is read from each run's best-so-far fitness
per generation, `best(g)` (metrics.jsonl `best_ever`; g = 0 is the initial population), two ways:

* **the paper's metric** (the verdict's): generations until a run reaches q of "its respective
  final performance", the first g with best(g) >= q * best(G-1), for q = 0.90, 0.95, 0.99. It is
  a fraction of a positive number only: a run whose final fitness is not positive (fitness is
  -0.05 per decision until a robot walks far enough) has no such g, and is left out (the page
  counts them);
* **ours, beside it**: the first g with best(g) - best(0) >= q * (best(G-1) - best(0)), the
  fraction of the run's own improvement from its starting champion, defined for every run (a run
  that never improves reaches it at g = 0). It takes away the credit a good start earns, so it
  is never the headline.

The two starts are compared per task and q with the Wilcoxon rank-sum test (paper), and their
final fitness too.

The runs of a task are split into stages a cluster shares: `finetune/<task>/shard-<k>` runs both
starts on `bodies_per_stage` bodies (`[<preset>.finetune]`, default 1: a body on BridgeWalker is
about 4.7 CPU hours at the paper preset), and `finetune/<task>` gathers them: it needs every
shard, finds every run finished and is what `finetune/study` names (so a run folder made when
`finetune/<task>` did all the work itself resumes as it is). `bodies_per_stage = 0` keeps that
one stage per task. The tables do not depend on the split.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill.experiments import verdicts as V
from morphdistill.experiments.framework import Context, Stage, StudyError, student_name
from morphdistill.experiments.shared import map_stage, student_stage
from morphdistill.experiments.unseen_study import bodies_stage, read_bodies
from morphdistill.fileio import atomic_write_text

NAME = "finetune"
FIGURES = (12,)
QUANTILES = (0.90, 0.95, 0.99)
INITS = ("student", "closest")
INIT_LABEL = {"student": "distilled Global FC", "closest": "closest map controller"}
STUDENT = student_name("top:100%", "global_fc")
BODIES_PER_STAGE = 1  # a BridgeWalker body at the paper preset: ~4.7 CPU h, a worker's share


def generations_to_fraction(best: Any, q: float) -> float:
    """First generation g at which a run has made `q` of its total improvement.

    Args:
        best: (G,) best-so-far fitness per generation, best[0] the initial population's.
        q: fraction in [0, 1].

    Returns:
        g as a float (0 for a run that never improves); NaN if any value is missing.
    """
    b = _best_so_far(best, q)
    if b is None:
        return math.nan
    gain = b - b[0]
    return float(np.argmax(gain >= q * gain[-1]))


def _best_so_far(best: Any, q: float) -> np.ndarray | None:
    """(G,) running maximum of `best` (a noisy max never counts as a loss); None if a value is
    missing. Checks the arguments of both speed metrics."""
    b = np.asarray(best, dtype=np.float64)
    if b.ndim != 1 or len(b) == 0:
        raise ValueError(f"best must be a non-empty 1-d array; got shape {b.shape}")
    if not 0.0 <= q <= 1.0:
        raise ValueError(f"q must be in [0, 1]; got {q}")
    if not np.all(np.isfinite(b)):
        return None
    return np.maximum.accumulate(b)


def generations_to_final(best: Any, q: float) -> float:
    """The paper's metric: first generation g with best(g) >= q * best(final).

    Args:
        best: (G,) best-so-far fitness per generation, best[0] the initial population's.
        q: fraction in [0, 1].

    Returns:
        g as a float; NaN if the final best is not positive (the fraction of a negative fitness
        is no target) or any value is missing.
    """
    b = _best_so_far(best, q)
    if b is None or not b[-1] > 0:
        return math.nan
    return float(np.argmax(b >= q * b[-1]))


def settings(ctx: Context) -> dict[str, Any]:
    """[<preset>.finetune]: bodies (0 = all), generations, repeats, tasks: what the results
    depend on (study.json's configs). The stages' split is `stage_bodies`."""
    s = {
        "bodies": 0,
        "generations": 300,
        "repeats": 5,
        "tasks": ["walker", "bridgewalker"],
        **ctx.settings("finetune"),
    }
    s.pop("bodies_per_stage", None)
    return s


def stage_bodies(ctx: Context) -> int:
    """[<preset>.finetune] bodies_per_stage: bodies per shard stage (0 = one stage per task).

    Raises:
        StudyError: not an integer >= 0.
    """
    v = ctx.settings("finetune").get("bodies_per_stage", BODIES_PER_STAGE)
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise StudyError(
            f"[{ctx.preset}.finetune] bodies_per_stage must be an integer >= 0 (0 = one stage "
            f"per task); got {v!r}"
        )
    return v


def expected_bodies(ctx: Context) -> int:
    """The bodies finetuned, as known before the unseen bodies exist: `bodies`, or for 0 (all)
    the paper's 357 per 30 elite pairs (`plan.UNSEEN_PER_PAIR`)."""
    from morphdistill.experiments import plan as P

    pairs = int({"pairs": 30, **ctx.settings("unseen")}["pairs"])
    return int(settings(ctx)["bodies"]) or round(P.UNSEEN_PER_PAIR * pairs)


def n_shards(ctx: Context) -> int:
    """Shard stages per task: ceil(expected bodies / bodies_per_stage); 0 for one stage per task.
    Fixed by the settings alone, so a run's stages are the same before and after its map."""
    per = stage_bodies(ctx)
    return 0 if per == 0 else -(-expected_bodies(ctx) // per)


def shard(items: Sequence[int], k: int, shards: int) -> list[int]:
    """Part `k` of `shards` contiguous parts of `items`, as even as they go (sizes differ by at
    most one; every item in exactly one part, in order)."""
    n = len(items)
    return list(items[k * n // shards : (k + 1) * n // shards])


def chosen_bodies(n_unseen: int, n: int) -> np.ndarray:
    """Indices of `n` unseen bodies evenly spread over the list (all for n = 0 or n >= total)."""
    if n <= 0 or n >= n_unseen:
        return np.arange(n_unseen)
    return np.unique(np.linspace(0, n_unseen - 1, n).round().astype(np.int64))


def run_seed(seed: int, body: int, task: int) -> int:
    """The AFPO seed of one (body, task): both starts share it."""
    return int(np.random.SeedSequence(seed, spawn_key=(12, body, task)).generate_state(1)[0])


def _data(ctx: Context) -> Path:
    return ctx.study_dir(NAME) / "data"


def run_folder(ctx: Context, task: str, body: int, init: str) -> Path:
    return ctx.study_dir(NAME) / "runs" / task / f"body{body:03d}_{init}"


def _map_options(ctx: Context) -> dict[str, Any]:
    from morphdistill.search.runner import read_run_config

    _, cfg = read_run_config(ctx.map_dir)
    return {"backend": cfg.backend, "max_decisions": cfg.max_decisions}


def inits_stage(ctx: Context) -> Stage:
    """The chosen bodies and each one's closest elite's controller as a controller file."""
    s = settings(ctx)

    def run(c: Context) -> dict[str, Any]:
        from morphdistill.controllers import save_controller
        from morphdistill.distill.teachers import load_map

        doc = read_bodies(c)
        idx = chosen_bodies(len(doc["bodies"]), int(s["bodies"]))
        elites = load_map(c.map_dir)
        out = _data(c) / "init"
        out.mkdir(parents=True, exist_ok=True)
        for i in idx:
            k = doc["bodies"][i]["closest"]
            save_controller(
                out / f"closest_{i:03d}.npz",
                "global_fc",
                elites.params[k],
                {"source": "closest map elite", "elite": int(k), "unseen_body": int(i)},
            )
        atomic_write_text(_data(c) / "chosen.json", json.dumps([int(i) for i in idx]))
        return {"bodies": len(idx)}

    return Stage(f"{NAME}/inits", run, cost=0.1, needs=("map", bodies_stage(ctx).name))


def read_chosen(ctx: Context) -> list[int]:
    return json.loads((_data(ctx) / "chosen.json").read_text())


def _overrides(ctx: Context, s: dict, body_text: str, init: Path, seed: int, task: str) -> dict:
    opts = _map_options(ctx)
    g = int(s["generations"])
    return {
        "task": task,
        "bodies": (body_text,),
        "init_params": str(init.resolve()),
        "generations": g,
        "repeats": int(s["repeats"]),
        "max_decisions": int(opts["max_decisions"]),
        "backend": opts["backend"],
        "seed": seed,
        "checkpoint_every": max(1, min(10, g)),
    }


def _evolve(ctx: Context, folder: Path, overrides: dict[str, Any]) -> None:
    """An AFPO run in `folder`, new or resumed (as `Context.evolve`, without the per-run PNGs)."""
    from morphdistill.configs import load_config
    from morphdistill.search.config import EvolveConfig
    from morphdistill.search.runner import BEST_CONTROLLER, run_search

    if (folder / BEST_CONTROLLER).is_file():  # finished
        return
    ex = ctx.search_executor()
    if ctx._fresh(folder):
        cfg = load_config(EvolveConfig, "paper", None, overrides)
        run_search("evolve", folder, cfg, progress=False, plots=False, **ex)
    else:
        run_search("evolve", folder, resume=True, progress=False, plots=False, **ex)


def _finetune(c: Context, task: str, t_index: int, bodies: Sequence[int]) -> dict[str, Any]:
    """Both starts on each of `bodies` (indices into the unseen list), on one task; each run
    resumes its own checkpoints, a finished one is left as it is."""
    s = settings(c)
    doc = read_bodies(c)
    student = c.student_dir(STUDENT) / "student.npz"
    for i in bodies:
        seed = run_seed(c.seed, i, t_index)
        body = doc["bodies"][i]["body"]
        for init in INITS:
            path = student if init == "student" else _data(c) / "init" / f"closest_{i:03d}.npz"
            _evolve(c, run_folder(c, task, i, init), _overrides(c, s, body, path, seed, task))
    return {"runs": 2 * len(bodies)}


def _body_cost(ctx: Context, task: str) -> float:
    """Projected seconds of both starts on one body (`plan.search_s`)."""
    from morphdistill.experiments import plan as P

    s = settings(ctx)
    md = ctx.settings("map").get("max_decisions")
    return 2 * P.search_s(task, int(s["generations"]), int(s["repeats"]), md)


def _task_needs(ctx: Context) -> tuple[str, ...]:
    return ("map", bodies_stage(ctx).name, f"{NAME}/inits", f"students/{STUDENT}")


def shard_stage(ctx: Context, task: str, t_index: int, k: int, shards: int) -> Stage:
    """Both starts on part `k` of `shards` of the chosen bodies (`shard`), on one task."""
    n = expected_bodies(ctx)
    cost = len(range(k * n // shards, (k + 1) * n // shards)) * _body_cost(ctx, task)

    def run(c: Context) -> dict[str, Any]:
        return _finetune(c, task, t_index, shard(read_chosen(c), k, shards))

    return Stage(
        f"{NAME}/{task}/shard-{k}", run, cost=cost, needs=_task_needs(ctx), part_of=f"{NAME}/{task}"
    )


def task_stage(ctx: Context, task: str, t_index: int, shards: int = 0) -> Stage:
    """Both starts on every chosen body, on one task. After its `shards` shard stages (which it
    needs) it finds every run finished and only gathers; with none it runs them all itself."""
    s = settings(ctx)
    cost = expected_bodies(ctx) * _body_cost(ctx, task) if shards == 0 else 0.0

    def run(c: Context) -> dict[str, Any]:
        return _finetune(c, task, t_index, read_chosen(c))

    cmd = (
        f"morphdistill evolve --task {task} --preset paper --body <unseen body> --init-params "
        f"{ctx.rel(ctx.student_dir(STUDENT) / 'student.npz')} | <closest elite controller> "
        f"--generations {s['generations']} --repeats {s['repeats']} --seed <per body> "
        f"--out {ctx.rel(ctx.study_dir(NAME) / 'runs' / task)}/body<i>_<start>",
    )
    parts = tuple(f"{NAME}/{task}/shard-{k}" for k in range(shards))
    return Stage(f"{NAME}/{task}", run, cost=cost, commands=cmd, needs=_task_needs(ctx) + parts)


def stages(ctx: Context) -> list[Stage]:
    s = settings(ctx)
    out = [map_stage(ctx), student_stage(ctx, "top:100%", "global_fc"), bodies_stage(ctx)]
    out.append(inits_stage(ctx))
    k = n_shards(ctx)
    for t_index, task in enumerate(s["tasks"]):
        out += [shard_stage(ctx, task, t_index, j, k) for j in range(k)]
        out.append(task_stage(ctx, task, t_index, k))
    return out


# ---- summary ------------------------------------------------------------------------------------
def read_curve(folder: Path) -> np.ndarray:
    """best_ever per generation of an evolve run."""
    from morphdistill.search.archive_view import read_metrics

    rows = read_metrics(folder)
    return np.array(
        [np.nan if r.get("best_ever") is None else r["best_ever"] for r in rows], np.float64
    )


def run_rows(ctx: Context, s: dict) -> list[dict[str, Any]]:
    doc = read_bodies(ctx)
    rows = []
    for task in s["tasks"]:
        for i in read_chosen(ctx):
            for init in INITS:
                curve = read_curve(run_folder(ctx, task, i, init))
                rows.append(
                    {
                        "task": task,
                        "body_index": i,
                        "body": doc["bodies"][i]["body"],
                        "init": init,
                        "curve": curve,
                        "start": float(curve[0]) if len(curve) else math.nan,
                        "final": float(np.nanmax(curve)) if len(curve) else math.nan,
                        **{
                            f"p{round(q * 100)}": generations_to_final(curve, q)
                            if len(curve)
                            else math.nan
                            for q in QUANTILES
                        },
                        **{
                            f"g{round(q * 100)}": generations_to_fraction(curve, q)
                            if len(curve)
                            else math.nan
                            for q in QUANTILES
                        },
                    }
                )
    return rows


def _box_plot(rows, s, out: Path) -> str:
    from morphdistill.experiments.shared import plt, save

    pyplot = plt()
    tasks = s["tasks"]
    fig, axes = pyplot.subplots(1, len(tasks), figsize=(5.2 * len(tasks), 4), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        data, pos, colours = [], [], []
        for j, q in enumerate(QUANTILES):
            for k, init in enumerate(INITS):
                v = [
                    r[f"p{round(q * 100)}"] for r in rows if r["task"] == task and r["init"] == init
                ]
                data.append([x for x in v if np.isfinite(x)])
                pos.append(3 * j + k)
                colours.append("#4c72b0" if init == "student" else "#dd8452")
        bp = ax.boxplot(data, positions=pos, widths=0.7, patch_artist=True)
        for patch, c in zip(bp["boxes"], colours, strict=True):
            patch.set_facecolor(c)
        ax.set_xticks([3 * j + 0.5 for j in range(len(QUANTILES))])
        ax.set_xticklabels([f"{round(q * 100)}% of final" for q in QUANTILES])
        ax.set_ylabel("generations to q x final fitness (lower is better)")
        ax.set_title(task, fontsize=10)
        ax.legend(bp["boxes"][:2], [INIT_LABEL[i] for i in INITS], fontsize=8, loc="upper left")
    fig.tight_layout()
    return save(fig, out / "fig12_box.png")


def _curve_plot(rows, s, out: Path) -> str:
    from morphdistill import stats as S
    from morphdistill.experiments.shared import plt, save

    pyplot = plt()
    tasks = s["tasks"]
    fig, axes = pyplot.subplots(1, len(tasks), figsize=(5.2 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        for init in INITS:
            curves = [r["curve"] for r in rows if r["task"] == task and r["init"] == init]
            if not curves:
                continue
            g = min(len(c) for c in curves)
            m, se = S.mean_se(np.stack([c[:g] for c in curves]), axis=0)
            ax.plot(np.arange(g), m, label=INIT_LABEL[init])
            ax.fill_between(np.arange(g), m - se, m + se, alpha=0.2)
        ax.set_xlabel("AFPO generation (0 = the starting population)")
        ax.set_ylabel("best fitness so far (mean +/- SE)")
        ax.set_title(task, fontsize=10)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save(fig, out / "fig12_curves.png")


def _median(x: list[float]) -> float:
    v = [a for a in x if np.isfinite(a)]
    return float(np.median(v)) if v else math.nan


def summarize(ctx: Context) -> dict[str, Any]:
    from morphdistill import stats as S
    from morphdistill.experiments.paper import figure_entry, paper_compare
    from morphdistill.experiments.shared import write_csv

    s = settings(ctx)
    root = ctx.study_dir(NAME)
    rows = run_rows(ctx, s)
    pkeys = [f"p{round(q * 100)}" for q in QUANTILES]  # the paper's metric (the verdict's)
    qkeys = [f"g{round(q * 100)}" for q in QUANTILES]  # ours: of the run's own improvement
    write_csv(
        root / "tables" / "finetune_runs.csv",
        ["task", "body_index", "body", "init", "start_fitness", "final_fitness"]
        + [f"{k}_of_final" for k in pkeys]
        + [f"{k}_of_improvement" for k in qkeys],
        [
            [r["task"], r["body_index"], r["body"], r["init"], r["start"], r["final"]]
            + [r[k] for k in pkeys]
            + [r[k] for k in qkeys]
            for r in rows
        ],
    )
    tests, table, speed, finals, v_speed, v_final, left_out = [], [], [], [], [], [], []
    for task in s["tasks"]:
        by = {i: [r for r in rows if r["task"] == task and r["init"] == i] for i in INITS}
        n_runs = min(len(v) for v in by.values())
        for metric, keys in (("of final", pkeys), ("of own improvement", qkeys)):
            for k in keys:
                a = [r[k] for r in by["student"]]
                b = [r[k] for r in by["closest"]]
                n = min(int(np.isfinite(a).sum()), int(np.isfinite(b).sum()))
                what = f"{k[1:]}% {metric}"
                t = S.rank_sum(a, b, name=f"{task}: {what}, student vs closest start")
                tests.append(t.as_dict())
                ma, mb = _median(a), _median(b)
                table.append([task, what, n, ma, mb, t.statistic, t.p])
                if keys is pkeys:
                    v_speed.append((f"{task} {k[1:]}%", ma, mb, t.p, n))
                    speed.append(f"{task} {k[1:]}%: {ma:g} vs {mb:g} (p = {t.p:.3g}, n = {n})")
        a = [r["final"] for r in by["student"]]
        b = [r["final"] for r in by["closest"]]
        t = S.rank_sum(a, b, name=f"{task}: final fitness, student vs closest start")
        tests.append(t.as_dict())
        ma, mb = _median(a), _median(b)
        table.append([task, "final fitness", n_runs, ma, mb, t.statistic, t.p])
        finals.append(f"{task}: median {ma:.3f} vs {mb:.3f}, p = {t.p:.3g}")
        v_final.append((task, t.p, n_runs))
        for init in INITS:
            bad = sum(1 for r in by[init] if not r["final"] > 0)
            if bad:
                left_out.append(f"{task}, {INIT_LABEL[init]} start: {bad} of {len(by[init])}")
    write_csv(
        root / "tables" / "finetune_tests.csv",
        ["task", "quantity", "n_per_start", "median_student", "median_closest", "z", "p"],
        table,
    )
    v12 = V.fig12(v_speed, v_final)
    notes = ""
    if left_out:
        notes = (
            "Runs left out of the paper's metric, whose final fitness is not positive (q of a "
            "negative number is no target): " + "; ".join(left_out) + "."
        )
    images = [_box_plot(rows, s, root / "figures"), _curve_plot(rows, s, root / "figures")]
    n_bodies = len(read_chosen(ctx))
    ours = {
        "AFPO generations": str(s["generations"]),
        "bodies": f"{n_bodies} of the unseen study's {len(read_bodies(ctx)['bodies'])}",
        "final fitness student vs elite start": "; ".join(finals),
        "generations to 90/95/99% of final": "median student vs closest: " + "; ".join(speed),
        "generations to 90/95/99% of own improvement (ours)": "see finetune_tests.csv",
    }
    fig = figure_entry(
        12,
        images=images,
        sample_sizes={
            "unseen bodies": n_bodies,
            "tasks": len(s["tasks"]),
            "runs per start and task": n_bodies,
            "generations": int(s["generations"]),
            "episodes per evaluation": int(s["repeats"]),
        },
        stats=tests,
        compare=paper_compare(12, ours),
        **v12.fields(),
        notes=notes,
    )
    fig["caption"] = (
        f"Generations AFPO needs to reach 90/95/99% of a run's final performance (the paper's "
        f"metric: best(g) >= q best(final), runs with a positive final only), starting from the "
        f"full-map Global FC or from the closest map body's controller, on {n_bodies} unseen "
        f"bodies, per task (lower is better); below, the best fitness so far (mean +/- SE). "
        "Rank-sum tests per task and q; finetune_tests.csv also holds ours (q of the run's own "
        "improvement from generation 0)."
    )
    return {
        "figures": [fig],
        "configs": {"finetune": s, "evolve": _map_options(ctx)},
        "runs": {
            "student": f"../students/{STUDENT}"
            if ctx.kind == "reproduce"
            else f"students/{STUDENT}",
            "finetune runs": "runs",
        },
    }
