"""Study `unseen` (the paper's Figs. 10-11): the full-map students on bodies the map never saw.

Stages (names shared with other studies run once):

* `map`, `students/full_<model>` for each model (Global FC, Global Tx, Modular FC): the shared map
  and its full-map students (made here when the study runs alone).
* `unseen/bodies`: `pairs` random elite pairs, the bodies on the one-voxel-at-a-time paths
  between them that obey the map's validity rule and are no map body up to translation
  (`experiments.unseen.unseen_bodies`), each with its transition step (cells changed from the
  first elite) and the closest map body (Hamming distance; the fitter elite on ties). Written to
  `data/bodies.json`; the `finetune` study reuses it.
* `unseen/closest`, `unseen/full_<model>`: `runs` noisy episodes per unseen body of the closest
  elite's own controller (the baseline) and of each student; `data/<name>.json`.
* `unseen/pair_elite`: the same for the nearer of the body's two pair elites (the path's own
  end: the paper's "closest body" read another way, `distill.unseen.nearer_pair_elite`), with the
  baseline's seeds, so a body whose closest elite is a pair elite gets the same episodes. It is
  a second view of the baseline, beside the paper's comparison, never in its verdict.
* `unseen/study`: Fig. 10 (the map with the example pair marked; the transition curve, mean +/- SE
  over the runs, of the three students and the baseline) and Fig. 11 (per model: student vs
  baseline fitness, the count above the diagonal, the mean ratio and the one-sided t-test that it
  is > 1, as the paper; next to it the offset-free one-sided signed-rank test of student -
  baseline).

The seeds are those of `morphdistill unseen` (bodies: spawn key 0, the student: 1, the baseline: 2)
so `commands.txt`'s `morphdistill unseen ...` lines give the same numbers for each student.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill.distill.unseen import model_comparison  # the numbers of `morphdistill unseen`
from morphdistill.experiments.framework import Context, Stage, student_name
from morphdistill.experiments.shared import map_stage, standing_still, student_stage
from morphdistill.fileio import atomic_write_text
from morphdistill.names import CONTROLLER_KINDS

NAME = "unseen"
FIGURES = (10, 11)
MODELS = CONTROLLER_KINDS
MODEL_LABEL = {"global_fc": "Global FC", "global_tx": "Global Tx", "modular_fc": "Modular FC"}
BASELINE = "closest"
PAIR_BASELINE = "pair_elite"
# the planned share of unseen bodies whose nearer pair elite is not their closest elite (51 of
# 371 on the 5,000-generation map of docs/reproduction.md): the pair stage runs only those
PAIR_DIFFER = 0.15


def settings(ctx: Context) -> dict[str, Any]:
    """[<preset>.unseen]: pairs, runs, models (all three by default), remedies (name -> extra
    distill config keys, from [<preset>.unseen.remedies.NAME] tables; none by default)."""
    s = {"pairs": 30, "runs": 10, "models": list(MODELS), "remedies": {}, **ctx.settings("unseen")}
    s["remedies"] = {k: dict(v) for k, v in s["remedies"].items()}
    bad = [m for m in s["models"] if m not in MODELS]
    if bad:
        from morphdistill.experiments.framework import StudyError

        raise StudyError(f"[unseen] models must be among {', '.join(MODELS)}; got {bad}")
    return s


def data_dir(ctx: Context) -> Path:
    return ctx.study_dir(NAME) / "data"


def _map_eval_options(ctx: Context) -> dict[str, Any]:
    """Task, backend and episode length of the map (the teachers were scored that way)."""
    from morphdistill.search.runner import read_run_config

    _, cfg = read_run_config(ctx.map_dir)
    return {"task": cfg.task, "backend": cfg.backend, "max_decisions": cfg.max_decisions or None}


def bodies_stage(ctx: Context) -> Stage:
    """The unseen bodies between `pairs` elite pairs of the shared map (`data/bodies.json`)."""
    s = settings(ctx)

    def run(c: Context) -> dict[str, Any]:
        from morphdistill import bodies as B
        from morphdistill.distill.teachers import load_map
        from morphdistill.distill.unseen import unseen_bodies

        elites = load_map(c.map_dir)
        rng = np.random.default_rng(np.random.SeedSequence(c.seed, spawn_key=(0,)))
        u = unseen_bodies(elites.bodies, elites.fitness, int(s["pairs"]), rng)
        doc = {
            "pairs": [
                [B.format_body(elites.bodies[i]), B.format_body(elites.bodies[j])]
                for i, j in u.pairs
            ],
            "pair_cells": [
                [elites.cells[i].tolist(), elites.cells[j].tolist()] for i, j in u.pairs
            ],
            "bodies": [
                {
                    "body": B.format_body(u.bodies[k]),
                    "pair": int(u.pair[k]),
                    "step": int(u.step[k]),
                    "closest": int(u.closest[k]),
                    "closest_body": B.format_body(elites.bodies[u.closest[k]]),
                    "closest_fitness": float(elites.fitness[u.closest[k]]),
                    "distance": int(u.distance[k]),
                    "cell": list(B.descriptors(u.bodies[k])),
                }
                for k in range(len(u.bodies))
            ],
        }
        out = data_dir(c)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "bodies.json", json.dumps(doc, indent=1))
        return {"pairs": len(u.pairs), "unseen_bodies": len(u.bodies)}

    return Stage(f"{NAME}/bodies", run, cost=0.1, needs=("map",))


def read_bodies(ctx: Context) -> dict[str, Any]:
    return json.loads((data_dir(ctx) / "bodies.json").read_text())


def _eval_stage(ctx: Context, name: str, commands: tuple[str, ...] = ()) -> Stage:
    """`runs` episodes of one controller (a student, or each body's closest elite) per body."""
    s = settings(ctx)
    from morphdistill.experiments import plan as P

    kind = (
        "global_tx" if "global_tx" in name else "modular_fc" if "modular" in name else "global_fc"
    )
    n = P.UNSEEN_PER_PAIR * int(s["pairs"])  # unseen bodies: not known before the map exists
    cost = (
        n * int(s["runs"]) * P.episode_s(ctx.task, kind, ctx.settings("map").get("max_decisions"))
    )

    def run(c: Context) -> dict[str, Any]:
        from morphdistill import bodies as B
        from morphdistill.controllers import load_controller
        from morphdistill.distill.teachers import load_map
        from morphdistill.evaluation import evaluate

        doc = read_bodies(c)
        bodies = [B.parse_body(b["body"]) for b in doc["bodies"]]
        opts = _map_eval_options(c)
        ids = None
        if name in (BASELINE, PAIR_BASELINE):
            elites = load_map(c.map_dir)
            idx = np.array([b["closest"] for b in doc["bodies"]], np.int64)
            if name == PAIR_BASELINE:
                # where the pair elite is the closest elite the episodes are the baseline's
                # (same controller, body and streams): only the others are run
                pair = pair_elites(doc, elites)[0]
                ids = np.flatnonzero(pair != idx)
                idx = pair[ids]
                bodies = [bodies[i] for i in ids]
            params = elites.params[idx]
            kind, key = "global_fc", 2
        else:
            kind, p, _ = load_controller(c.student_dir(name) / "student.npz")
            params, key = np.tile(p, (len(bodies), 1)), 1
        from morphdistill.distill.train import torch_threads

        # Global Tx / Modular FC run one tiny torch forward per robot: torch's default
        # intra-op threads make each ~50x slower on a busy machine (measured here: 300 vs 5 ms)
        with c.executor() as ex, torch_threads(1):
            res = evaluate(
                opts["task"],
                bodies,
                params,
                kind=kind,
                repeats=int(s["runs"]),
                seed=np.random.SeedSequence(c.seed, spawn_key=(key,)),
                executor=ex,
                backend=opts["backend"],
                max_decisions=opts["max_decisions"],
                body_ids=ids,
            )
        rets = [[None if not np.isfinite(x) else float(x) for x in row] for row in res.returns]
        errors = list(res.errors)
        if ids is not None:  # the whole set: the baseline's episodes where the elite is the same
            base = json.loads((data_dir(c) / f"{BASELINE}.json").read_text())
            whole, whole_errors = base["returns"], base["errors"]
            for j, i in enumerate(ids):
                whole[i], whole_errors[i] = rets[j], errors[j]
            rets, errors, bodies = whole, whole_errors, doc["bodies"]
        out = {"controller": name, "kind": kind, "returns": rets, "errors": errors}
        atomic_write_text(data_dir(c) / f"{name}.json", json.dumps(out))
        out_run = {"bodies": len(bodies), "failed": int(sum(e is not None for e in errors))}
        if ids is not None:
            out_run["run"] = len(ids)  # the bodies whose pair elite is not the closest elite
        return out_run

    # the map's settings (and, for the baseline, its elites), the bodies, the student; the pair
    # baseline reuses the closest elite's episodes
    if name == PAIR_BASELINE:
        needs = ("map", f"{NAME}/bodies", f"{NAME}/{BASELINE}")
        cost *= PAIR_DIFFER
    elif name == BASELINE:
        needs = ("map", f"{NAME}/bodies")
    else:
        needs = ("map", f"{NAME}/bodies", f"students/{name}")
    return Stage(f"{NAME}/{name}", run, cost=cost, commands=commands, needs=needs)


def pair_elites(doc: dict[str, Any], elites) -> tuple[np.ndarray, np.ndarray]:
    """((U,) map index, (U,) Hamming distance) of each unseen body's nearer pair elite."""
    from morphdistill import bodies as B
    from morphdistill.distill.unseen import nearer_pair_elite

    index = {B.format_body(b): i for i, b in enumerate(elites.bodies)}
    pairs = [[index[a], index[b]] for a, b in doc["pairs"]]
    ends = np.array([pairs[b["pair"]] for b in doc["bodies"]], np.int64).reshape(-1, 2)
    bodies = np.array([B.parse_body(b["body"]) for b in doc["bodies"]], np.int8)
    return nearer_pair_elite(bodies.reshape(-1, 5, 5), elites.bodies, ends, elites.fitness)


def remedy_student(rname: str) -> str:
    """The shared folder name of a remedy's full-map Global FC (the scaling study's too)."""
    return f"full_global_fc_{rname}"


def stages(ctx: Context) -> list[Stage]:
    s = settings(ctx)
    students = [student_name("top:100%", m) for m in s["models"]]
    students += [remedy_student(r) for r in s["remedies"]]
    out = [map_stage(ctx)]
    out += [student_stage(ctx, "top:100%", m) for m in s["models"]]
    out += [
        student_stage(ctx, "top:100%", "global_fc", remedy_student(r), extra)
        for r, extra in s["remedies"].items()
    ]
    out.append(bodies_stage(ctx))
    out.append(_eval_stage(ctx, BASELINE))
    out.append(_eval_stage(ctx, PAIR_BASELINE))
    md = ctx.settings("map").get("max_decisions")
    for n in students:
        # the equivalent one-student command (same seeds: the same numbers for that student)
        cmd = (
            f"morphdistill unseen --map {ctx.rel(ctx.map_dir)} --student "
            f"{ctx.rel(ctx.student_dir(n))} --pairs {s['pairs']} --runs {s['runs']} "
            f"--seed {ctx.seed}"
            + (f" --max-decisions {md}" if md else "")
            + f" --out {ctx.rel(ctx.study_dir(NAME) / 'cli' / n)}"
        )
        out.append(_eval_stage(ctx, n, (cmd,)))
    return out


# ---- summary ------------------------------------------------------------------------------------
def _returns(ctx: Context, name: str) -> np.ndarray:
    doc = json.loads((data_dir(ctx) / f"{name}.json").read_text())
    return np.array([[np.nan if x is None else x for x in row] for row in doc["returns"]], float)


def example_pair(doc: dict[str, Any]) -> int:
    """The pair whose path holds the most unseen bodies (the first such pair on ties): the
    longest transition curve, as the paper's example (10 steps) was."""
    counts = np.bincount([b["pair"] for b in doc["bodies"]], minlength=len(doc["pairs"]))
    return int(np.argmax(counts))


def _verdict_11(cmps: dict[str, dict[str, Any]]) -> Any:
    from morphdistill.experiments import verdicts as V

    parts = [
        V.fig11_student(
            MODEL_LABEL[m], c["ttest"].p, c["signed_rank"].p, c["above"], c["n"], c["mean_ratio"]
        )
        for m, c in cmps.items()
    ]
    return V.combine(parts, V.FIG11_RULE)


def _plot_10(ctx, doc, k, curves, out: Path) -> list[str]:
    from morphdistill import stats as S
    from morphdistill.experiments.shared import map_plot, plt, save

    pyplot = plt()
    fig, axes = pyplot.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [1, 1.4]})
    cells = np.array(doc["pair_cells"][k], float).reshape(-1, 2)
    map_plot(axes[0], ctx.map_dir, cells, title=f"the example pair (pair {k}) marked x")
    idx = [i for i, b in enumerate(doc["bodies"]) if b["pair"] == k]
    steps = np.array([doc["bodies"][i]["step"] for i in idx])
    order = np.argsort(steps, kind="stable")
    ax = axes[1]
    for name, rets in curves.items():
        m, se = S.mean_se(rets[idx][order], axis=1)
        label = "closest map controller" if name == BASELINE else f"distilled {name}"
        ls = "--" if name == BASELINE else "-"
        ax.plot(steps[order], m, ls, marker="o", ms=3, label=label)
        ax.fill_between(steps[order], m - se, m + se, alpha=0.2)
    ax.set_xlabel("transition step (cells changed from the first elite)")
    ax.set_ylabel("fitness (mean +/- SE)")
    ax.legend(fontsize=8)
    ax.set_title(f"{len(idx)} unseen bodies between the pair", fontsize=9)
    fig.tight_layout()
    return [save(fig, out / "fig10_transition.png")]


