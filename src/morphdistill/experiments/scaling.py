"""Study `scaling` (paper Fig. 9): the top 10/40/75/100% of the map x Global FC, Global Tx,
Modular FC; relative performance (mean +/- SE over the teachers) against the number of teachers.

Optional remedies (`[<preset>.scaling] remedies`, names of the distillation's recipes, see
docs/distill.md) are run side by side with the paper's recipe on the full map."""

from __future__ import annotations

from typing import Any

import numpy as np

from morphdistill.experiments import shared as S
from morphdistill.experiments import verdicts as V
from morphdistill.experiments.framework import Context, Stage, student_name
from morphdistill.experiments.paper import figure_entry, paper_compare
from morphdistill.names import CONTROLLER_KINDS

NAME = "scaling"
FIGURES = (9,)
_LABEL = {"global_fc": "Global FC", "global_tx": "Global Tx", "modular_fc": "Modular FC"}


def _grid(ctx: Context) -> tuple[list[int], list[str]]:
    s = ctx.settings(NAME)
    return list(s.get("percents", [10, 40, 75, 100])), list(s.get("models", list(CONTROLLER_KINDS)))


def _remedies(ctx: Context) -> dict[str, dict[str, Any]]:
    """name -> extra distill config keys, from [<preset>.scaling.remedies.NAME] tables."""
    return {k: dict(v) for k, v in ctx.settings(NAME).get("remedies", {}).items()}


def stages(ctx: Context) -> list[Stage]:
    percents, models = _grid(ctx)
    out = [S.map_stage(ctx)]
    for m in models:
        for p in percents:
            out.append(S.student_stage(ctx, f"top:{p}%", m))
    for rname, extra in _remedies(ctx).items():
        out.append(S.student_stage(ctx, "top:100%", "global_fc", f"full_global_fc_{rname}", extra))
    return out


def summarize(ctx: Context) -> dict[str, Any]:
    from morphdistill import stats as St

    out = ctx.study_dir(NAME)
    percents, models = _grid(ctx)
    plt = S.plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.5), dpi=110)
    rows, stats, runs, labels, ours, worst, parts = [], [], {}, set(), {}, [], []
    n_by_p = {}
    for m in models:
        xs, ms, ses = [], [], []
        for p in percents:
            name = student_name(f"top:{p}%", m)
            runs[name] = ctx.rel(ctx.student_dir(name))
            cmp = S.student_comparison(S.read_assessment(ctx.student_dir(name)), name)
            mean, se = St.mean_se(cmp["rel"].values)
            xs.append(cmp["n"])
            ms.append(float(mean))
            ses.append(float(se))
            n_by_p[p] = cmp["n"]
            labels.add(cmp["rel"].label)
            stats += [cmp["ttest"].as_dict(), cmp["signed_rank"].as_dict()]
            rows.append([m, p, *_stats_row(cmp, mean, se), cmp["rel"].kind])
            part = V.teacher_level(
                cmp["ttest"].p,
                cmp["signed_rank"].p,
                float(np.nanmean(cmp["arrays"]["teacher"])),
                S.standing_still(ctx),
            )
            parts.append(
                V.Verdict(part.verdict, part.rule, f"{_LABEL[m]} top {p}%: {part.evidence}")
            )
            if part.verdict == "differs":
                worst.append(
                    f"{_LABEL[m]} at {cmp['n']} teachers ({S.counts_text(cmp)} match/worse/better)"
                )
            ours[f"{_LABEL[m]}, {cmp['n']} teachers (top {p}%)"] = _ours_text(mean, se, cmp)
        ax.errorbar(xs, ms, yerr=ses, marker="o", capsize=3, label=_LABEL[m])
    remedy_rows = []
    for rname in _remedies(ctx):
        name = f"full_global_fc_{rname}"
        runs[name] = ctx.rel(ctx.student_dir(name))
        cmp = S.student_comparison(S.read_assessment(ctx.student_dir(name)), name)
        mean, se = St.mean_se(cmp["rel"].values)
        stats += [cmp["ttest"].as_dict(), cmp["signed_rank"].as_dict()]
        remedy_rows.append([rname, *_stats_row(cmp, mean, se)])
        ours[f"remedy {rname} (Global FC, full map)"] = _ours_text(mean, se, cmp)
        ax.errorbar(
            [cmp["n"]],
            [float(mean)],
            yerr=[float(se)],
            marker="s",
            capsize=3,
            ls="none",
            label=f"Global FC + {rname}",
        )
    ax.axhline(1.0, ls=":", c="k", lw=1)
    ax.set_xlabel("number of teachers")
    ax.set_ylabel("relative performance (mean +/- SE)")
    ax.legend(fontsize=8)
    img = S.save(fig, out / "figures" / "fig9_scaling.png")
    S.write_csv(
        out / "tables" / "scaling.csv",
        [
            "model",
            "percent",
            "teachers",
            "mean_ratio",
            "se",
            "p_ttest",
            "p_signed_rank",
            "match",
            "worse",
            "better",
            "ratio_kind",
        ],
        rows,
    )
    if remedy_rows:
        S.write_csv(
            out / "tables" / "scaling_remedies.csv",
            [
                "remedy",
                "teachers",
                "mean_ratio",
                "se",
                "p_ttest",
                "p_signed_rank",
                "match",
                "worse",
                "better",
            ],
            remedy_rows,
        )
    ours["teachers (top 10/40/75/100%)"] = " / ".join(str(n_by_p[p]) for p in percents) + (
        f" (top {'/'.join(str(p) for p in percents)}%)"
    )
    notes = ""
    if worst:
        notes = (
            "Unlike the paper (near teacher level up to 296 teachers), here the student is "
            "significantly below its teachers (t-test and signed-rank p < .05) for: "
            + "; ".join(worst)
            + "."
        )
    fig9 = figure_entry(
        9,
        caption=f"{figure_entry(9)['caption']} Here: {'; '.join(sorted(labels))}.",
        images=[img],
        sample_sizes={f"top {p}%": n_by_p[p] for p in percents},
        stats=stats,
        compare=paper_compare(9, ours),
        **V.all_teacher_level(
            parts, "every (model, share) student by: " + V.TEACHER_LEVEL_RULE
        ).fields(),
        notes=notes,
        ratio="; ".join(sorted(labels)),
    )
    return {
        "figures": [fig9],
        "runs": runs,
        "configs": {"distill": ctx.settings("distill"), "remedies": _remedies(ctx)},
    }


def _stats_row(cmp: dict, mean: float, se: float) -> list:
    """A student's cells of scaling.csv / scaling_remedies.csv after its name: teachers, mean
    ratio, SE, the two tests' p and the rank-sum counts."""
    return [
        cmp["n"],
        mean,
        se,
        cmp["ttest"].p,
        cmp["signed_rank"].p,
        cmp["match"],
        cmp["worse"],
        cmp["better"],
    ]


def _ours_text(mean: float, se: float, cmp: dict) -> str:
    """The "here" cell of a scaling row: mean ratio +/- SE and the rank-sum counts."""
    return (
        f"mean ratio {S.fmt(float(mean), 4)} +/- {S.fmt(float(se), 2)}; "
        f"{S.counts_text(cmp)} match/worse/better"
    )
