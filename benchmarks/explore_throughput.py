"""Whole MAP-Elites loop (explore) env steps/s against the raw engine on the same bodies.

    python benchmarks/explore_throughput.py [--quick] [--task walker] [--map RUN]
        [--generations N] [--executor serial,process] [--workers 2] [--json PATH]

Real generations of `morphdistill explore` (`run_search`: ask, evaluate, tell, metrics,
checkpoints) with the paper's budget per generation (16 children x 5 episodes x the task's 100
decisions of 5 env steps). With `--map RUN` the search continues from that run's map (a grown
map: the bodies MAP-Elites evaluates later on), else it starts a fresh map (generation 1 is 16
random bodies). The first generation of every timed call is a warm-up (pool start, JIT cache)
and is not counted.

The raw engine rate: right after each generation's `evaluate` (inside the stand-in that
run_search calls), the same call is evaluated again with `record=True`, then its noisy actions
are replayed through `EngineBatch.decide` on one batch of all the generation's episodes, numba
on `--workers` threads, timing only the engine calls. The replay must take exactly the loop's
env steps and give bit-identical returns (checked). Its time is taken out of the generation's
wall time, so a generation's loop rate is its env steps over the rest of its wall time (ask,
evaluate, tell, metrics, checkpoint). This VM runs the same code up to 1.6x slower for spells
of seconds: loop and raw rates of one generation are measured seconds apart, and the median of
the per-generation ratios over `--rounds` x `--generations` is printed, with its quartiles, and
the projection "paper map (20,000 generations) on this machine: N h" (median generation time).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
from table import write_rows  # benchmarks/ is on sys.path when a script runs

PAPER_GENERATIONS = 20000
GOAL_RATIO = 0.85
GOAL_HOURS = 12.0


class _Recorder:
    """Stands in for `evaluate` in run_search: calls the real one, then at once replays the call
    on the raw engine (`_raw`), so that each generation's loop and raw rates are measured seconds
    apart; the replay's time is kept apart and taken out of the generation's wall time."""

    def __init__(self, threads: int) -> None:
        from morphdistill.evaluation import evaluate

        self.evaluate = evaluate
        self.threads = threads
        self.raw: list[tuple[float, int, bool]] = []  # per call: raw env steps/s, steps, same
        self.spent: list[float] = []  # per call: seconds of the replay (not the loop's)

    def __call__(self, task, bodies, params, **kw):
        res = self.evaluate(task, bodies, params, **kw)
        t0 = time.monotonic()
        call = {"task": task, "bodies": list(bodies), "params": np.array(params), "kw": kw}
        self.raw.append(_raw(call, res, self.threads))
        self.spent.append(time.monotonic() - t0)
        return res


def _paper_config_dict(run: Path) -> None:
    """Set a copied run folder's budget per generation to the paper's (repeats 5, 100 decisions)."""
    path = run / "config.json"
    doc = json.loads(path.read_text())
    cfg = doc["config"] if "config" in doc else doc
    cfg["repeats"] = 5
    cfg["max_decisions"] = 0
    path.write_text(json.dumps(doc, indent=2))


def _loop(args, work: Path, executor: str, round_i: int) -> list[dict]:
    """Run warm-up + N generations; per timed generation: loop env steps/s, its seconds, env
    steps, and the raw engine's env steps/s on the same episodes (replayed right after it)."""
    from morphdistill.search.config import ExploreConfig
    from morphdistill.search.runner import run_search

    run = work / f"run-{executor}-{round_i}"
    if args.map:
        shutil.copytree(args.map, run)
        _paper_config_dict(run)
        first = json.loads((Path(args.map) / "metrics.jsonl").read_text().splitlines()[-1])
        start = int(first["generation"])
    else:
        start = 0
    total = start + 1 + args.generations
    if args.map:
        kw = dict(resume=True, generations=total)
    else:
        cfg = ExploreConfig(
            task=args.task, generations=total, seed=args.seed, repeats=5, max_decisions=0
        )
        kw = dict(config=cfg)
    rec = _Recorder(args.workers)
    workers = args.workers if executor != "serial" else None
    run_search(
        "explore",
        run,
        executor=executor,
        workers=workers,
        evaluate_fn=rec,
        progress=False,
        plots=False,
        **kw,
    )
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    lines = [x for x in lines if x["generation"] > start]
    shutil.rmtree(run, ignore_errors=True)
    if len(lines) != len(rec.raw):
        raise SystemExit(f"{len(lines)} generations but {len(rec.raw)} evaluate calls")
    out = []
    for g in range(1, len(lines)):  # generation 0 of the list: the warm-up
        a, b = lines[g - 1], lines[g]
        steps = b["env_steps"] - a["env_steps"]
        wall = b["wall_time"] - a["wall_time"] - rec.spent[g]
        raw, raw_steps, same = rec.raw[g]
        if not same or raw_steps != steps:
            raise SystemExit("the replay did not reproduce the loop's episodes")
        out.append({"loop": steps / wall, "gen_s": wall, "steps": steps, "raw": raw})
    return out


