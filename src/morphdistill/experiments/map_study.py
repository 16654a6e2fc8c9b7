"""Study `map` (paper Fig. 5): the shared MAP-Elites map as a heatmap, its growth, and the
migrations per generation (body-mutated children that became the elite of another cell than their
parent's; the paper's section 5 calls them "very limited" without a number)."""

from __future__ import annotations

from typing import Any

import numpy as np

from morphdistill.experiments import shared as S
from morphdistill.experiments import verdicts as V
from morphdistill.experiments.framework import Context, Stage
from morphdistill.experiments.paper import figure_entry, paper_compare

NAME = "map"
FIGURES = (5,)


def stages(ctx: Context) -> list[Stage]:
    return [S.map_stage(ctx)]


def summarize(ctx: Context) -> dict[str, Any]:
    from morphdistill.distill.teachers import load_map
    from morphdistill.search.archive_view import read_metrics

    out = ctx.study_dir(NAME)
    rows = read_metrics(ctx.map_dir)
    gen = np.array([r["generation"] for r in rows], np.int64)
    mig = np.array([r.get("migrations", np.nan) for r in rows], float)
    new = np.array([r.get("new", 0) for r in rows], float)
    imp = np.array([r.get("improved", 0) for r in rows], float)
    filled = np.array([r.get("filled", 0) for r in rows], float)
    best = np.array([np.nan if r.get("max_fitness") is None else r["max_fitness"] for r in rows])
    el = load_map(ctx.map_dir)
    plt = S.plt()
    fig, ax = plt.subplots(figsize=(6, 5), dpi=110)
    S.map_plot(ax, ctx.map_dir, None, f"{len(el)} cells after {gen[-1] if len(gen) else 0} gen.")
    img_map = S.save(fig, out / "figures" / "fig5_map.png")
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(6.5, 5.5), dpi=110, sharex=True)
    a1.plot(gen, mig, label="migrations", lw=1)
    a1.plot(gen, new, label="new cells", lw=1, alpha=0.7)
    a1.plot(gen, imp, label="elites replaced", lw=1, alpha=0.7)
    a1.set_ylabel("per generation")
    a1.legend(fontsize=8)
    a2.plot(gen, filled, c="k")
    a2.set_ylabel("filled cells")
    a2.set_xlabel("generation")
    a1.set_title("migrations: body-mutated child -> elite of another cell", fontsize=9)
    img_mig = S.save(fig, out / "figures" / "fig5_migrations.png")
    S.write_csv(
        out / "tables" / "map_metrics.csv",
        ["generation", "filled", "new", "improved", "migrations", "max_fitness"],
        [
            [int(g), int(f), int(n), int(i), m, b]
            for g, f, n, i, m, b in zip(gen, filled, new, imp, mig, best, strict=True)
        ],
    )
    order = np.argsort(-el.fitness, kind="stable")
    S.write_csv(
        out / "tables" / "map_elites.csv",
        ["voxels", "active", "fitness", "body"],
        [
            [
                int(el.cells[i, 0]),
                int(el.cells[i, 1]),
                float(el.fitness[i]),
                _fmt_body(el.bodies[i]),
            ]
            for i in order
        ],
    )
    total_mig = float(np.nansum(mig))
    inserted = float(new.sum() + imp.sum())
    top = np.sort(el.fitness)[::-1][: max(1, len(el) // 10)]
    still = S.standing_still(ctx)
    ours = {
        "generations": str(int(gen[-1]) if len(gen) else 0),
        "filled cells (unique morphologies)": str(len(el)),
        "migrations": f"{int(total_mig)} in all ({S.fmt(total_mig / max(len(gen), 1), 3)} per "
        f"generation; {S.fmt(100 * total_mig / max(inserted, 1), 3)}% of insertions)",
        "top 10% fitness (mean; standing still)": f"{S.fmt(float(top.mean()), 4)} ({still:g})",
        "best fitness": S.fmt(float(el.fitness.max()), 4),
    }
    notes = (
        f"Migrations are {S.fmt(100 * total_mig / max(inserted, 1), 3)}% of all insertions into "
        "the map; the paper gives no number to compare with."
    )
    if len(el) < 296:
        notes += (
            f" Our map has {len(el)} cells after {int(gen[-1]) if len(gen) else 0} generations "
            "(the paper: 296 after 20,000)."
        )
    fig5 = figure_entry(
        5,
        images=[img_map, img_mig],
        sample_sizes={"generations": int(gen[-1]) if len(gen) else 0, "cells": len(el)},
        compare=paper_compare(5, ours),
        **V.fig5(int(gen[-1]) if len(gen) else 0, len(el), total_mig, inserted).fields(),
        notes=notes,
    )
    return {
        "figures": [fig5],
        "runs": {"map": ctx.rel(ctx.map_dir)},
        "configs": {"map": S.map_overrides(ctx)},
    }


def _fmt_body(body: np.ndarray) -> str:
    from morphdistill.bodies import format_body

    return format_body(body)
