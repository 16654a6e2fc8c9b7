"""Student against teachers on the teachers' own bodies (the paper's sections 4.1-4.2, Figs. 6-7).

The student and every teacher are run `runs` times (paper: 10) with noise on each teacher's body.
Per body:

* **relative performance** (`morphdistill.stats.relative_performance`, the one rule of every
  command and study): the paper's student fitness / teacher fitness when every teacher's fitness
  is positive, else, for all bodies alike, the shifted (student - offset) / (teacher - offset)
  with the offset -10 (`DistillConfig.ratio_offset`, below the task's reward floor): returns can
  be negative (-0.05 per decision), and two negative numbers give a plain ratio that rewards the
  worse one. `ratio` in assessment.json names the rule used; the plain ratio (where the teacher's
  fitness is positive) and the difference are reported too.
* a Wilcoxon rank-sum test (`scipy.stats.ranksums`) of the student's returns against the
  teacher's: `match` when p >= alpha (.05), else `worse` or `better` by the fitness means.

Over bodies, a one-sample t-test (`scipy.stats.ttest_1samp`, two-sided) of the relative
performances against 1. The paper: 28 of 35 spread teachers matched.

Noise streams: student runs SeedSequence(seed, (5, 0)), teacher runs SeedSequence(seed, (5, 1)).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

ASSESS_KEY = 5
ALPHA = 0.05
ASSESSMENT_FILE = "assessment.json"
ASSESSMENT_PNG = "assessment.png"
_SUMMARY = (
    "mean_ratio",
    "t_statistic",
    "p_ttest",
    "matched",
    "worse",
    "better",
    "failed",
    "relative_performance",
    "ratio_kind",
    "ratio_offset",
    "paper_ratio_mean",
    "w_signed_rank",
    "p_signed_rank",
)


def _clean(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_clean(x) for x in v]
    if isinstance(v, np.ndarray):
        return _clean(v.tolist())
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def compare(
    student: np.ndarray, teacher: np.ndarray, offset: float = -10.0, alpha: float = ALPHA
) -> dict[str, Any]:
    """The statistics of `assess` from the returns alone.

    Args:
        student: (T, R) float64 student returns on each teacher's body; NaN rows are failures.
        teacher: (T, R') float64 the teachers' own returns.
        offset: the shift that makes the ratio meaningful for negative returns.
        alpha: significance level of the per-body rank-sum tests.

    Returns:
        per-body lists (`ratio`, `plain_ratio`, `difference`, `p_ranksum`, `verdict`) and the
        summary (`mean_ratio`, `t_statistic`, `p_ttest`, `matched`, `worse`, `better`, `failed`).
    """
    from scipy import stats

    student = np.asarray(student, dtype=np.float64)
    teacher = np.asarray(teacher, dtype=np.float64)
    from morphdistill import stats as _stats

    s_fit, t_fit = student.mean(axis=1), teacher.mean(axis=1)
    ok = np.isfinite(s_fit) & np.isfinite(t_fit)
    _rel = _stats.relative_performance(s_fit[ok], t_fit[ok], offset)
    ratio = np.full(len(s_fit), np.nan)
    ratio[ok] = _rel.values
    plain = np.where(t_fit > 0, s_fit / np.where(t_fit > 0, t_fit, 1.0), np.nan)
    p = np.full(len(s_fit), np.nan)
    verdict = []
    for b in range(len(s_fit)):
        if not ok[b]:
            verdict.append("failed")
            continue
        p[b] = stats.ranksums(student[b], teacher[b]).pvalue
        if not p[b] < alpha:  # NaN (identical samples) counts as a match
            verdict.append("match")
        else:
            verdict.append("worse" if s_fit[b] < t_fit[b] else "better")
    good = ratio[ok]
    _w = _stats.signed_rank(s_fit[ok], t_fit[ok])
    if len(good) >= 2:
        t = stats.ttest_1samp(good, 1.0)
        t_stat, p_t = float(t.statistic), float(t.pvalue)
    else:
        t_stat = p_t = float("nan")
    return {
        "student_fitness": s_fit,
        "teacher_fitness": t_fit,
        "ratio": ratio,
        "plain_ratio": plain,
        "difference": s_fit - t_fit,
        "p_ranksum": p,
        "verdict": verdict,
        "mean_ratio": float(good.mean()) if len(good) else float("nan"),
        "t_statistic": t_stat,
        "p_ttest": p_t,
        "matched": verdict.count("match"),
        "worse": verdict.count("worse"),
        "better": verdict.count("better"),
        "failed": verdict.count("failed"),
        # the ratio's rule (`ratio`, `mean_ratio` and the t-test use it), its kind and offset, the
        # plain ratio's mean where defined, and the offset-free paired test of student - teacher
        "relative_performance": _rel.label,
        "ratio_kind": _rel.kind,
        "ratio_offset": _rel.offset,
        "paper_ratio_mean": float(np.nanmean(plain[ok])) if np.isfinite(plain[ok]).any() else None,
        "w_signed_rank": _w.statistic,
        "p_signed_rank": _w.p,
    }


def assess(
    run: str | Path,
    *,
    runs: int | None = None,
    executor: Any = None,
    teacher_returns: np.ndarray | None = None,
    bodies: np.ndarray | None = None,
    controller: str | Path | None = None,
    out: str | Path | None = None,
) -> dict[str, Any]:
    """Evaluate `RUN/student.npz` and the teachers on the teachers' bodies; write
    `RUN/assessment.json` and `RUN/assessment.png`; return the assessment document.

    `controller` (a controller file or `pretrained:NAME`) is assessed in place of RUN's student,
    on the same bodies, seeds and teacher runs; its documents go to `out` (RUN is left as it is).

    `teacher_returns` (T', runs), from an earlier assessment of the same teachers with the same
    seed and runs (`teacher_returns_of`), skips the teachers' episodes: students trained on one
    dataset are then compared with the very same teacher runs. `bodies` (indices into the
    teachers) restricts the assessment to those bodies (side-by-side screening)."""
    from morphdistill.controllers import load_controller
    from morphdistill.distill.dataset import load_teachers
    from morphdistill.distill.run import read_run
    from morphdistill.distill.train import DATASET_FILE, STUDENT_FILE
    from morphdistill.evaluation import evaluate
    from morphdistill.fileio import atomic_write_text

    run = Path(run)
    doc, cfg = read_run(run)
    runs = cfg.assess_runs if runs is None else runs
    if runs < 1:
        raise ValueError(f"runs must be >= 1; got {runs}")
    if (controller is None) != (out is None):
        raise ValueError("controller and out go together: a controller's assessment has a folder")
    kind, params, _ = load_controller(run / STUDENT_FILE if controller is None else controller)
    dest = run if out is None else Path(out)
    teachers = load_teachers(run / DATASET_FILE)
    if bodies is not None:
        teachers = teachers.subset(np.asarray(bodies, np.int64), teachers.spec)
    common = dict(
        repeats=runs,
        executor=executor,
        backend=cfg.backend,
        max_decisions=cfg.max_decisions or None,
    )
    from morphdistill.distill.train import torch_threads

    with torch_threads(cfg.torch_threads):  # the torch students' forward passes, in this process
        stu = evaluate(
            doc["task"],
            teachers.bodies,
            np.tile(params, (len(teachers), 1)),
            kind=kind,
            seed=np.random.SeedSequence(cfg.seed, spawn_key=(ASSESS_KEY, 0)),
            **common,
        )
    if teacher_returns is None:
        tea = evaluate(
            doc["task"],
            teachers.bodies,
            teachers.params,
            kind="global_fc",
            seed=np.random.SeedSequence(cfg.seed, spawn_key=(ASSESS_KEY, 1)),
            **common,
        )
        tea_returns, tea_errors = tea.returns, tea.errors
    else:
        tea_returns = np.asarray(teacher_returns, np.float64)
        if tea_returns.shape != (len(teachers), runs):
            raise ValueError(
                f"teacher_returns must have shape ({len(teachers)}, {runs}); "
                f"got {tea_returns.shape}"
            )
        tea_errors = [None if np.isfinite(r).all() else "teacher failed" for r in tea_returns]
    stats = compare(stu.returns, tea_returns, offset=cfg.ratio_offset)
    from morphdistill.bodies import format_body

    bodies = []
    for b in range(len(teachers)):
        bodies.append(
            {
                "body": format_body(teachers.bodies[b]),
                "cell": [int(x) for x in teachers.cells[b]],
                "map_fitness": float(teachers.fitness[b]),
                "teacher_fitness": stats["teacher_fitness"][b],
                "student_fitness": stats["student_fitness"][b],
                "ratio": stats["ratio"][b],
                "plain_ratio": stats["plain_ratio"][b],
                "difference": stats["difference"][b],
                "p_ranksum": stats["p_ranksum"][b],
                "verdict": stats["verdict"][b],
                "error": stu.errors[b] or tea_errors[b],
                "student_returns": stu.returns[b],
                "teacher_returns": tea_returns[b],
            }
        )
    doc_out = {
        "student": kind,
        "teachers": cfg.teachers,
        "n_teachers": len(teachers),
        "runs": runs,
        "ratio": stats["relative_performance"],
        "alpha": ALPHA,
        "summary": {k: stats[k] for k in _SUMMARY},
        "bodies": bodies,
    }
    if controller is not None:
        doc_out["controller"] = str(controller)
    doc_out = _clean(doc_out)
    dest.mkdir(parents=True, exist_ok=True)
    atomic_write_text(dest / ASSESSMENT_FILE, json.dumps(doc_out, indent=2) + "\n")
    plot_assessment(stu.returns, tea_returns, stats["ratio_offset"], dest / ASSESSMENT_PNG, stats)
    return doc_out


def plot_assessment(
    student: np.ndarray,
    teacher: np.ndarray,
    offset: float,
    path: str | Path,
    stats: dict[str, Any],
) -> Path:
    """`offset` 0 draws the paper's plain ratio (the rule `compare` chose), else the shifted one.

    Strip plot like the paper's Fig. 6 (right): per body (sorted by teacher fitness, best
    left), the relative performance of each student run against the teacher's mean, coloured by
    teacher fitness, the body's mean marked with x, a dashed line at 1."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    student = np.asarray(student, dtype=np.float64)
    t_fit = np.asarray(teacher, dtype=np.float64).mean(axis=1)
    per_run = (student - offset) / (t_fit[:, None] - offset)
    order = np.argsort(-np.where(np.isfinite(t_fit), t_fit, -np.inf), kind="stable")
    fig, ax = plt.subplots(figsize=(max(4.0, 0.25 * len(order) + 2), 4))
    jitter = np.random.default_rng(0).uniform(-0.15, 0.15, size=per_run.shape)  # display only
    norm = plt.Normalize(np.nanmin(t_fit), np.nanmax(t_fit)) if np.isfinite(t_fit).any() else None
    for x, b in enumerate(order):
        ax.scatter(
            x + jitter[b],
            per_run[b],
            c=np.full(per_run.shape[1], t_fit[b]),
            cmap="viridis",
            norm=norm,
            s=12,
            alpha=0.7,
        )
        ax.scatter([x], [np.nanmean(per_run[b])], marker="x", color="k", s=40, zorder=3)
    ax.axhline(1.0, ls="--", color="grey", lw=1)
    if norm is not None:
        sm = plt.cm.ScalarMappable(norm=norm, cmap="viridis")
        fig.colorbar(sm, ax=ax, label="teacher fitness")
    ax.set_xlabel("teacher body (by teacher fitness)")
    how = " (student / teacher)" if offset == 0 else f" (offset {offset:g})"
    ax.set_ylabel("relative performance" + how)
    ax.set_title(
        f"{stats['matched']} match, {stats['worse']} worse, {stats['better']} better "
        f"(rank-sum p<{ALPHA}); t-test p={stats['p_ttest']:.3g}"
    )
    fig.tight_layout()
    from morphdistill.fileio import save_figure

    path = save_figure(fig, path)
    plt.close(fig)
    return path
