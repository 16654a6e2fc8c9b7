"""Side-by-side comparison of distillation recipes on one map, and the diagnosis of issue 12.

    morphdistill compare --map MAP --out DIR [--episodes 10] [--runs 10]
        [--assess-bodies 0] [--remedies paper,actuators,...] [--diagnose] [--unseen paper,best]
        [--workers 2] [--seed 0]

1. `DIR/paper`: the paper's recipe (float64) records the dataset once (`--episodes` per teacher).
2. Every other remedy is a fork of it (`run.fork_run`: the same dataset file, hard-linked) with
   the remedy's config (`REMEDIES`), trained with `resume_distill` (DAgger rounds included).
3. Each student is assessed (`assess`) on the same bodies with the same teacher runs: the
   teachers' returns are measured once, by the first assessment, and reused.
4. `--diagnose` writes `DIR/diagnosis.json`: per-teacher validation error of the paper student
   against teacher fitness, body size and weight-space position, single-teacher students as the
   control, and the distance of the student's observations to the nearest recorded teacher
   observation per decision of the episode (compounding error), beside the teacher's own.
5. `--unseen NAMES` runs `unseen` (10 pairs) for those students.

`DIR/summary.json` and `DIR/summary.md` hold the table. Nothing here is used by the pipeline; it
is the measurement behind `docs/distill.md` (issue 12).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import time
from pathlib import Path

import numpy as np

from morphdistill.runs import CONFIG_FILE, METRICS_FILE, UNSEEN_FILE

log = logging.getLogger("morphdistill.distill")

# Each remedy: config values over the paper recipe (the dataset is shared, so no recording field).
REMEDIES: dict[str, dict] = {
    "paper": {},
    "paper_f32": {"dtype": "float32"},
    "actuators": {"dtype": "float32", "loss": "actuators"},
    "balanced": {"dtype": "float32", "sampling": "per_teacher"},
    "wide": {"dtype": "float32", "model": "global_fc_w256_d2"},
    "wide_act": {"dtype": "float32", "model": "global_fc_w256_d2", "loss": "actuators"},
    "longer": {"dtype": "float32", "steps": "3x"},
    "wide_act_long": {
        "dtype": "float32",
        "model": "global_fc_w256_d2",
        "loss": "actuators",
        "steps": "3x",
    },
    "wider_act": {"dtype": "float32", "model": "global_fc_w512_d2", "loss": "actuators"},
    "deeper_act": {"dtype": "float32", "model": "global_fc_w256_d3", "loss": "actuators"},
    "paper_cos": {"lr_decay_steps": "1x"},
    "wide_act_cos": {
        "dtype": "float32",
        "model": "global_fc_w256_d2",
        "loss": "actuators",
        "lr_decay_steps": "1x",
    },
    "wider_act_cos": {
        "dtype": "float32",
        "model": "global_fc_w512_d2",
        "loss": "actuators",
        "lr_decay_steps": "1x",
    },
    "modular": {"dtype": "float32", "model": "modular_fc"},
    "tx_short": {"dtype": "float32", "model": "global_tx", "steps": "0.05x"},
    "dagger": {
        "dtype": "float32",
        "model": "global_fc_w256_d2",
        "loss": "actuators",
        "dagger_iters": 2,
        "dagger_episodes": 1,
        "dagger_steps": "0.2x",
    },
}


def remedy_values(name: str, base_steps: int) -> dict:
    """The config values of remedy `name`; "Kx" step counts are K times the base steps.

    `recipe:NAME` is the named recipe of `presets/distill.toml` (`distill --recipe NAME`), so the
    recipe a user runs is measured as such; its run folder is `recipe-NAME`.
    """
    if name.startswith("recipe:"):
        from morphdistill.distill.config import recipe_values

        return recipe_values(name.removeprefix("recipe:"))
    if name not in REMEDIES:
        raise SystemExit(f"unknown remedy {name!r}; known: {', '.join(REMEDIES)}, recipe:NAME")
    out = {}
    for k, v in REMEDIES[name].items():
        out[k] = (
            max(1, round(float(v[:-1]) * base_steps))
            if k in ("steps", "dagger_steps", "lr_decay_steps") and isinstance(v, str)
            else v
        )
    return out


def remedy_folder(out: Path, name: str) -> Path:
    """The run folder of remedy `name` under `out` (`recipe:NAME` -> `recipe-NAME`)."""
    return out / name.replace(":", "-")


def _ex(workers: int):
    from morphdistill.evaluation.executors import make_executor

    return make_executor("process" if workers > 1 else "serial", workers=workers)


def per_teacher_error(run: Path) -> dict[str, np.ndarray]:
    """The student's validation MSE per teacher, over all 25 slots and over actuator slots."""
    import torch

    from morphdistill.controllers import load_controller, make_model
    from morphdistill.distill.dataset import active_mask, load_dataset

    data = load_dataset(run / "dataset.h5")
    kind, params, _ = load_controller(run / "student.npz")
    model = make_model(kind, params)
    with torch.no_grad():
        pred = model(torch.from_numpy(data.obs_val)).numpy()
    err2 = (pred - data.act_val) ** 2
    mask = active_mask(data.obs_val)
    t = len(data.teachers)
    who = data.teacher_val
    n = np.bincount(who, minlength=t)
    all_ = np.bincount(who, err2.mean(axis=1), minlength=t) / np.maximum(n, 1)
    act = np.bincount(who, (err2 * mask).sum(axis=1), minlength=t) / np.maximum(
        np.bincount(who, mask.sum(axis=1), minlength=t), 1
    )
    return {"mse_all": all_, "mse_actuators": act, "n_val": n}


