"""Study `models` (paper Fig. 8): the spread teachers' dataset distilled into Global FC, Global Tx
and Modular FC (the same pairs: same teachers and seed; each student run records them again),
three strip plots, per-student t-test vs 1, signed-rank, rank-sum counts."""

from __future__ import annotations

from typing import Any

import numpy as np

from morphdistill.experiments import shared as S
from morphdistill.experiments import verdicts as V
from morphdistill.experiments.framework import Context, Stage, student_name
from morphdistill.experiments.paper import figure_entry, paper_compare
from morphdistill.names import CONTROLLER_KINDS

NAME = "models"
FIGURES = (8,)
_LABEL = {"global_fc": "Global FC", "global_tx": "Global Tx", "modular_fc": "Modular FC"}


def _spec(ctx: Context) -> str:
    return f"spread:{ctx.settings('teachers').get('spread', 35)}"


def _models(ctx: Context) -> list[str]:
    return list(ctx.settings(NAME).get("models", list(CONTROLLER_KINDS)))


def stages(ctx: Context) -> list[Stage]:
    spec = _spec(ctx)
    return [S.map_stage(ctx), *(S.student_stage(ctx, spec, m) for m in _models(ctx))]


def summarize(ctx: Context) -> dict[str, Any]:
    out = ctx.study_dir(NAME)
    spec = _spec(ctx)
    models = _models(ctx)
    plt = S.plt()
    fig, axes = plt.subplots(1, len(models), figsize=(5 * len(models), 4.2), dpi=100)
    axes = np.atleast_1d(axes)
    rows, stats, ours, runs, labels, n_verd = [], [], {}, {}, set(), {}
    for ax, m in zip(axes, models, strict=True):
        name = student_name(spec, m)
        runs[name] = ctx.rel(ctx.student_dir(name))
        doc = S.read_assessment(ctx.student_dir(name))
        cmp = S.student_comparison(doc, name)
        S.strip_plot(ax, cmp, f"{_LABEL[m]}: {S.counts_text(cmp)} match/worse/better")
        rows += S.comparison_rows(name, cmp)
        stats += [cmp["ttest"].as_dict(), cmp["signed_rank"].as_dict()]
        labels.add(cmp["rel"].label)
        n_verd[m] = cmp
        ours[_LABEL[m]] = (
            f"{S.counts_text(cmp)} match/worse/better of {cmp['n']}; mean ratio "
            f"{S.fmt(float(np.nanmean(cmp['rel'].values)), 4)}, t-test p "
            f"{S.fmt(cmp['ttest'].p, 3)}, signed-rank p {S.fmt(cmp['signed_rank'].p, 3)}"
        )
    img = S.save(fig, out / "figures" / "fig8_models.png")
    S.write_csv(out / "tables" / "models.csv", S.COMPARISON_HEADER, rows)
    parts = []
    for m, c in n_verd.items():
        v = V.teacher_level(
            c["ttest"].p,
            c["signed_rank"].p,
            float(np.nanmean(c["arrays"]["teacher"])),
            S.standing_still(ctx),
        )
        parts.append(V.Verdict(v.verdict, v.rule, f"{_LABEL[m]}: {v.evidence}"))
    verdict = V.all_teacher_level(parts, "every student by: " + V.TEACHER_LEVEL_RULE)
    notes = "; ".join(
        f"{_LABEL[m]} is significantly below its teachers (both tests p < .05), unlike the paper"
        for (m, c), v in zip(n_verd.items(), parts, strict=True)
        if v.verdict == "differs"
    )
    fig8 = figure_entry(
        8,
        caption=f"{figure_entry(8)['caption']} Here: {'; '.join(sorted(labels))}.",
        images=[img],
        sample_sizes={
            "teachers": next(iter(n_verd.values()))["n"],
            "students": len(models),
            "runs_per_body": doc["runs"],
        },
        stats=stats,
        compare=paper_compare(8, ours),
        **verdict.fields(),
        notes=notes,
        ratio="; ".join(sorted(labels)),
    )
    return {"figures": [fig8], "runs": runs, "configs": {"distill": ctx.settings("distill")}}
