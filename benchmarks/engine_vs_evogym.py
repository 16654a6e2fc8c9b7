"""Engine vs evogym: env steps/s per core and on 2 threads, measured side by side in one run.

    python benchmarks/engine_vs_evogym.py [--quick]

evogym is timed as `sim.set_action` + `sim.step` (its C++ only, the baseline the engine issue
quotes), one robot after another in this process (per core) and in 2 processes at once (2 cores).
The engine is timed through `EngineBatch.step` (actions, physics and evogym's reward), on a batch
of the same sampled bodies, with numba on 1 and on 2 threads. The JIT is warmed up (and cached on
disk) before timing. Prints one line per task and measure, ratios as `...: 21.3x`.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import multiprocessing
import os
import time
import warnings

import numpy as np

from morphdistill.bodies import random_body

TASKS = ("Walker-v0", "BridgeWalker-v0")


def _actions(n_act: int, t: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng([seed, t])
    return 1.1 + 0.4 * np.sin(0.2 * t + np.arange(n_act)) + rng.normal(0, 0.05, n_act)


def _evogym_rate(args: tuple) -> tuple[int, float]:
    """(env steps, seconds) of evogym's sim.set_action + sim.step on `bodies`, one after another.

    All envs are built first; the timed loop starts at wall time `start_at` (so that two worker
    processes run at the same time) or at once if it is None.
    """
    env_id, bodies, n_steps, start_at = args
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        import evogym
        import evogym.envs
        import gymnasium as gym

        envs, plans = [], []
        for i, body in enumerate(bodies):
            env = gym.make(env_id, body=body, connections=evogym.get_full_connectivity(body))
            env.reset()
            n_act = env.unwrapped.sim.get_actuator_indices("robot").size
            envs.append(env)
            plans.append([np.clip(_actions(n_act, t, i), 0.6, 1.6) for t in range(n_steps)])
        if start_at is not None:
            time.sleep(max(0.0, start_at - time.time()))
        steps = 0
        t0 = time.perf_counter()
        for env, acts in zip(envs, plans, strict=True):
            sim = env.unwrapped.sim
            for t in range(n_steps):
                sim.set_action("robot", acts[t])
                steps += 1
                if sim.step():
                    break
        total = time.perf_counter() - t0
        for env in envs:
            env.close()
    return steps, total


def _engine_rate(env_id: str, bodies: list[np.ndarray], n_steps: int, threads: int) -> float:
    import numba

    from morphdistill.sim.engine import EngineBatch

    numba.set_num_threads(threads)
    batch = EngineBatch(env_id, bodies)
    acts = [
        [np.clip(_actions(int(batch.n_actuators[b]), t, b), 0.6, 1.6) for b in range(batch.n)]
        for t in range(n_steps)
    ]
    batch.step(acts[0])  # warm-up (JIT from the disk cache)
    batch.reset()
    live = np.ones(batch.n, dtype=bool)
    steps = 0
    t0 = time.perf_counter()
    for t in range(n_steps):
        res = batch.step([a if live[b] else None for b, a in enumerate(acts[t])])
        steps += int(live.sum())
        live &= ~(res.unstable | res.goal)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small run, well under 4 minutes")
    args = parser.parse_args()

    rng = np.random.default_rng(2024)
    n_bodies = 8 if args.quick else 32
    bodies = [random_body(rng) for _ in range(n_bodies)]
    evo_steps = {
        "Walker-v0": 60 if args.quick else 300,
        "BridgeWalker-v0": 40 if args.quick else 200,
    }
    eng_bodies = bodies * (4 if args.quick else 2)
    eng_steps = {
        "Walker-v0": 60 if args.quick else 200,
        "BridgeWalker-v0": 30 if args.quick else 100,
    }
    cores = os.cpu_count() or 1
    print(f"{n_bodies} sampled bodies; engine batch {len(eng_bodies)}; machine: {cores} cores")

    ctx = multiprocessing.get_context("spawn")
    for env_id in TASKS:
        s, t = _evogym_rate((env_id, bodies, evo_steps[env_id], None))
        evo1 = s / t
        half = len(bodies) // 2
        with ctx.Pool(2) as pool:  # both loops start together; rate = steps / the slower loop
            start_at = time.time() + 5.0
            parts = pool.map(
                _evogym_rate,
                [
                    (env_id, bodies[:half], evo_steps[env_id], start_at),
                    (env_id, bodies[half:], evo_steps[env_id], start_at),
                ],
            )
            evo2 = sum(p[0] for p in parts) / max(p[1] for p in parts)
        eng1 = _engine_rate(env_id, eng_bodies, eng_steps[env_id], 1)
        eng2 = _engine_rate(env_id, eng_bodies, eng_steps[env_id], 2)
        print(f"{env_id} evogym: {evo1:.0f} env steps/s per core, {evo2:.0f} on 2 processes")
        print(f"{env_id} engine: {eng1:.0f} env steps/s on 1 thread, {eng2:.0f} on 2 threads")
        print(f"{env_id} engine/evogym per core: {eng1 / evo1:.1f}x")
        print(f"{env_id} engine/evogym on 2 cores: {eng2 / evo2:.1f}x")
        print(f"{env_id} engine 2 threads/1 thread: {eng2 / eng1:.2f}x")


if __name__ == "__main__":
    main()
