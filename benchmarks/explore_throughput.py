"""Whole MAP-Elites loop (explore) env steps/s against the raw engine on the same bodies.

    python benchmarks/explore_throughput.py [--quick] [--task walker] [--map RUN]
        [--generations N] [--executor serial,process] [--workers 2] [--json PATH]

Real generations of `morphdistill explore` (`run_search`: ask, evaluate, tell, metrics,
checkpoints) with the paper's budget per generation (16 children x 5 episodes x the task's 100
decisions of 5 env steps). With `--map RUN` the search continues from that run's map (a grown
map: the bodies MAP-Elites evaluates later on), else it starts a fresh map (generation 1 is 16
random bodies). The first generation of every timed call is a warm-up (pool start, JIT cache)
and is not counted; the loop rate is env steps over the wall time of the other generations.

The raw engine rate: the same generations evaluated again with `record=True`, then their noisy
actions replayed through `EngineBatch.decide` on one batch of all the generation's episodes,
numba on `--workers` threads, timing only the engine calls. The replay must take exactly the
loop's env steps and give bit-identical returns (checked). Loop and raw are measured in turn,
`--rounds` times, in one run. Prints the ratio and the projection
"paper map (20,000 generations) on this machine: N h".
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

PAPER_GENERATIONS = 20000
GOAL_RATIO = 0.85
GOAL_HOURS = 12.0


class _Recorder:
    """Stands in for `evaluate` in run_search: calls the real one and keeps its inputs."""

    def __init__(self) -> None:
        from morphdistill.evaluation import evaluate

        self.evaluate = evaluate
        self.calls: list[dict] = []

    def __call__(self, task, bodies, params, **kw):
        res = self.evaluate(task, bodies, params, **kw)
        self.calls.append(
            {"task": task, "bodies": list(bodies), "params": np.array(params), "kw": kw, "res": res}
        )
        return res


def _paper_config_dict(run: Path) -> None:
    """Set a copied run folder's budget per generation to the paper's (repeats 5, 100 decisions)."""
    path = run / "config.json"
    doc = json.loads(path.read_text())
    cfg = doc["config"] if "config" in doc else doc
    cfg["repeats"] = 5
    cfg["max_decisions"] = 0
    path.write_text(json.dumps(doc, indent=2))


def _loop(args, work: Path, executor: str, round_i: int) -> tuple[float, float, int, list[dict]]:
    """Run warm-up + N generations; (env steps/s, s per generation, env steps, recorded calls)."""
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
    rec = _Recorder()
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
    a, b = lines[0], lines[-1]  # a: the warm-up generation
    steps = b["env_steps"] - a["env_steps"]
    wall = b["wall_time"] - a["wall_time"]
    shutil.rmtree(run, ignore_errors=True)
    return steps / wall, wall / (len(lines) - 1), steps, rec.calls[1:]


def _raw(calls: list[dict], threads: int) -> tuple[float, int, bool]:
    """Replay the generations' recorded actions on the engine: (env steps/s, steps, identical)."""
    import numba

    from morphdistill.evaluation import evaluate
    from morphdistill.sim import get_task
    from morphdistill.sim.engine import EngineBatch

    numba.set_num_threads(threads)
    total_steps, total_time, same = 0, 0.0, True
    for c in calls:
        kw = dict(c["kw"])
        kw.pop("executor", None)
        res = evaluate(c["task"], c["bodies"], c["params"], record=True, **kw)
        spec = get_task(c["task"])
        reps = res.returns.shape[1]
        items = [(b, r) for b in range(len(c["bodies"])) for r in range(reps)]
        acts = [res.transitions[b][r][1] for b, r in items]
        sim = EngineBatch(spec.env_id, [c["bodies"][b] for b, _ in items])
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
        total_time += time.perf_counter() - t0
        total_steps += steps
        same &= steps == res.env_steps == c["res"].env_steps
        same &= bool(np.array_equal(returns.reshape(res.returns.shape), c["res"].returns))
    return total_steps / total_time, total_steps, same


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="1 timed generation per round, 2 rounds")
    ap.add_argument("--task", default="walker")
    ap.add_argument("--map", help="a grown explore run folder to continue from (not modified)")
    ap.add_argument("--generations", type=int, help="timed generations per round (default 4)")
    ap.add_argument("--rounds", type=int, help="loop/raw measurement rounds (default 3)")
    ap.add_argument("--executor", default="serial,process", help="comma list: serial, process")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", help="write the table rows here (benchmarks/table.py)")
    args = ap.parse_args()
    args.generations = args.generations or (1 if args.quick else 4)
    args.rounds = args.rounds or (2 if args.quick else 3)
    executors = [e.strip() for e in args.executor.split(",") if e.strip()]

    print(
        f"{args.task}: {args.generations} timed generations x {args.rounds} rounds per executor, "
        f"16 children x 5 episodes x 100 decisions; "
        f"{'map ' + args.map if args.map else 'fresh map'}; {os.cpu_count()} cores"
    )
    results: dict[str, dict[str, list[float]]] = {}
    with tempfile.TemporaryDirectory(prefix="explore-bench-") as tmp:
        for i in range(args.rounds):
            for ex in executors:
                rate, per_gen, steps, calls = _loop(args, Path(tmp), ex, i)
                raw, _, same = _raw(calls, args.workers)
                r = results.setdefault(ex, {"loop": [], "raw": [], "gen_s": [], "ratio": []})
                r["loop"].append(rate)
                r["raw"].append(raw)
                r["gen_s"].append(per_gen)
                r["ratio"].append(rate / raw)
                print(
                    f"  round {i + 1} {ex:>7}: loop {rate:7.0f} env steps/s ({per_gen:.2f} s/gen,"
                    f" {steps} steps), raw engine {raw:7.0f} env steps/s on {args.workers} "
                    f"threads: {rate / raw:.0%}; replay identical: {'yes' if same else 'NO'}"
                )
                if not same:
                    raise SystemExit("the replay did not reproduce the loop's episodes")
    rows = []
    best = None
    for ex, r in results.items():
        ratio = statistics.median(r["ratio"])
        gen_s = statistics.median(r["gen_s"])
        hours = PAPER_GENERATIONS * gen_s / 3600
        label = ex if ex == "serial" else f"{ex}({args.workers})"
        spread = f"ratios {min(r['ratio']):.0%}-{max(r['ratio']):.0%} over {args.rounds} rounds"
        print(
            f"{args.task} explore loop, {label}: {statistics.median(r['loop']):.0f} env steps/s, "
            f"raw engine {statistics.median(r['raw']):.0f}: {ratio:.0%} of raw ({spread})"
        )
        print(f"paper map (20,000 generations) on this machine, {label}: {hours:.1f} h")
        rows.append(
            {
                "figure": f"{args.task} explore loop / raw engine, {label}",
                "value": round(100 * ratio, 1),
                "unit": "%",
                "goal": ">= 85%",
                "met": bool(ratio >= GOAL_RATIO),
                "note": f"loop {statistics.median(r['loop']):.0f} env steps/s, {spread}",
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
        tmp = f"{args.json}.tmp"
        with open(tmp, "w") as f:
            json.dump(rows, f, indent=1)
        os.replace(tmp, args.json)


if __name__ == "__main__":
    main()