def _plot_11(cmps, data, labels, out: Path) -> list[str]:
    from morphdistill.experiments.shared import plt, save

    pyplot = plt()
    n = len(cmps)
    fig, axes = pyplot.subplots(1, n, figsize=(4.2 * n, 4.2), squeeze=False)
    for ax, (m, c) in zip(axes[0], cmps.items(), strict=True):
        s, b = data[m]
        ok = np.isfinite(s) & np.isfinite(b)
        ax.scatter(b[ok], s[ok], s=10, alpha=0.7)
        both = np.concatenate([s[ok], b[ok]])
        lo, hi = (float(both.min()), float(both.max())) if len(both) else (0.0, 1.0)
        pad = 0.05 * (hi - lo) or 0.01
        ax.plot([lo - pad, hi + pad], [lo - pad, hi + pad], "k:", lw=1)
        ax.set_xlim(lo - pad, hi + pad)
        ax.set_ylim(lo - pad, hi + pad)
        ax.set_xlabel("closest map controller fitness")
        ax.set_ylabel(f"distilled {labels[m]} fitness")
        ax.set_title(
            f"{labels[m]}: {c['above']} of {c['n']} above the diagonal\nmean ratio "
            f"{c['mean_ratio']:.3f}, t-test p = {c['ttest'].p:.3g}",
            fontsize=9,
        )
    fig.tight_layout()
    return [save(fig, out / "fig11_scatter.png")]