def _raw(call: dict, loop_res, threads: int) -> tuple[float, int, bool]:
    """Replay one evaluate call's episodes on the engine: (env steps/s, env steps, identical).

    The call is evaluated again with `record=True` (untimed), then its noisy actions go through
    `EngineBatch.decide` on one batch of all its episodes, numba on `threads` threads, timing
    only the engine calls; steps and returns must equal the loop's (`loop_res`)."""
    import numba

    from morphdistill.evaluation import evaluate
    from morphdistill.sim import get_task
    from morphdistill.sim.engine import EngineBatch

    numba.set_num_threads(threads)
    kw = dict(call["kw"])
    kw.pop("executor", None)
    res = evaluate(call["task"], call["bodies"], call["params"], record=True, **kw)
    spec = get_task(call["task"])
    reps = res.returns.shape[1]
    items = [(b, r) for b in range(len(call["bodies"])) for r in range(reps)]
    acts = [res.transitions[b][r][1] for b, r in items]
    sim = EngineBatch(spec.env_id, [call["bodies"][b] for b, _ in items])
    n = len(items)
    returns = np.zeros(n)
    steps = 0
    t0 = time.perf_counter()
    for k in range(max(a.shape[0] for a in acts)):
        rows = np.array([j for j in range(n) if acts[j].shape[0] > k], dtype=np.int64)
        reward, taken, _, _ = sim.decide(rows, np.stack([acts[j][k] for j in rows]), 5)
        steps += int(taken.sum())
        for r in range(spec.action_repeat):
            m = taken > r
            returns[rows[m]] += reward[m, r]
        returns[rows] -= spec.decision_penalty
    seconds = time.perf_counter() - t0
    same = steps == res.env_steps == loop_res.env_steps
    same &= bool(np.array_equal(returns.reshape(res.returns.shape), loop_res.returns))
    return steps / seconds, steps, same


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="4 timed generations per round, 2 rounds")
    ap.add_argument("--task", default="walker")
    ap.add_argument("--map", help="a grown explore run folder to continue from (not modified)")
    ap.add_argument("--generations", type=int, help="timed generations per round (6; --quick 4)")
    ap.add_argument("--rounds", type=int, help="loop/raw measurement rounds (default 3)")
    ap.add_argument("--executor", default="serial,process", help="comma list: serial, process")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the table rows here (benchmarks/table.py)")
    args = ap.parse_args()
    args.generations = args.generations or (4 if args.quick else 6)
    args.rounds = args.rounds or (2 if args.quick else 3)
    executors = [e.strip() for e in args.executor.split(",") if e.strip()]

    print(
        f"{args.task}: {args.generations} timed generations x {args.rounds} rounds per executor, "
        f"16 children x 5 episodes x 100 decisions; "
        f"{'map ' + args.map if args.map else 'fresh map'}; {os.cpu_count()} cores"
    )
    results: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory(prefix="explore-bench-") as tmp:
        for i in range(args.rounds):
            for ex in executors:
                gens = _loop(args, Path(tmp), ex, i)
                results.setdefault(ex, []).extend(gens)
                for g in gens:
                    print(
                        f"  round {i + 1} {ex:>7}: loop {g['loop']:7.0f} env steps/s "
                        f"({g['gen_s']:.2f} s/gen, {g['steps']} steps), raw engine "
                        f"{g['raw']:7.0f} env steps/s on {args.workers} threads: "
                        f"{g['loop'] / g['raw']:.0%}; replay identical: yes"
                    )
    rows = []
    best = None
    for ex, gens in results.items():
        ratios = np.array([g["loop"] / g["raw"] for g in gens])
        ratio = float(np.median(ratios))
        gen_s = statistics.median(g["gen_s"] for g in gens)
        loop = statistics.median(g["loop"] for g in gens)
        raw = statistics.median(g["raw"] for g in gens)
        hours = PAPER_GENERATIONS * gen_s / 3600
        label = ex if ex == "serial" else f"{ex}({args.workers})"
        q1, q3 = np.percentile(ratios, [25, 75])
        spread = f"quartiles {q1:.0%}-{q3:.0%} over {len(gens)} generations"
        print(
            f"{args.task} explore loop, {label}: {loop:.0f} env steps/s, "
            f"raw engine {raw:.0f}: {ratio:.0%} of raw (median of per-generation ratios; {spread})"
        )
        print(f"paper map (20,000 generations) on this machine, {label}: {hours:.1f} h")
        rows.append(
            {
                "figure": f"{args.task} explore loop / raw engine, {label}",
                "value": round(100 * ratio, 1),
                "unit": "%",
                "goal": ">= 85%",
                "met": bool(ratio >= GOAL_RATIO),
                "note": f"loop {loop:.0f} env steps/s, {spread}",
            }
        )
        if best is None or hours < best[0]:
            best = (hours, label, gen_s)
    hours, label, gen_s = best
    print(f"paper map (20,000 generations) on this machine: {hours:.1f} h ({label})")
    rows.append(
        {
            "figure": "paper map (20,000 generations) on this machine",
            "value": round(hours, 2),
            "unit": "h",
            "goal": "<= 12 h on 2 cores",
            "met": bool(hours <= GOAL_HOURS),
            "note": f"{label}, {gen_s:.2f} s/generation, {args.task}, "
            f"{'map ' + Path(args.map).name if args.map else 'fresh map (early generations)'}",
        }
    )
    if args.json:
        write_rows(args.json, rows)


if __name__ == "__main__":
    main()
