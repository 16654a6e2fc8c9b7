"""Undisturbed terrain on BridgeWalker: the engine with `lazy_terrain` against the whole bridge.

    python benchmarks/lazy_terrain.py [--quick] [--rounds N] [--json PATH]

Two workloads, each a whole 500-step episode from reset for 32 bodies (16 sampled, 16 mutated
ten times), numba on one thread:

* `random plans`: a fresh uniform action every step (robots that barely move: the bridge groups
  past their start are never reached);
* `bang-bang gaits`: per robot a frequency and per actuator a phase, actions 0.6 / 1.6 (robots
  that walk; the best cross a metre or more and reach later groups).

Per round the same episode runs with `lazy_terrain=True` and with False, one after the other;
their rewards must be equal bit for bit (checked). The figure is the median over the rounds of
the per-round ratio of times (whole bridge / lazy), with the groups the robots reached by the
episode's end and the steps run again. The first episode of each variant (compiles, the
robot-free run of the bridge) is not timed.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from table import write_rows  # benchmarks/ is on sys.path when a script runs

TASK = "BridgeWalker-v0"
STEPS = 500


def _bodies(n: int, seed: int) -> list[np.ndarray]:
    from morphdistill.bodies import mutated_sample, random_body

    rng = np.random.default_rng(seed)
    return [random_body(rng) for _ in range(n)] + [mutated_sample(rng) for _ in range(n)]


def _plans(kind: str, n_act: np.ndarray, seed: int) -> list[list[np.ndarray]]:
    rng = np.random.default_rng(seed)
    if kind == "random":
        return [[rng.uniform(0.6, 1.6, size=int(k)) for k in n_act] for _ in range(STEPS)]
    freq = rng.uniform(0.1, 0.6, size=n_act.size)
    phase = rng.uniform(0, 2 * np.pi, size=(n_act.size, 25))
    return [
        [1.1 + 0.5 * np.sign(np.sin(t * freq[b] + phase[b, : int(k)])) for b, k in enumerate(n_act)]
        for t in range(STEPS)
    ]


def _episode(eb, plan) -> tuple[float, np.ndarray]:
    eb.reset()
    rewards = []
    t0 = time.perf_counter()
    for acts in plan:
        rewards.append(eb.step(acts).reward)
    return time.perf_counter() - t0, np.array(rewards)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="2 rounds per workload")
    ap.add_argument("--rounds", type=int, default=None, help="rounds per workload (default 4)")
    ap.add_argument("--json", default=None, help="write make-bench rows")
    args = ap.parse_args()
    rounds = args.rounds or (2 if args.quick else 4)

    import numba

    from morphdistill.sim.engine import EngineBatch

    numba.set_num_threads(1)
    bodies = _bodies(16, 0)
    lazy = EngineBatch(TASK, bodies)
    whole = EngineBatch(TASK, bodies, lazy_terrain=False)
    rows = []
    print(f"{len(bodies)} bodies, {STEPS}-step episodes, 1 thread, {rounds} rounds per workload")
    for kind, label in (("random", "random plans"), ("gaits", "bang-bang gaits")):
        ratios, t_lazy, t_whole = [], [], []
        for r in range(rounds + 1):
            plan = _plans(kind, lazy.n_actuators, 100 + r)
            a_t, a_r = _episode(lazy, plan)
            b_t, b_r = _episode(whole, plan)
            if not np.array_equal(a_r, b_r, equal_nan=True):
                raise SystemExit(f"{label}: lazy terrain changed the rewards")
            if r == 0:
                continue  # warm-up
            ratios.append(b_t / a_t)
            t_lazy.append(a_t)
            t_whole.append(b_t)
        reached = lazy.live[:, 1:].sum(axis=1)
        med = statistics.median(ratios)
        q = np.percentile(ratios, [25, 75])
        steps = len(bodies) * STEPS
        print(
            f"{label}: whole bridge / lazy {med:.2f}x (quartiles {q[0]:.2f}-{q[1]:.2f}x); "
            f"lazy {steps / statistics.median(t_lazy):.0f} robot-steps/s, whole "
            f"{steps / statistics.median(t_whole):.0f}; groups reached at the end (of "
            f"{lazy.live.shape[1] - 1}): median {np.median(reached):.0f}, max {reached.max()}; "
            f"steps run again: {lazy.reruns.sum()} over the last episode"
        )
        rows.append(
            {
                "figure": f"BridgeWalker, lazy terrain / whole bridge, {label}",
                "value": med,
                "unit": "x",
                "goal": "-",
                "met": None,
                "note": f"quartiles {q[0]:.2f}-{q[1]:.2f}x over {rounds} episodes of 32 robots",
            }
        )
    if args.json:
        write_rows(args.json, rows)


if __name__ == "__main__":
    main()