def _gifs(ctx: Context, doc, k: int, out: Path) -> list[str]:
    """The full-map Global FC (or the first student) and the closest elite on the middle unseen
    body of the example pair."""
    from morphdistill import bodies as B
    from morphdistill.controllers import load_controller
    from morphdistill.distill.teachers import load_map
    from morphdistill.sim import get_task
    from morphdistill.viz.robots import episode_gif

    s = settings(ctx)
    idx = [i for i, b in enumerate(doc["bodies"]) if b["pair"] == k]
    if not idx:
        return []
    i = sorted(idx, key=lambda j: doc["bodies"][j]["step"])[len(idx) // 2]
    body = B.parse_body(doc["bodies"][i]["body"])
    opts = _map_eval_options(ctx)
    task = get_task(opts["task"])
    student = student_name("top:100%", s["models"][0])
    kind, params, _ = load_controller(ctx.student_dir(student) / "student.npz")
    elites = load_map(ctx.map_dir)
    made = []
    for tag, ckind, cparams in (
        (student, kind, params),
        (BASELINE, "global_fc", elites.params[doc["bodies"][i]["closest"]]),
    ):
        path = out / f"unseen_{tag}.gif"
        episode_gif(
            path, task, body, ckind, cparams, ctx.seed, opts["backend"], opts["max_decisions"]
        )
        made.append(f"gifs/{path.name}")
    return made


def _held_out_comparisons(
    ctx: Context, doc: dict[str, Any], s: dict[str, Any], fits: dict, base_fit: np.ndarray
) -> dict[str, dict[str, Any]]:
    """A remedy that trains on bodies besides its teachers' (`distill.augment`) may have seen
    some test bodies: for each such remedy, its comparison on the test bodies it never trained
    on, beside the paper's Global FC on the same bodies (`"<label> on <remedy>'s held-out"`)."""
    from morphdistill import bodies as B
    from morphdistill.distill.run import trained_bodies

    keys = [B.body_key(B.parse_body(b["body"])) for b in doc["bodies"]]
    out: dict[str, dict[str, Any]] = {}
    for r in s["remedies"]:
        seen = trained_bodies(ctx.student_dir(remedy_student(r)))
        keep = np.array([k not in seen for k in keys], bool)
        if keep.all():
            continue
        tag = f"held out of {r} ({int(keep.sum())} of {len(keep)} bodies)"
        out[f"Global FC + {r}, {tag}"] = model_comparison(
            fits[f"global_fc+{r}"][keep], base_fit[keep], f"global_fc+{r} {tag}"
        )
        if "global_fc" in fits:
            out[f"Global FC, {tag}"] = model_comparison(
                fits["global_fc"][keep], base_fit[keep], f"global_fc {tag}"
            )
    return out


def summarize(ctx: Context) -> dict[str, Any]:
    from morphdistill import bodies as B
    from morphdistill.experiments.paper import figure_entry, paper_compare
    from morphdistill.experiments.shared import write_csv

    s = settings(ctx)
    root = ctx.study_dir(NAME)
    doc = read_bodies(ctx)
    students = {m: student_name("top:100%", m) for m in s["models"]}
    base = _returns(ctx, BASELINE)
    rets = {m: _returns(ctx, n) for m, n in students.items()}
    base_fit = np.nanmean(base, axis=1) if base.size else np.zeros(0)
    fits = {m: np.nanmean(r, axis=1) if r.size else np.zeros(0) for m, r in rets.items()}
    cmps = {m: model_comparison(fits[m], base_fit, MODEL_LABEL[m]) for m in s["models"]}
    # remedies (extra full-map Global FC students): beside the paper's, never in its verdict
    labels = dict(MODEL_LABEL)
    cmps_all = dict(cmps)
    for r in s["remedies"]:
        key = f"global_fc+{r}"
        labels[key] = f"Global FC + {r}"
        fits[key] = np.nanmean(_returns(ctx, remedy_student(r)), axis=1)
        cmps_all[key] = model_comparison(fits[key], base_fit, labels[key])
    held = _held_out_comparisons(ctx, doc, s, fits, base_fit)
    n_bodies = len(doc["bodies"])
    # the baseline read as the path's own end: a second view, never in the verdict
    from morphdistill.distill.teachers import load_map

    elites = load_map(ctx.map_dir)
    pair_idx, pair_dist = pair_elites(doc, elites)
    pair_fit = np.nanmean(_returns(ctx, PAIR_BASELINE), axis=1) if n_bodies else np.zeros(0)
    vs_pair = {
        m: model_comparison(fits[m], pair_fit, f"{labels[m]} vs pair elite") for m in cmps_all
    }

    # tables
    write_csv(
        root / "tables" / "unseen_bodies.csv",
        ["body", "pair", "step", "distance", "closest_body", "closest_fitness", "closest_now"]
        + ["pair_elite_body", "pair_elite_distance", "pair_elite_now"]
        + [f"{m}_fitness" for m in cmps_all],
        [
            [
                b["body"],
                b["pair"],
                b["step"],
                b["distance"],
                b["closest_body"],
                b["closest_fitness"],
                base_fit[i],
                B.format_body(elites.bodies[pair_idx[i]]),
                int(pair_dist[i]),
                pair_fit[i],
            ]
            + [fits[m][i] for m in cmps_all]
            for i, b in enumerate(doc["bodies"])
        ],
    )
    write_csv(
        root / "tables" / "unseen_summary.csv",
        ["model", "n", "above_diagonal", "mean_ratio", "ratio", "t", "p_ttest_greater", "p_signed"],
        [
            [
                m,
                c["n"],
                c["above"],
                c["mean_ratio"],
                c["ratio_kind"],
                c["ttest"].statistic,
                c["ttest"].p,
                c["signed_rank"].p,
            ]
            for m, c in [
                *cmps_all.items(),
                *held.items(),
                *((f"{m} vs pair elite", c) for m, c in vs_pair.items()),
            ]
        ],
    )
    # Fig. 10
    k = example_pair(doc) if n_bodies else 0
    idx = [i for i, b in enumerate(doc["bodies"]) if b["pair"] == k]
    curves = {BASELINE: base, **{students[m]: rets[m] for m in s["models"]}}
    images10 = _plot_10(ctx, doc, k, curves, root / "figures") if idx else []
    gifs = _gifs(ctx, doc, k, root / "gifs") if idx else []
    steps_better = {
        m: int((np.nanmean(rets[m][idx], axis=1) > np.nanmean(base[idx], axis=1)).sum())
        for m in s["models"]
    }
    steps_worse = {
        m: int((np.nanmean(rets[m][idx], axis=1) < np.nanmean(base[idx], axis=1)).sum())
        for m in s["models"]
    }
    from morphdistill.experiments import verdicts as V

    still = standing_still(ctx, _map_eval_options(ctx)["max_decisions"] or 0)
    pair_fits = [np.nanmean(base[idx], axis=1)] + [
        np.nanmean(rets[m][idx], axis=1) for m in s["models"]
    ]
    v10 = V.fig10(
        {MODEL_LABEL[m]: steps_better[m] for m in s["models"]},
        len(idx),
        any(V.moving(float(x), still) for f in pair_fits for x in f),
    )
    n10 = ""
    if v10.verdict == "differs":
        n10 = (
            "on the example pair the distilled controllers beat the closest map controller on "
            "fewer than half of the transition steps; the paper's students are never worse and "
            "better on most steps"
        )
    ours10 = {
        "evaluations per body": str(s["runs"]),
        "student vs closest elite": "; ".join(
            f"{MODEL_LABEL[m]} better on {steps_better[m]}, worse on {steps_worse[m]} of "
            f"{len(idx)} steps"
            for m in s["models"]
        ),
    }
    fig10 = figure_entry(
        10,
        caption_ours=None,
        images=images10,
        gifs=gifs,
        sample_sizes={"unseen bodies on the pair": len(idx), "runs per body": int(s["runs"])},
        compare=paper_compare(10, ours10),
        **v10.fields(),
        notes=n10,
    )
    fig10["caption"] = (
        f"Left: the map, the example pair (the pair with the most unseen bodies, {len(idx)}) "
        f"marked x. Right: fitness of the full-map students and of the closest map controller on "
        f"each unseen body between them, mean +/- SE of {s['runs']} noisy episodes. GIFs: "
        f"{MODEL_LABEL[s['models'][0]]} and the closest elite's controller on the middle body."
    )
    fig10.pop("caption_ours", None)
    # Fig. 11
    images11 = _plot_11(
        cmps_all, {m: (fits[m], base_fit) for m in cmps_all}, labels, root / "figures"
    )
    v11 = _verdict_11(cmps)
    n11 = ""
    if v11.verdict == "differs":
        n11 = (
            "the paper's full-map students beat the closest map controller on 246-267 of 357 "
            "unseen bodies with p < .001; here: " + v11.evidence + "."
        )
    label = next(iter(cmps.values()))["ratio_label"] if cmps else ""
    shifted = any(c["ratio_kind"] == "shifted" for c in cmps.values())
    above = " / ".join(f"{cmps[m]['above']}" if m in cmps else "not run" for m in MODELS)
    ours11 = {
        "pairs": str(len(doc["pairs"])),
        "unseen bodies": str(n_bodies),
        "above the diagonal (Global FC / Global Tx / Modular FC)": f"{above} of {n_bodies}",
        "mean ratio student / closest elite": " / ".join(
            f"{cmps[m]['mean_ratio']:.4f}" if m in cmps else "not run" for m in MODELS
        )
        + (" (shifted ratio, offset -10: not comparable to the paper's 1.5)" if shifted else ""),
        "one-sided t-test (mean ratio > 1)": " / ".join(
            f"p = {cmps[m]['ttest'].p:.3g}" if m in cmps else "not run" for m in MODELS
        ),
        "one-sided signed-rank (student - closest > 0)": " / ".join(
            f"p = {cmps[m]['signed_rank'].p:.3g}" if m in cmps else "not run" for m in MODELS
        ),
    }
    for m in cmps_all:
        if m not in cmps:
            c = cmps_all[m]
            ours11[f"remedy: {labels[m]} (full map)"] = (
                f"{c['above']} of {c['n']} above the diagonal, mean ratio {c['mean_ratio']:.4f}, "
                f"t-test p = {c['ttest'].p:.3g}, signed-rank p = {c['signed_rank'].p:.3g}"
            )
    same = int((pair_idx == np.array([b["closest"] for b in doc["bodies"]], np.int64)).sum())
    ours11["against the nearer pair elite instead (the path's own end; never in the verdict)"] = (
        f"it is the closest elite on {same} of {n_bodies} bodies; "
        + "; ".join(
            f"{labels[m]} above on {c['above']} of {c['n']}, mean ratio {c['mean_ratio']:.4f}, "
            f"t-test p = {c['ttest'].p:.3g}"
            for m, c in vs_pair.items()
        )
    )
    for m, c in held.items():
        ours11[m] = (
            f"{c['above']} of {c['n']} above the diagonal, mean ratio {c['mean_ratio']:.4f}, "
            f"t-test p = {c['ttest'].p:.3g}"
        )
    fig11 = figure_entry(
        11,
        images=images11,
        sample_sizes={
            "pairs": len(doc["pairs"]),
            "unseen bodies": n_bodies,
            "runs per body": int(s["runs"]),
        },
        stats=[
            x for c in cmps_all.values() for x in (c["ttest"].as_dict(), c["signed_rank"].as_dict())
        ],
        compare=paper_compare(11, ours11),
        **v11.fields(),
        notes=n11,
    )
    fig11["caption"] = (
        f"Each full-map student against the closest map controller on the {n_bodies} unseen "
        f"bodies of {len(doc['pairs'])} pairs (fitness = mean of {s['runs']} noisy episodes); "
        f"points above the dotted diagonal: the student is better. Ratio: {label}."
    )
    return {
        "figures": [fig10, fig11],
        "configs": {"unseen": s, "evaluation": _map_eval_options(ctx)},
        "runs": {
            "map": "../map" if ctx.kind == "reproduce" else "map",
            **{
                n: (f"../students/{n}" if ctx.kind == "reproduce" else f"students/{n}")
                for n in [*students.values(), *map(remedy_student, s["remedies"])]
            },
        },
    }