def nearest_distance(query: np.ndarray, ref: np.ndarray, chunk: int = 512) -> np.ndarray:
    """Euclidean distance of each row of `query` to its nearest row of `ref`."""
    ref2 = (ref**2).sum(axis=1)
    out = np.empty(len(query))
    for s in range(0, len(query), chunk):
        q = query[s : s + chunk]
        d2 = (q**2).sum(axis=1)[:, None] - 2 * q @ ref.T + ref2[None]
        out[s : s + chunk] = np.sqrt(np.maximum(d2.min(axis=1), 0.0))
    return out


def diagnose(run: Path, out: Path, *, workers: int, n_drift: int = 40, episodes: int = 2) -> dict:
    """Issue 12's diagnosis of the student in `run` (see the module docstring)."""
    from scipy import stats

    from morphdistill.controllers import load_controller
    from morphdistill.distill.dataset import load_dataset
    from morphdistill.distill.run import read_run
    from morphdistill.evaluation import evaluate

    doc, cfg = read_run(run)
    data = load_dataset(run / "dataset.h5")
    th = data.teachers
    err = per_teacher_error(run)
    w = th.params
    lineage = np.linalg.norm(w - w.mean(axis=0), axis=1)  # distance to the teachers' mean weights
    dists = np.sqrt(np.maximum(((w[:, None] - w[None]) ** 2).sum(-1), 0))
    np.fill_diagonal(dists, np.inf)
    nearest_w = dists.min(axis=1)
    res: dict = {"run": str(run), "n_teachers": len(th)}
    feats = {
        "teacher_fitness": th.fitness,
        "voxels": th.cells[:, 0].astype(float),
        "active_voxels": th.cells[:, 1].astype(float),
        "weight_distance_to_mean": lineage,
        "weight_distance_to_nearest_teacher": nearest_w,
    }
    corr = {}
    for name, x in feats.items():
        for e in ("mse_all", "mse_actuators"):
            r = stats.spearmanr(x, err[e])
            corr[f"{e} vs {name}"] = {"spearman": float(r.statistic), "p": float(r.pvalue)}
    res["correlations"] = corr
    res["per_teacher"] = {k: v.tolist() for k, v in {**err, **feats}.items()}
    np.fill_diagonal(dists, np.nan)
    res["median_pairwise_weight_distance"] = float(np.nanmedian(dists))

    # compounding error: student vs teacher on the same bodies, distance to the teacher's
    # recorded training observations, per decision
    pick = np.unique(np.linspace(0, len(th) - 1, min(n_drift, len(th))).round().astype(int))
    kind, params, _ = load_controller(run / "student.npz")
    ex = _ex(workers)
    try:
        common = dict(
            repeats=episodes,
            record=True,
            executor=ex,
            backend=cfg.backend,
            max_decisions=cfg.max_decisions or None,
        )
        sub = th.subset(pick, th.spec)
        stu = evaluate(
            doc["task"],
            sub.bodies,
            np.tile(params, (len(pick), 1)),
            kind=kind,
            seed=np.random.SeedSequence(cfg.seed, spawn_key=(8, 0)),
            **common,
        )
        tea = evaluate(
            doc["task"],
            sub.bodies,
            sub.params,
            kind="global_fc",
            seed=np.random.SeedSequence(cfg.seed, spawn_key=(8, 1)),
            **common,
        )
    finally:
        ex.close()
    horizon = cfg.max_decisions or 100
    sums = {"student": np.zeros(horizon), "teacher": np.zeros(horizon)}
    counts = {"student": np.zeros(horizon), "teacher": np.zeros(horizon)}
    for j, t in enumerate(pick):
        ref = data.obs_train[data.teacher_train == t]
        for who, r in (("student", stu), ("teacher", tea)):
            for o, _ in r.transitions[j]:
                d = nearest_distance(o, ref)
                sums[who][: len(d)] += d
                counts[who][: len(d)] += 1
    drift = {k: (sums[k] / np.maximum(counts[k], 1)).tolist() for k in sums}
    res["drift"] = {
        "teachers": pick.tolist(),
        "episodes": episodes,
        "mean_distance_per_decision": drift,
        "episodes_alive_per_decision": {k: counts[k].tolist() for k in counts},
        "student_return": float(np.nanmean(stu.returns)),
        "teacher_return": float(np.nanmean(tea.returns)),
    }
    (out / "diagnosis.json").write_text(json.dumps(res, indent=1))
    return res


