"""Engine vs evogym: env steps/s per core and on 2 threads, measured side by side in one run.

    python benchmarks/engine_vs_evogym.py [--quick] [--bodies sampled,mutated] [--map RUN]
        [--json PATH]

evogym is timed as `sim.set_action` + `sim.step` (its C++ only, the baseline the engine issue
quotes), one robot after another in this process (per core) and in 2 processes at once (2 cores).
The engine is timed through `EngineBatch.step` (actions, physics and evogym's reward), on a batch
of the same bodies (8 copies each with --quick: batch 64), with numba on 1 and on 2 threads. The
JIT is warmed up (and cached on disk) before timing. Body sets: `random_body` samples,
MAP-Elites-like mutants, and with `--map` a grown map's elites.

This VM runs the same code up to 1.6x slower for spells of seconds, so one long measurement per
variant says little. evogym, the engine on 1 thread and on 2 threads instead take turns in short
rounds (about `--slice` s of evogym each) over the same steps of the same action plans, for
`--seconds` per body set and task; each ratio is taken within a round, and the median over the
rounds is printed, as `...: 21.3x`, with its quartiles; `--json` writes the `make bench` rows.

A 2-thread step waits for the slower of its two cores, and on this VM the cores have slow spells
of their own and slow each other down (`vcpu_spells.py`). The engine counts the time-stamp
counter ticks each robot takes inside the kernel (`EngineBatch.ticks`); a round's work ratio is
the robots' ticks on 2 threads over those on 1 thread, for the same steps. The 2-thread /
1-thread figure is the median over the rounds whose work ratio is within 2 % of 1 (there what
is left is the engine's: serial work per call, balance over the threads), with the all-rounds
median beside it; where too few rounds qualify (fewer than 10, or a fifth) it is printed but
not judged.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import multiprocessing
import os
import statistics
import time
import warnings

import numpy as np
from load import Meter  # benchmarks/ is on sys.path when a script runs
from table import write_rows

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


class _EvogymSlices:
    """evogym envs of `bodies`, stepped `k` env steps at a time from a shared phase t."""

    def __init__(self, env_id: str, bodies: list[np.ndarray], horizon: int):
        import evogym
        import evogym.envs
        import gymnasium as gym

        self.envs, self.plans = [], []
        for i, body in enumerate(bodies):
            env = gym.make(env_id, body=body, connections=evogym.get_full_connectivity(body))
            env.reset()
            n_act = env.unwrapped.sim.get_actuator_indices("robot").size
            self.envs.append(env)
            self.plans.append([np.clip(_actions(n_act, t, i), 0.6, 1.6) for t in range(horizon)])
        self.live = [True] * len(bodies)

    def reset(self) -> None:
        for env in self.envs:
            env.reset()
        self.live = [True] * len(self.envs)

    def run(self, t0: int, k: int) -> float:
        """env steps/s of steps t0 .. t0 + k - 1 of every live body."""
        steps = 0
        start = time.perf_counter()
        for i, env in enumerate(self.envs):
            if not self.live[i]:
                continue
            sim, acts = env.unwrapped.sim, self.plans[i]
            for t in range(t0, t0 + k):
                sim.set_action("robot", acts[t])
                steps += 1
                if sim.step():
                    self.live[i] = False
                    break
        return steps / max(time.perf_counter() - start, 1e-9)

    def close(self) -> None:
        for env in self.envs:
            env.close()


class EngineSlices:
    """An EngineBatch of `bodies`, stepped `k` env steps at a time on a given thread count."""

    def __init__(self, env_id: str, bodies: list[np.ndarray], horizon: int):
        from morphdistill.sim.engine import EngineBatch

        self.batch = EngineBatch(env_id, bodies)
        n_act = self.batch.n_actuators
        self.plans = [
            [np.clip(_actions(int(n_act[b]), t, b), 0.6, 1.6) for b in range(self.batch.n)]
            for t in range(horizon)
        ]
        self.batch.step(self.plans[0])  # warm-up (JIT from the disk cache)
        self.reset()

    def reset(self) -> None:
        self.batch.reset()
        self.live = np.ones(self.batch.n, dtype=bool)
        self._live_list = self.live.tolist()
        self._n_live = self.batch.n

    def run(self, t0: int, k: int, threads: int) -> float:
        import numba

        numba.set_num_threads(threads)
        steps = ticks = 0
        start = time.perf_counter()
        # the loop's own Python is timed too, so it is kept lean (a robot stops rarely)
        for t in range(t0, t0 + k):
            plan = self.plans[t]
            if self._n_live < len(plan):
                plan = [a if on else None for a, on in zip(plan, self._live_list, strict=True)]
            res = self.batch.step(plan)
            ticks += int(self.batch.ticks.sum())
            steps += self._n_live
            stop = res.unstable | res.goal
            if stop.any():
                self.live &= ~stop
                self._live_list = self.live.tolist()
                self._n_live = int(self.live.sum())
        rate = steps / max(time.perf_counter() - start, 1e-9)
        self.ticks = ticks  # the robots' time-stamp counter ticks in these steps (0: no counter)
        return rate


# the 2-thread figure of a run beside other jobs is not judged: preempted threads stretch the
# robots' counted time too, so neither the filter nor the correction can take the load out
BUSY = 0.10  # other processes' share of the cores (load.py)

# a round counts where the robots' work took the same time on 1 and 2 threads, +-2 %: a window
# well inside the 2.6 % between 1.9x and 1.95x, so the machine's share cannot pass as ours
SAME_WORK = 1.02


def _sliced_rates(env_id, bodies, eng_bodies, horizon, seconds, slice_s=0.1):
    """Per-round (evogym per core, engine 1 thread, engine 2 threads, work ratio) figures.

    The three run in turn on the same k steps of the same phase of the bodies' action plans,
    each for about `slice_s` seconds, round after round until `seconds` have passed. A round
    is a fraction of a second, shorter than the spells in which this VM runs 1.6x slower, so a
    ratio taken within a round compares like with like; the median over rounds is reported.

    The work ratio: the time-stamp counter ticks the robots took inside the kernel on 2 threads
    over those on 1 thread (`EngineBatch.ticks`), for the same robots doing the same steps. It
    is 1.00 where both cores ran the robots at the 1-thread speed; a core in a slow spell, or
    two cores slowing each other down, raises it. What is left of the 2-thread figure in the
    rounds where it is 1.00 is the engine's own: the serial work per call and the balance of
    the robots over the threads. NaN where the CPU has no readable counter.
    """
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        evo = _EvogymSlices(env_id, bodies, horizon)
    eng = [EngineSlices(env_id, eng_bodies, horizon), EngineSlices(env_id, eng_bodies, horizon)]
    # at least 4 steps: the first 2-thread step after a 1-thread or idle stretch costs ~0.35-0.8 ms
    # more (waking the second core), which a 1-step slice would charge to the 2-thread figure
    k = max(4, min(horizon, round(slice_s * evo.run(0, 2) / len(bodies))))
    evo.reset()
    rounds, t0 = [], 0
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline or len(rounds) < 5:
        if t0 + k > horizon:
            evo.reset()
            for e in eng:
                e.reset()
            t0 = 0
        # the order turns with each round, so no variant always runs first after a reset
        order = [(0, None), (1, 1), (2, 2)]
        r = len(rounds) % 3
        rates = [0.0, 0.0, 0.0]
        for i, threads in order[r:] + order[:r]:
            rates[i] = evo.run(t0, k) if threads is None else eng[i - 1].run(t0, k, threads)
        work = eng[1].ticks / eng[0].ticks if eng[0].ticks > 0 else float("nan")
        rounds.append((*rates, work))
        t0 += k
    evo.close()
    return rounds, k


def _scaling(rounds) -> tuple[float, float, float, int, float, bool, str]:
    """2 threads / 1 thread: (median, quartiles, rounds used, median of all rounds, judged, how).

    Judged on the rounds whose work ratio is within `SAME_WORK` of 1 when there are enough of
    them (10, and a fifth of all): "same work". Otherwise, on a machine whose cores keep slowing
    each other down, every round's ratio times its work ratio: "work-corrected", the figure with
    the robots' work time put back to its 1-thread length, what is left being the engine's own
    serial work and balance. It is exact where both cores ran slow alike and never flatters where
    one ran slower than the other (the step waits for the slower thread, the work ratio averages
    the two); judged on 10 rounds or more. Without a counter (NaN ratios), every round is used
    and judged: "all rounds".
    """
    par = np.array([r[2] / r[1] for r in rounds])
    work = np.array([r[3] for r in rounds])
    how = "all rounds"
    if np.isnan(work).all():  # no counter: as before, every round
        use, judged = par, True
    else:
        same = _same_work(work)
        if int(same.sum()) >= max(10, par.size / 5):
            use, judged, how = par[same], True, "same work"
        else:
            ok = np.isfinite(work) & (work > 0)
            use = (par * work)[ok]
            judged, how = int(ok.sum()) >= 10, "work-corrected"
            if not use.size:
                use, judged, how = par, False, "all rounds"
    q1, q3 = np.percentile(use, [25, 75])
    return float(np.median(use)), q1, q3, int(use.size), float(np.median(par)), judged, how


def _same_work(work: np.ndarray) -> np.ndarray:
    # both ways: a 1-thread slice slowed by a spell (ratio < 1) flatters the 2-thread figure
    return (work <= SAME_WORK) & (work >= 1 / SAME_WORK)


def _same_count(rounds) -> str:
    work = np.array([r[3] for r in rounds])
    return f"{int(_same_work(work).sum())} of {work.size}"


def _body_sets(args, rng: np.random.Generator, n: int) -> dict[str, list[np.ndarray]]:
    """Named body sets: `random_body` samples; MAP-Elites-like mutants (each a chain of 10 body
    mutations of a sample, as lineages in a map); a grown map's elite bodies (`--map RUN`)."""
    from morphdistill.bodies import mutated_sample

    sets = {}
    for name in args.bodies.split(","):
        name = name.strip()
        if name == "sampled":
            sets[name] = [random_body(rng) for _ in range(n)]
        elif name == "mutated":
            sets[name] = [mutated_sample(rng) for _ in range(n)]
        elif name:
            raise SystemExit(f"--bodies: unknown set {name!r} (sampled, mutated)")
    if args.map:
        from morphdistill.search.archive_view import elites_table, load_run_state

        kind, cfg, state, _ = load_run_state(args.map)
        table = elites_table(kind, cfg, state)
        bodies = list(table["bodies"])
        pick = rng.choice(len(bodies), size=min(n, len(bodies)), replace=False)
        sets["map"] = [bodies[i] for i in sorted(pick)]
    return sets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small run, well under 4 minutes")
    parser.add_argument(
        "--bodies", default="sampled,mutated", help="comma list of body sets: sampled, mutated"
    )
    parser.add_argument("--map", help="also a grown explore run's elite bodies (a run folder)")
    parser.add_argument("--tasks", default=",".join(TASKS), help="comma list of env ids")
    parser.add_argument(
        "--seconds",
        type=float,
        help="seconds of alternating rounds per body set and task (default 15, full run 60)",
    )
    parser.add_argument(
        "--slice", type=float, default=0.1, help="seconds of evogym per round (about)"
    )
    parser.add_argument("--json", help="write the table rows here (benchmarks/table.py)")
    args = parser.parse_args()
    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    if not tasks or set(tasks) - set(TASKS):
        parser.error(f"--tasks: a comma list of {', '.join(TASKS)}; got {args.tasks!r}")

    rng = np.random.default_rng(2024)
    n_bodies = 8 if args.quick else 32
    sets = _body_sets(args, rng, n_bodies)
    # the action plans' length: bodies go back to their start after it (untimed)
    horizon = {
        "Walker-v0": 100 if args.quick else 300,
        "BridgeWalker-v0": 60 if args.quick else 200,
    }
    seconds = args.seconds or (15.0 if args.quick else 60.0)
    cores = os.cpu_count() or 1
    rep = 8 if args.quick else 2  # engine batch of 64 (a MAP-Elites generation is 80 robots)
    print(f"{n_bodies} bodies per set; engine batch {n_bodies * rep}; machine: {cores} cores")
    goals = {"Walker-v0": 20.0, "BridgeWalker-v0": 5.0}
    rows = []
    ctx = multiprocessing.get_context("spawn")
    for set_name, bodies in sets.items():
        eng_bodies = bodies * rep
        for env_id in tasks:
            half = len(bodies) // 2
            with ctx.Pool(2) as pool:  # both loops start together; rate = steps / the slower loop
                start_at = time.time() + 5.0
                parts = pool.map(
                    _evogym_rate,
                    [
                        (env_id, bodies[:half], horizon[env_id], start_at),
                        (env_id, bodies[half:], horizon[env_id], start_at),
                    ],
                )
                evo2 = sum(p[0] for p in parts) / max(p[1] for p in parts)
            with Meter() as meter:
                rounds, k = _sliced_rates(
                    env_id, bodies, eng_bodies, horizon[env_id], seconds, args.slice
                )
            busy = meter.load.others if meter.load else 0.0
            evo1, eng1, eng2 = (statistics.median(r[i] for r in rounds) for i in range(3))
            ratios = np.array([r[1] / r[0] for r in rounds])
            core = float(np.median(ratios))
            par, p1, p3, n_par, par_all, judged, how = _scaling(rounds)
            work = np.array([r[3] for r in rounds])
            machine = (
                f"; robots' work time 2 threads / 1: median {np.median(work):.2f}, "
                f"quartiles {np.percentile(work, 25):.2f}-{np.percentile(work, 75):.2f}"
                if not np.isnan(work).all()
                else ""
            )
            q1, q3 = np.percentile(ratios, [25, 75])
            spread = f"quartiles {q1:.1f}-{q3:.1f}x over {len(rounds)} rounds of {k} steps"
            tag = f"{env_id} ({set_name})" if set_name != "sampled" else env_id
            print(f"{tag} evogym: {evo1:.0f} env steps/s per core, {evo2:.0f} on 2 processes")
            print(f"{tag} engine: {eng1:.0f} env steps/s on 1 thread, {eng2:.0f} on 2 threads")
            print(f"{tag} engine/evogym per core: {core:.1f}x (median; {spread})")
            print(f"{tag} engine/evogym on 2 cores: {eng2 / evo2:.1f}x")
            if how == "same work" and n_par < len(rounds):
                over = (
                    f"{n_par} of {len(rounds)} rounds, those whose robots' work took as long on "
                    f"2 threads as on 1 (+-{SAME_WORK - 1:.0%})"
                )
            elif how == "work-corrected":
                over = (
                    f"{n_par} rounds, each times its work ratio (work-corrected: too few rounds "
                    f"with the same work time, {_same_count(rounds)})"
                )
            else:
                over = f"{len(rounds)} rounds"
            if not judged:
                over += (
                    f"; too few rounds ({_same_count(rounds)} with the same work time): not judged"
                )
            elif busy > BUSY:
                judged = False
                over += f"; other processes took {busy:.0%} of the cores: not judged"
            print(
                f"{tag} engine 2 threads/1 thread: {par:.2f}x "
                f"(median; quartiles {p1:.2f}-{p3:.2f}x over {over}; all rounds {par_all:.2f}x"
                f"{machine})"
            )
            note = (
                f"{set_name} bodies ({n_bodies}, batch {len(eng_bodies)}): evogym {evo1:.0f}, "
                f"engine {eng1:.0f} env steps/s per core (medians); ratios {spread}"
            )
            g = goals.get(env_id)
            rows.append(
                {
                    "figure": f"{tag} engine/evogym per core",
                    "value": round(core, 2),
                    "unit": "x",
                    "goal": f">= {g:g}x" if g else "",
                    "met": bool(core >= g) if g else None,
                    "note": note,
                }
            )
            rows.append(
                {
                    "figure": f"{tag} engine 2 threads / 1 thread",
                    "value": round(par, 2),
                    "unit": "x",
                    "goal": ">= 1.9x",
                    "met": bool(par >= 1.9) if judged else None,
                    "note": f"{eng2:.0f} vs {eng1:.0f} env steps/s (medians of all rounds); "
                    f"quartiles {p1:.2f}-{p3:.2f}x over {over}; all rounds {par_all:.2f}x{machine}",
                }
            )
    if args.json:
        write_rows(args.json, rows)


if __name__ == "__main__":
    main()
