"""Study `teachers` (paper Figs. 6-7): the map's top 10% and 35 spread elites, each distilled into
a Global FC; the map with the teachers marked next to the strip plot of the student's relative
performance on every teacher body; t-test of the ratios vs 1, signed-rank of student - teacher,
rank-sum per body (match / worse / better)."""

from __future__ import annotations

from typing import Any

import numpy as np

from morphdistill.experiments import shared as S
from morphdistill.experiments import verdicts as V
from morphdistill.experiments.framework import Context, Stage, student_name
from morphdistill.experiments.paper import figure_entry, paper_compare

NAME = "teachers"
FIGURES = (6, 7)


def _specs(ctx: Context) -> tuple[str, str]:
    t = ctx.settings(NAME)
    return f"top:{t.get('top', 10)}%", f"spread:{t.get('spread', 35)}"


def stages(ctx: Context) -> list[Stage]:
    top, spread = _specs(ctx)
    return [
        S.map_stage(ctx),
        S.student_stage(ctx, top, "global_fc"),
        S.student_stage(ctx, spread, "global_fc"),
    ]


def summarize(ctx: Context) -> dict[str, Any]:
    out = ctx.study_dir(NAME)
    top, spread = _specs(ctx)
    plt = S.plt()
    figures, rows, runs = [], [], {}
    for number, spec in ((6, top), (7, spread)):
        name = student_name(spec, "global_fc")
        folder = ctx.student_dir(name)
        runs[name] = ctx.rel(folder)
        doc = S.read_assessment(folder)
        cmp = S.student_comparison(doc, name)
        a = cmp["arrays"]
        fig, ax = plt.subplots(figsize=(5.5, 4.5), dpi=110)
        S.map_plot(ax, ctx.map_dir, a["cells"], f"{cmp['n']} teachers ({spec}) marked x")
        img_map = S.save(fig, out / "figures" / f"fig{number}_map.png")
        fig, ax = plt.subplots(figsize=(6, 4.5), dpi=110)
        S.strip_plot(ax, cmp, f"Global FC student vs its {cmp['n']} teachers ({spec})")
        img_strip = S.save(fig, out / "figures" / f"fig{number}_strip.png")
        rows += S.comparison_rows(name, cmp)
        t, w = cmp["ttest"].as_dict(), cmp["signed_rank"].as_dict()
        still = S.standing_still(ctx)
        ours = {
            "teachers (top 10%)" if number == 6 else "teachers (spread)": f"{cmp['n']} ({spec})",
            "runs per body": str(doc["runs"]),
            "match / worse / better (rank-sum per body)": S.counts_text(cmp),
            "mean relative performance": S.fmt(float(np.nanmean(cmp["rel"].values)), 4),
            "t-test p (ratio vs 1)": S.fmt(t["p"], 3),
            "signed-rank p (student - teacher)": S.fmt(w["p"], 3),
            "teacher fitness (mean; standing still)": f"{S.fmt(float(np.nanmean(a['teacher'])), 4)}"
            f" ({still:g})",
        }
        if number == 6:
            p_ok = t["p"] is not None and w["p"] is not None and min(t["p"], w["p"]) >= 0.05
            ours["student vs teachers"] = (
                "statistically indistinguishable" if p_ok else "significantly different"
            )
        mean_t = float(np.nanmean(a["teacher"]))
        if number == 7:
            v = V.fig7(t["p"], w["p"], mean_t, still, cmp["match"], cmp["worse"], cmp["n"])
        else:
            v = V.teacher_level(t["p"], w["p"], mean_t, still)
        notes = ""
        if v.verdict == "differs":
            how = "worse" if cmp["worse"] > cmp["better"] else "different"
            notes = (
                f"Here the student is significantly {how} than its teachers (t-test p = "
                f"{S.fmt(t['p'], 3)}, signed-rank p = {S.fmt(w['p'], 3)}; {S.counts_text(cmp)} "
                "match/worse/better, paper 28 / 5 / 2 of 35 for the spread teachers): this "
                "contradicts the paper, which finds teacher level."
            )
        if not V.moving(mean_t, still):
            notes += (
                f" The teachers barely move (mean fitness {S.fmt(mean_t, 4)} vs {still:g} "
                "standing still), so this preset cannot test the paper's claim."
            )
        figures.append(
            figure_entry(
                number,
                caption=f"{figure_entry(number)['caption']} Here: {cmp['rel'].label}.",
                images=[img_map, img_strip],
                sample_sizes={"teachers": cmp["n"], "runs_per_body": doc["runs"]},
                stats=[t, w],
                compare=paper_compare(number, ours),
                **v.fields(),
                notes=notes.strip(),
                ratio=cmp["rel"].label,
            )
        )
    S.write_csv(out / "tables" / "teachers.csv", S.COMPARISON_HEADER, rows)
    return {"figures": figures, "runs": runs, "configs": {"distill": ctx.settings("distill")}}