def single_teacher(
    run: Path, out: Path, teachers: list[int], *, steps: int, runs: int, workers: int
) -> list[dict]:
    """The control: a Global FC trained on one teacher's pairs only, per teacher in `teachers`;
    its validation MSE on that teacher and its assessment on that body, beside the full student's
    error on the same teacher."""
    from morphdistill.distill.assess import assess
    from morphdistill.distill.dataset import Recorded, load_dataset, write_dataset
    from morphdistill.distill.run import read_run, resume_distill
    from morphdistill.runs import write_config

    doc, cfg = read_run(run)
    data = load_dataset(run / "dataset.h5")
    full = per_teacher_error(run)
    rows = []
    for t in teachers:
        folder = out / f"single_{t}"
        if not (folder / "student.npz").exists():
            folder.mkdir(parents=True, exist_ok=True)
            tr, va = data.teacher_train == t, data.teacher_val == t
            obs = np.concatenate([data.obs_train[tr], data.obs_val[va]])
            act = np.concatenate([data.act_train[tr], data.act_val[va]])
            rec = Recorded(
                obs,
                act,
                np.zeros(len(obs), np.int32),
                np.zeros(len(obs), np.int32),
                data.teacher_returns[t : t + 1],
            )
            one = data.teachers.subset(np.array([t]), f"single:{t}")
            write_dataset(
                folder / "dataset.h5",
                rec,
                one,
                np.arange(tr.sum()),
                np.arange(tr.sum(), len(obs)),
                {"task": doc["task"], "spec": f"single:{t}"},
            )
            c = dataclasses.replace(cfg, dtype="float32", steps=steps, teachers="best:1")
            write_config(
                folder,
                dict(doc, n_teachers=1, config=dataclasses.asdict(c), single_teacher=int(t)),
            )
            resume_distill(folder)
        ex = _ex(workers)
        try:
            a = assess(folder, runs=runs, executor=ex)
        finally:
            ex.close()
        one_err = per_teacher_error(folder)
        rows.append(
            {
                "teacher": int(t),
                "fitness": float(data.teachers.fitness[t]),
                "single_mse_actuators": float(one_err["mse_actuators"][0]),
                "full_mse_actuators": float(full["mse_actuators"][t]),
                "single_verdict": a["bodies"][0]["verdict"],
                "single_student_fitness": a["bodies"][0]["student_fitness"],
                "teacher_fitness": a["bodies"][0]["teacher_fitness"],
            }
        )
    (out / "single_teacher.json").write_text(json.dumps(rows, indent=1))
    return rows


