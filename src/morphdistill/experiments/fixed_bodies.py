"""Study `fixed-bodies` (paper Figs. 2-4): the four fixed bodies; joint training fails.

* Fig. 2: biped, worm, triped, block drawn.
* Fig. 3: AFPO isolated (one run per body and repetition) and joint (min over the four bodies),
  TD3 isolated and joint (`morphdistill.rl`, when stable-baselines3 is installed); per-body curves,
  mean +/- SE over the repetitions. AFPO isolated: the population's best fitness per generation.
  AFPO joint: each body's fitness of the population's joint champion at every checkpoint (the
  joint runs checkpoint about 20 times). TD3: the deterministic actor's evaluations.
* Fig. 4: the champion of every isolated AFPO run teaches; every combination of one champion per
  body (repetitions^4, paper 3^4 = 81; `combinations` > 0 takes a seeded subset) is distilled into
  a Global FC (each champion is recorded once, `distill.recordings`), assessed on the four bodies;
  bar chart of the relative performance per body, mean +/- SE over the combinations.
"""

from __future__ import annotations

import itertools
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill.experiments import plan as P
from morphdistill.experiments import shared as S
from morphdistill.experiments import verdicts as V
from morphdistill.experiments.framework import Context, Stage
from morphdistill.experiments.paper import figure_entry, paper_compare

NAME = "fixed-bodies"
FIGURES = (2, 3, 4)
BODIES = ("biped", "worm", "triped", "block")
_MATERIAL_COLOURS = ["white", "black", "#999999", "#f28e2b", "#4e79a7"]  # empty rigid soft H V


def _cfg(ctx: Context) -> dict[str, Any]:
    return ctx.settings("fixed_bodies")


def _base(ctx: Context) -> Path:
    return ctx.study_dir(NAME) / "runs"


def _afpo_dir(ctx: Context, body: str, r: int) -> Path:
    return _base(ctx) / f"afpo_{body}_r{r}"


def _joint_dir(ctx: Context, algo: str, r: int) -> Path:
    return _base(ctx) / f"{algo}_joint_r{r}"


def _td3_dir(ctx: Context, body: str, r: int) -> Path:
    return _base(ctx) / f"td3_{body}_r{r}"


def _td3_available(ctx: Context) -> bool:
    if not _cfg(ctx).get("td3", True):
        return False
    import importlib.util

    return (
        importlib.util.find_spec("morphdistill.rl") is not None
        and importlib.util.find_spec("stable_baselines3") is not None
    )


def combinations(ctx: Context) -> list[tuple[int, ...]]:
    """The champion combinations (one repetition index per body) to distill."""
    c = _cfg(ctx)
    reps = int(c.get("repetitions", 3))
    allc = list(itertools.product(range(reps), repeat=len(BODIES)))
    k = int(c.get("combinations", 0))
    if 0 < k < len(allc):
        rng = np.random.default_rng(np.random.SeedSequence(ctx.seed, spawn_key=(31,)))
        pick = np.sort(rng.choice(len(allc), size=k, replace=False))
        allc = [allc[i] for i in pick]
    return allc


def _combo_name(combo: tuple[int, ...]) -> str:
    return "combo_" + "".join(str(r) for r in combo)


