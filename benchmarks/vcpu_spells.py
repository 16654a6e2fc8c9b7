"""Do this machine's cores run the engine at the same speed at the same time?

    python benchmarks/vcpu_spells.py [--seconds 40] [--task Walker-v0] [--json PATH]

A 2-thread step waits for the slower of its two threads, so a core that runs slow for a spell
(a virtual CPU sharing its physical core with another tenant, a frequency drop) costs the
2-thread figure of `engine_vs_evogym.py` even where the engine scales perfectly. Here the engine
runs on 1 thread, pinned to each core in turn for the same 5 env steps (one batch of 64 sampled
robots per core), round after round, and the per-round time ratios between the cores are
printed: on a machine whose cores keep pace with each other the ratio stays near 1.00; rounds
where one core is >= 1.2x slower than the other are counted. It runs one core at a time, so it
cannot see two cores that are each fast alone and slow together; `engine_vs_evogym.py` judges
its 2-thread figure on the robots' kernel ticks instead, which see both.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from engine_vs_evogym import TASKS, EngineSlices  # benchmarks/ is on sys.path
from table import write_rows  # benchmarks/ is on sys.path when a script runs

from morphdistill.bodies import random_body


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--task", default="Walker-v0", choices=TASKS)
    ap.add_argument("--quick", action="store_true", help="15 s")
    ap.add_argument("--json", help="write make-bench rows")
    args = ap.parse_args()
    if not hasattr(os, "sched_setaffinity"):
        ap.error("needs os.sched_setaffinity (Linux)")
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        ap.error(f"one core available ({cpus}): nothing to compare")
    rng = np.random.default_rng(2024)
    bodies = [random_body(rng) for _ in range(8)] * 8
    # one batch per core, stepped through the same steps of the same plan in each round
    horizon = 100
    batches = [EngineSlices(args.task, bodies, horizon) for _ in cpus]
    seconds = 15.0 if args.quick else args.seconds
    times, t0 = [], 0
    deadline = time.monotonic() + seconds
    try:
        while time.monotonic() < deadline or len(times) < 5:
            if t0 + 5 > horizon:
                for batch in batches:
                    batch.reset()
                t0 = 0
            row = []
            for cpu, batch in zip(cpus, batches, strict=True):
                os.sched_setaffinity(0, {cpu})
                time.sleep(0.002)  # let the move happen before timing
                row.append(1.0 / batch.run(t0, 5, threads=1))  # seconds per robot-step
            times.append(row)
            t0 += 5
    finally:
        os.sched_setaffinity(0, set(cpus))
    ms = np.array(times) * 1e3 * 64  # ms per env step of the batch
    print(f"{args.task}, batch 64, 1 thread, 5 env steps per core per round, {len(ms)} rounds")
    for j, cpu in enumerate(cpus):
        p10, p50, p90 = np.percentile(ms[:, j], [10, 50, 90])
        print(f"  core {cpu}: {p50:.2f} ms per env step (p10 {p10:.2f}, p90 {p90:.2f})")
    ratio = ms[:, 1] / ms[:, 0]
    q1, q2, q3 = np.percentile(ratio, [25, 50, 75])
    uneven = float(np.mean((ratio >= 1.2) | (ratio <= 1 / 1.2)))
    print(
        f"core {cpus[1]} / core {cpus[0]} per round: median {q2:.2f}, quartiles {q1:.2f}-{q3:.2f}; "
        f"one core >= 1.2x slower than the other in {uneven:.0%} of rounds"
    )
    if args.json:
        rows = [
            {
                "figure": "rounds with one core >= 1.2x slower (engine on 1 thread, per core)",
                "value": round(100 * uneven, 1),
                "unit": "%",
                "goal": "",
                "met": None,
                "note": f"engine 1 thread pinned to each core in turn, {len(ms)} rounds; "
                f"ratio quartiles {q1:.2f}-{q3:.2f}",
            }
        ]
        write_rows(args.json, rows)


if __name__ == "__main__":
    main()