def build_parser():
    """The options of `python -m morphdistill.distill.compare` (= `morphdistill compare`)."""
    from morphdistill import validation as V

    p = V.ArgumentParser(prog="compare", description=__doc__.split("\n\n")[0])
    return add_options(p)


def add_options(p):
    """Add compare's options to parser `p`, on the validation layer (bounds in
    `validation.LIMITS["compare"]`): bad input is one line and exit 2 before any work."""
    from morphdistill import options
    from morphdistill import validation as V

    p.add_argument("--map", required=True, help="the explore run whose elites teach")
    p.add_argument("--out", required=True, help="the comparison folder (new, or one to continue)")
    p.add_argument(
        "--episodes", type=V.positive_int, default=10, help="episodes per teacher (default 10)"
    )
    p.add_argument(
        "--runs", type=V.positive_int, default=10, help="noisy runs per body when assessing"
    )
    options.add(p, "seed", seed=options.EPISODES["seed"])
    p.add_argument("--workers", type=V.positive_int, default=2, help="worker processes (default 2)")
    p.add_argument("--assess-bodies", type=V.nonneg_int, default=0, help="0: all teachers' bodies")
    p.add_argument("--remedies", default=",".join(REMEDIES))
    p.add_argument("--diagnose", action="store_true")
    p.add_argument("--single", default="", help="teacher ranks for single-teacher controls")
    p.add_argument("--unseen", default="", help="remedies to run unseen (10 pairs) for")
    p.add_argument("--unseen-runs", type=V.positive_int, default=10, help="runs per unseen body")
    options.add(
        p, "max_decisions", max_decisions={"default": 0, "help": "0: the task's 100 decisions"}
    )
    p.add_argument(
        "--steps", type=V.positive_int, default=100_000, help="base Adam steps (paper 100,000)"
    )
    return p


def main(argv: list[str] | None = None) -> int:
    p = build_parser()
    return run(p.parse_args(argv), p.error)