def _afpo_overrides(ctx: Context, bodies: tuple[str, ...], r: int, joint: bool) -> dict[str, Any]:
    c = _cfg(ctx)
    gens = int(c.get("afpo_generations", 100))
    ov = {
        "bodies": bodies,
        "generations": gens,
        "repeats": int(c.get("afpo_repeats", 5)),
        "max_decisions": int(c.get("max_decisions", 0)),
        "seed": ctx.seed * 100 + r,
    }
    if joint:
        # the per-body curves of a joint run are read from its checkpoints
        every = max(1, gens // 20)
        ov.update(joint="min", checkpoint_every=every, keep_checkpoints=gens // every + 2)
    return ov


def _td3_overrides(ctx: Context, r: int) -> dict[str, Any]:
    t = dict(_cfg(ctx).get("td3_config", {}))
    t.setdefault("max_decisions", int(_cfg(ctx).get("max_decisions", 0)))
    t["seed"] = ctx.seed * 100 + r
    return t


def _td3_cost(ctx: Context, preset: str, ov: dict[str, Any], n_bodies: int) -> float:
    """Projected seconds of a TD3 run (experiments.plan), from its resolved config."""
    from morphdistill.configs import load_config
    from morphdistill.rl.config import TD3Config

    cfg = load_config(TD3Config, preset, None, ov)
    k = n_bodies if cfg.budget == "per_body" else 1
    return P.td3_s(
        cfg.steps * k // n_bodies,
        n_bodies,
        cfg.eval_every * k // n_bodies,
        cfg.eval_episodes,
        ctx.task,
        cfg.max_decisions,
    )


def _td3_stage(ctx: Context, folder: Path, bodies: tuple[str, ...], r: int) -> Stage:
    c = _cfg(ctx)
    preset = c.get("td3_preset", "smoke")
    ov = _td3_overrides(ctx, r)

    def run(cx: Context) -> dict[str, Any]:
        from morphdistill.rl import TD3Config, load_config, resume_td3, run_td3

        if cx._fresh(folder):
            cfg = load_config(TD3Config, preset, None, {"device": cx.device, **ov})
            res = run_td3(folder, task=cx.task, bodies=list(bodies), cfg=cfg, progress=False)
        else:
            res = resume_td3(folder, progress=False)
        # None where the last evaluation of a body failed (TD3Result); kept as null, not a crash
        fit = {k: None if v is None else float(v) for k, v in res.fitness.items()}
        return {"step": int(res.step), "fitness": fit}

    flags = " ".join(f"--body {b}" for b in bodies)
    known = ("steps", "seed", "eval_every", "learning_starts", "max_decisions", "backend")
    extra = " ".join(f"--{k.replace('_', '-')} {v}" for k, v in ov.items() if k in known)
    rest = {k: v for k, v in ov.items() if k not in known}
    if rest:  # TD3Config keys without a flag
        extra += f" --config <{', '.join(f'{k} = {v!r}' for k, v in rest.items())}>"
    return Stage(
        f"{NAME}/{folder.name}",
        run,
        cost=_td3_cost(ctx, preset, ov, len(bodies)),
        commands=(
            f"morphdistill train-td3 --task {ctx.task} {flags} --preset {preset} {extra} "
            f"--out {ctx.rel(folder)}",
        ),
        trains=True,
    )


def stages(ctx: Context) -> list[Stage]:
    c = _cfg(ctx)
    reps = int(c.get("repetitions", 3))
    out: list[Stage] = []
    md = int(c.get("max_decisions", 0)) or 100

    def afpo(folder: Path, bodies: tuple[str, ...], r: int, joint: bool) -> Stage:
        ov = _afpo_overrides(ctx, bodies, r, joint)
        cost = P.search_s(ctx.task, ov["generations"], ov["repeats"], md, len(bodies))

        def run(cx: Context) -> dict[str, Any]:
            from morphdistill.search.archive_view import read_metrics

            cx.evolve(folder, ov)
            last = read_metrics(folder)[-1]
            return {"generation": last["generation"], "max_fitness": last.get("max_fitness")}

        return Stage(
            f"{NAME}/{folder.name}",
            run,
            cost=cost,
            commands=(S.search_command(ctx, "evolve", folder, ov),),
        )

    for r in range(reps):
        for b in BODIES:
            out.append(afpo(_afpo_dir(ctx, b, r), (b,), r, False))
        out.append(afpo(_joint_dir(ctx, "afpo", r), BODIES, r, True))
    if _td3_available(ctx):
        for r in range(reps):
            for b in BODIES:
                out.append(_td3_stage(ctx, _td3_dir(ctx, b, r), (b,), r))
            out.append(_td3_stage(ctx, _joint_dir(ctx, "td3", r), BODIES, r))
    store = ctx.study_dir(NAME) / "recordings"
    # one teacher per body: per-teacher batches, as the authors' several dataset files gave
    ov = {
        **ctx.settings("distill"),
        "teachers": "all",
        "model": "global_fc",
        "seed": ctx.seed,
        "sampling": "per_teacher",
    }
    ov["max_decisions"] = int(c.get("max_decisions", ov.get("max_decisions", 0)))
    for combo in combinations(ctx):
        folder = ctx.study_dir(NAME) / "students" / _combo_name(combo)
        runs = [_afpo_dir(ctx, b, r) for b, r in zip(BODIES, combo, strict=True)]

        def run(cx: Context, folder=folder, runs=runs) -> dict[str, Any]:
            doc = cx.distill(folder, runs, ov, recordings=store)
            return {"n_teachers": doc["n_teachers"], **doc["summary"]}

        cmd = S.distill_commands(ctx, folder, runs[0], ov)
        champions = tuple(f"{NAME}/{x.name}" for x in runs)  # the AFPO stages it distills
        cmd = (
            cmd[0].replace(
                f"--map {ctx.rel(runs[0])}", " ".join(f"--map {ctx.rel(x)}" for x in runs)
            )
            + f" --recordings {ctx.rel(store)}",
            cmd[1],
        )
        out.append(
            Stage(
                f"{NAME}/students/{folder.name}",
                run,
                cost=S.student_cost(ctx, ov, len(BODIES)),
                commands=cmd,
                needs=champions,
                trains=True,
            )
        )
    return out


# ---- summary ------------------------------------------------------------------------------------


def _draw_bodies(out: Path) -> str:
    from matplotlib.colors import ListedColormap

    from morphdistill.bodies import named_body

    plt = S.plt()
    fig, axes = plt.subplots(1, 4, figsize=(8, 2.4), dpi=110)
    for ax, name in zip(axes, BODIES, strict=True):
        ax.imshow(
            named_body(name), cmap=ListedColormap(_MATERIAL_COLOURS), vmin=0, vmax=4, origin="upper"
        )
        ax.set_xticks(np.arange(-0.5, 5, 1), minor=True)
        ax.set_yticks(np.arange(-0.5, 5, 1), minor=True)
        ax.grid(which="minor", c="#dddddd", lw=0.5)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(name.capitalize())
    return S.save(fig, out / "figures" / "fig2_bodies.png")


def _afpo_curves(ctx: Context) -> dict[str, dict[str, list[tuple[np.ndarray, np.ndarray]]]]:
    """{"isolated"|"joint": {body: [(generations, fitness) per repetition]}}."""
    from morphdistill.runs import CKPT_DIR
    from morphdistill.search.archive_view import read_metrics
    from morphdistill.search.checkpoint import list_checkpoints, read_checkpoint

    reps = int(_cfg(ctx).get("repetitions", 3))
    iso: dict[str, list] = {b: [] for b in BODIES}
    joint: dict[str, list] = {b: [] for b in BODIES}
    for r in range(reps):
        for b in BODIES:
            m = read_metrics(_afpo_dir(ctx, b, r))
            g = np.array([x["generation"] for x in m])
            f = np.array([np.nan if x.get("max_fitness") is None else x["max_fitness"] for x in m])
            iso[b].append((g, f))
        gens, det = [], []
        for gen, path in list_checkpoints(_joint_dir(ctx, "afpo", r) / CKPT_DIR):
            state, _ = read_checkpoint(path)
            if not state.get("has_pop"):
                continue
            fit = np.where(np.isnan(state["fitness"]), -np.inf, state["fitness"])
            gens.append(gen)
            det.append(np.asarray(state["detail"])[int(np.argmax(fit))])
        det = np.array(det).reshape(-1, len(BODIES))
        for k, b in enumerate(BODIES):
            joint[b].append((np.array(gens), det[:, k]))
    return {"isolated": iso, "joint": joint}


def _mean_curve(curves: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, ...]:
    from morphdistill import stats as St

    common = set(curves[0][0].tolist())
    for g, _ in curves[1:]:
        common &= set(g.tolist())
    xs = np.array(sorted(common))
    ys = np.array([f[np.searchsorted(g, xs)] for g, f in curves])
    m, se = St.mean_se(ys, axis=0)
    return xs, m, se


def _plot_afpo(ctx: Context, out: Path, curves: dict) -> tuple[str, list[list[Any]]]:
    plt = S.plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.2), dpi=110)
    rows = []
    for k, b in enumerate(BODIES):
        col = f"C{k}"
        for mode, ls in (("isolated", "-"), ("joint", "--")):
            xs, m, se = _mean_curve(curves[mode][b])
            ax.plot(xs, m, ls=ls, c=col, label=f"{b} {mode}")
            ax.fill_between(xs, m - se, m + se, color=col, alpha=0.15)
            rows += [["afpo", mode, b, int(x), y, e] for x, y, e in zip(xs, m, se, strict=True)]
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness (mean +/- SE over repetitions)")
    ax.set_title("AFPO: isolated (solid) vs joint, min over bodies (dashed)", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    return S.save(fig, out / "figures" / "fig3_afpo.png"), rows


def _td3_rows(ctx: Context) -> tuple[list[Path], list[list[Any]], dict[str, dict[str, float]]]:
    from morphdistill.rl import read_curves

    reps = int(_cfg(ctx).get("repetitions", 3))
    runs, rows = [], []
    final: dict[str, dict[str, list[float]]] = {"isolated": {}, "joint": {}}
    for r in range(reps):
        for b in BODIES:
            runs.append(_td3_dir(ctx, b, r))
        runs.append(_joint_dir(ctx, "td3", r))
    for run in runs:
        mode = "joint" if "joint" in run.name else "isolated"
        for label, (steps, fit) in read_curves(run).items():
            rows += [["td3", mode, label, int(s), f, ""] for s, f in zip(steps, fit, strict=True)]
            final[mode].setdefault(label, []).append(float(fit[-1]))
    return runs, rows, {m: {b: float(np.mean(v)) for b, v in d.items()} for m, d in final.items()}


def _final(curves: dict, mode: str) -> dict[str, float]:
    return {b: float(np.nanmean([f[-1] for _, f in curves[mode][b]])) for b in BODIES}


def summarize(ctx: Context) -> dict[str, Any]:
    from morphdistill import stats as St
    from morphdistill.bodies import format_body, named_body

    out = ctx.study_dir(NAME)
    figures = [
        figure_entry(
            2,
            images=[_draw_bodies(out)],
            compare=paper_compare(2, {"bodies": ", ".join(BODIES)}),
            **V.fig2().fields(),
            notes="The bodies are the authors' (docs/paper-facts.md).",
        )
    ]
    # -- Fig. 3
    curves = _afpo_curves(ctx)
    img_afpo, rows = _plot_afpo(ctx, out, curves)
    iso, joint = _final(curves, "isolated"), _final(curves, "joint")
    images, ours = [], {}
    td3_note = ""
    still = S.standing_still(ctx, int(_cfg(ctx).get("max_decisions", 0)))
    parts = [V.fig3_afpo(iso, joint, still)]
    if _td3_available(ctx):
        from morphdistill.rl import plot_td3_curves

        td3_runs, td3_rows, td3_final = _td3_rows(ctx)
        png = out / "figures" / "fig3_td3.png"
        png.parent.mkdir(parents=True, exist_ok=True)
        plot_td3_curves(td3_runs, png)
        images.append("figures/fig3_td3.png")
        rows += td3_rows
        below = [
            b
            for b in BODIES
            if td3_final["joint"].get(b, np.nan) < td3_final["isolated"].get(b, np.nan)
        ]
        which = f" ({', '.join(below)})" if below else ""
        ours["TD3 joint below isolated"] = f"on {len(below)} of 4 bodies{which}"
        parts.append(V.fig3_td3(td3_final["isolated"], td3_final["joint"], still))
    else:
        td3_note = (
            " TD3 was not run (needs morphdistill.rl and stable-baselines3: "
            "pip install -e '.[rl]')."
        )
    images.append(img_afpo)
    S.write_csv(
        out / "tables" / "fig3_curves.csv", ["algo", "mode", "body", "x", "mean", "se"], rows
    )
    below = [b for b in BODIES if joint[b] < iso[b]]
    reps = int(_cfg(ctx).get("repetitions", 3))
    ours["repetitions"] = str(reps)
    ours["AFPO joint (min) below isolated"] = (
        f"on {len(below)} of 4 bodies at the end ("
        + ", ".join(f"{b} {S.fmt(joint[b], 3)} vs {S.fmt(iso[b], 3)}" for b in BODIES)
        + ")"
    )
    figures.append(
        figure_entry(
            3,
            images=images,
            sample_sizes={
                "repetitions": reps,
                "afpo_generations": int(_cfg(ctx).get("afpo_generations", 0)),
            },
            compare=paper_compare(3, ours),
            **V.combine(parts, " ".join(p.rule + "." for p in parts)).fields(),
            notes=(
                ""
                if len(below) == 4
                else f"Joint AFPO training is not below isolated training on {4 - len(below)} "
                "of the 4 bodies here, unlike the paper."
            )
            + td3_note,
        )
    )
    # -- Fig. 4
    names = {format_body(named_body(b)): b for b in BODIES}
    s_all, t_all, body_all, combo_rows = [], [], [], []
    for combo in combinations(ctx):
        name = _combo_name(combo)
        doc = S.read_assessment(out / "students" / name)
        a = S.assessment_arrays(doc)
        for i, text in enumerate(a["body"]):
            b = names.get(text, text)
            s_all.append(a["student"][i])
            t_all.append(a["teacher"][i])
            body_all.append(b)
            combo_rows.append([name, b, a["teacher"][i], a["student"][i], a["verdict"][i]])
    s_all, t_all, body_all = np.array(s_all), np.array(t_all), np.array(body_all)
    rel = St.relative_performance(s_all, t_all)
    for row, v in zip(combo_rows, rel.values, strict=True):
        row.insert(4, v)
    S.write_csv(
        out / "tables" / "fig4_combinations.csv",
        [
            "combination",
            "body",
            "teacher_fitness",
            "student_fitness",
            "relative_performance",
            "ranksum_verdict",
        ],
        combo_rows,
    )
    plt = S.plt()
    fig, ax = plt.subplots(figsize=(5.5, 4), dpi=110)
    means, ses, stats, bar_rows, v4_rows = [], [], [], [], []
    n_combo = len(combinations(ctx))
    for b in BODIES:
        sel = body_all == b
        m, se = St.mean_se(rel.values[sel])
        means.append(float(m))
        ses.append(float(se))
        t = St.ttest_1samp(rel.values[sel], 1.0, name=f"{b}: ratio vs 1")
        w = St.signed_rank(s_all[sel], t_all[sel], name=f"{b}: student - teacher")
        stats += [t.as_dict(), w.as_dict()]
        bar_rows.append([b, int(sel.sum()), m, se, t.p, w.p])
        v4_rows.append((b, float(m), t.p, w.p, float(np.nanmean(t_all[sel]))))
    ax.bar(range(4), means, yerr=ses, capsize=4, color=[f"C{k}" for k in range(4)])
    ax.axhline(1.0, ls=":", c="k", lw=1)
    ax.set_xticks(range(4), [b.capitalize() for b in BODIES])
    ax.set_ylabel("relative performance (mean +/- SE)")
    ax.set_title(f"{n_combo} combinations distilled into Global FC", fontsize=9)
    img4 = S.save(fig, out / "figures" / "fig4_bars.png")
    S.write_csv(
        out / "tables" / "fig4_bars.csv",
        ["body", "n", "mean_ratio", "se", "p_ttest", "p_signed_rank"],
        bar_rows,
    )
    differs = V.fig4_below(v4_rows)
    d = ctx.settings("distill")
    still4 = S.standing_still(ctx, int(_cfg(ctx).get("max_decisions", d.get("max_decisions", 0))))
    ours4 = {
        "combinations": f"{n_combo} (of {reps}^4 = {reps**4})",
        "replays per champion": str(d.get("episodes")),
        "training steps": f"{d.get('steps')} (batch 128, lr 0.001)",
        "mean relative performance per body": ", ".join(
            f"{b} {S.fmt(m, 4)} +/- {S.fmt(se, 2)}"
            for b, m, se in zip(BODIES, means, ses, strict=True)
        ),
    }
    figures.append(
        figure_entry(
            4,
            caption=f"{figure_entry(4)['caption']} Here: {rel.label}.",
            images=[img4],
            sample_sizes={"combinations": n_combo, "runs_per_body": int(d.get("assess_runs", 10))},
            stats=stats,
            compare=paper_compare(4, ours4),
            **V.fig4(v4_rows, n_combo, still4).fields(),
            notes=(
                f"The student is significantly below its teacher on {', '.join(differs)} "
                "(t-test and signed-rank p < .05), unlike the paper."
                if differs
                else ""
            ),
            ratio=rel.label,
        )
    )
    return {
        "figures": figures,
        "runs": {"runs": ctx.rel(_base(ctx)), "students": ctx.rel(out / "students")},
        "configs": {"fixed_bodies": _cfg(ctx), "distill": ctx.settings("distill")},
    }