def run(args, error) -> int:
    """Run the comparison of parsed options `args`; `error(message)` reports bad input (exit 2)."""
    from morphdistill.configs import load_config
    from morphdistill.distill.assess import assess
    from morphdistill.distill.config import DistillConfig
    from morphdistill.distill.run import fork_run, read_run, resume_distill, run_distill
    from morphdistill.validation import check_new_folder, check_writable

    out = Path(args.out)
    # bad input is one line and exit 2 before anything is written or recorded (an unknown
    # remedy would otherwise surface only after the dataset's recording)
    from morphdistill.distill.config import DistillConfigError
    from morphdistill.distill.teachers import TeacherError, map_task

    try:
        map_task(args.map)
        base_cfg = load_config(
            DistillConfig,
            "paper",
            None,
            {
                "episodes": args.episodes,
                "seed": args.seed,
                "max_decisions": args.max_decisions,
                "steps": args.steps,
            },
        )
        for name in {*args.remedies.split(","), *args.unseen.split(",")} - {"", "paper"}:
            if not name.startswith("recipe:") and name not in REMEDIES:
                raise DistillConfigError(
                    f"unknown remedy {name!r}; known: {', '.join(REMEDIES)}, recipe:NAME"
                )
            remedy_values(name, args.steps)  # a recipe:NAME that does not exist
        ranks = [x.strip() for x in args.single.split(",") if x.strip()]
        if not all(x.isdigit() for x in ranks):
            raise DistillConfigError(
                f"--single must be teacher ranks (integers >= 0, comma-separated); got "
                f"{args.single!r}"
            )
    except (DistillConfigError, TeacherError) as exc:
        error(str(exc))
    check_new_folder(out, "--out")
    check_writable(out, "--out", folder=True)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s")
    out.mkdir(parents=True, exist_ok=True)
    base = out / "paper"
    timing: dict[str, float] = {}
    if not (base / "student.npz").exists():
        t0 = time.perf_counter()
        if (base / CONFIG_FILE).exists():
            resume_distill(base, executor="process", workers=args.workers)
        else:
            run_distill(base, args.map, base_cfg, executor="process", workers=args.workers)
        timing["paper (record + train)"] = time.perf_counter() - t0
    _, base_cfg = read_run(base)
    names = [n for n in args.remedies.split(",") if n]
    n_teachers = read_run(base)[0]["n_teachers"]
    bodies = None
    if args.assess_bodies and args.assess_bodies < n_teachers:
        rng = np.random.default_rng(np.random.SeedSequence(args.seed, spawn_key=(9,)))
        bodies = np.sort(rng.choice(n_teachers, size=args.assess_bodies, replace=False))
    if args.diagnose and not (out / "diagnosis.json").exists():
        diagnose(base, out, workers=args.workers)
    if args.single and not (out / "single_teacher.json").exists():
        ranks = [int(x) for x in args.single.split(",")]
        single_teacher(base, out, ranks, steps=20_000, runs=args.runs, workers=args.workers)
    teacher_returns = None
    rows = []
    for name in names:
        folder = remedy_folder(out, name)
        if name != "paper":
            cfg = dataclasses.replace(base_cfg, **remedy_values(name, base_cfg.steps))
            if not (folder / CONFIG_FILE).exists():
                fork_run(base, folder, cfg)
            if not (folder / "student.npz").exists() or _unfinished(folder):
                t0 = time.perf_counter()
                resume_distill(folder, executor="process", workers=args.workers)
                timing[name] = time.perf_counter() - t0
        assessed = folder / "assessment.json"
        if assessed.exists():
            a = json.loads(assessed.read_text())
        else:
            ex = _ex(args.workers)
            try:
                a = assess(
                    folder,
                    runs=args.runs,
                    executor=ex,
                    teacher_returns=teacher_returns,
                    bodies=bodies,
                )
            finally:
                ex.close()
        if teacher_returns is None:
            teacher_returns = np.array(
                [[np.nan if v is None else v for v in b["teacher_returns"]] for b in a["bodies"]]
            )
        metrics = [json.loads(x) for x in (folder / METRICS_FILE).read_text().splitlines()]
        s = a["summary"]
        rows.append(
            {
                "remedy": name,
                "config": remedy_values(name, base_cfg.steps),
                "bodies": a["n_teachers"],
                "match": s["matched"],
                "worse": s["worse"],
                "better": s["better"],
                "match_or_better": (s["matched"] + s["better"]) / max(1, a["n_teachers"]),
                "mean_ratio": s["mean_ratio"],
                "val_loss": metrics[-1]["val_loss"],
                "train_loss": metrics[-1]["train_loss"],
                "steps": metrics[-1]["step"],
                "train_wall_s": metrics[-1]["wall_time"],
            }
        )
        log.info("%s: %s", name, rows[-1])
        _write_summary(out, rows, timing, args)
    for name in [n for n in args.unseen.split(",") if n]:
        from morphdistill.distill.unseen import run_unseen

        target = remedy_folder(out, name) / "unseen"
        if (target / UNSEEN_FILE).exists():
            continue
        ex = _ex(args.workers)
        try:
            u = run_unseen(
                args.map,
                remedy_folder(out, name),
                target,
                pairs=10,
                runs=args.unseen_runs,
                seed=args.seed,
                max_decisions=args.max_decisions or None,
                executor=ex,
            )
        finally:
            ex.close()
        log.info(
            "unseen %s: student better on %d of %d", name, u["student_better"], u["unseen_bodies"]
        )
    return 0


def _unfinished(folder: Path) -> bool:
    from morphdistill.distill.run import read_run
    from morphdistill.distill.train import checkpoint_steps

    _, cfg = read_run(folder)
    total = cfg.steps + cfg.dagger_iters * cfg.dagger_steps
    return max(checkpoint_steps(folder), default=0) < total


def _write_summary(out: Path, rows: list[dict], timing: dict, args) -> None:
    (out / "summary.json").write_text(
        json.dumps({"rows": rows, "timing_s": timing, "args": vars(args)}, indent=1)
    )
    lines = [
        "| remedy | bodies | match | worse | better | match+better | mean ratio | val MSE |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['remedy']} | {r['bodies']} | {r['match']} | {r['worse']} | {r['better']} | "
            f"{r['match_or_better']:.0%} | {r['mean_ratio']:.3f} | {r['val_loss']:.4g} |"
        )
    (out / "summary.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    import sys

    from morphdistill.errors import UsageError

    try:
        raise SystemExit(main())
    except UsageError as exc:  # bad input: one line, exit 2, nothing written
        print(str(exc), file=sys.stderr)
        raise SystemExit(2) from None
