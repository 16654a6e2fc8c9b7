"""Shared by the engine's parity tests: bodies, controllers, real evogym in worker processes.

evogym is imported only inside the functions, so importing this module never needs it.
"""

from __future__ import annotations

import contextlib
import io
import multiprocessing
import warnings
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from morphdistill.bodies import named_body, parse_body, random_body

# bodies with corner-only diagonal contacts (duplicated, unconnected corner points)
CORNER_BODIES = [
    "...../...../333../3.3../33...",
    "33333/3.3.3/33.33/3...3/33333",
    "44444/4.4.4/44.44/4.4.4/44444",
    "31313/3.2.3/33.43/1.4.1/22222",
]


def parity_bodies(n_random: int, seed: int) -> list[np.ndarray]:
    """The paper's named bodies, the corner-contact bodies and `n_random` sampled bodies."""
    rng = np.random.default_rng(seed)
    bodies = [named_body(n) for n in ("biped", "worm", "triped", "block")]
    bodies += [parse_body(t) for t in CORNER_BODIES]
    bodies += [random_body(rng) for _ in range(n_random)]
    return bodies


def action(kind: str, seed: int, n_act: int, t: int) -> np.ndarray:
    """Deterministic test controllers, actions in [0.6, 1.6] for env step t.

    - "osc": noisy oscillation, new noise every step;
    - "bang": bang-bang, each actuator flips between 0.6 and 1.6 every few steps;
    - "rand": random bang-bang, a fresh random 0.6 / 1.6 per actuator every step;
    - "policy": like the pipeline's controllers: one decision held for 5 steps, a rectified-sine
      time signal of period 25 decisions mixed per actuator, plus N(0, 0.01) action noise.
    """
    base = np.random.default_rng(seed)
    if kind == "osc":
        phase = base.uniform(0, 2 * np.pi, n_act)
        freq = base.uniform(0.05, 0.3, n_act)
        amp = base.uniform(0.2, 0.5, n_act)
        noise = np.random.default_rng([seed, t]).normal(0, 0.05, n_act)
        return np.clip(1.1 + amp * np.sin(freq * t + phase) + noise, 0.6, 1.6)
    if kind == "bang":
        period = int(base.integers(1, 6))
        phase = base.integers(0, 2, n_act)
        return np.where((t // period + phase) % 2 == 0, 0.6, 1.6)
    if kind == "rand":
        return np.where(np.random.default_rng([seed, t]).random(n_act) < 0.5, 0.6, 1.6)
    if kind == "policy":
        k = t // 5
        w = base.normal(0, 1.5, (n_act, 2))
        bias = base.normal(0, 0.5, n_act)
        signal = np.sin(np.pi * (k % 25) / 25)
        z = w[:, 0] * signal + w[:, 1] * np.sin(2 * np.pi * (k % 25) / 25) + bias
        noise = np.random.default_rng([seed, k]).normal(0, 0.01, n_act)
        return np.clip(1.0 / (1.0 + np.exp(-z)) - 0.4 + 1.0 + noise, 0.6, 1.6)
    raise ValueError(f"unknown controller kind {kind!r}")


def _quiet_evogym():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        import evogym
        import evogym.envs
        import gymnasium as gym
    return evogym, gym


def make_env(env_id: str, body: np.ndarray, shift: float = 0.0):
    """evogym's env for `body` (fully connected), reset; the robot shifted by `shift` m in x."""
    evogym, gym = _quiet_evogym()
    with contextlib.redirect_stdout(io.StringIO()):
        env = gym.make(env_id, body=body, connections=evogym.get_full_connectivity(body)).unwrapped
        if shift:
            env.sim.translate_object(shift, 0.0, "robot")
        env.reset()
    return env


def evogym_episode(job: tuple) -> dict:
    """Run one evogym episode. job = (env_id, body, kind, seed, n_steps, shift, record).

    Returns rewards (T,), done step (index of the step that returned done, or -1), and if
    `record`, robot positions and velocities after every step (T, 2, N) in x0.1 units.
    """
    env_id, body, kind, seed, n_steps, shift, record = job
    env = make_env(env_id, np.asarray(body), shift)
    n_act = env.get_actuator_indices("robot").size
    rewards, frames, vframes, done_at = [], [], [], -1
    with contextlib.redirect_stdout(io.StringIO()):
        for t in range(n_steps):
            _, r, done, _, _ = env.step(action(kind, seed, n_act, t))
            rewards.append(r)
            if record:
                frames.append(env.object_pos_at_time(env.get_time(), "robot").copy())
                vframes.append(env.object_vel_at_time(env.get_time(), "robot").copy())
            if done:
                done_at = t
                break
    env.close()
    return {
        "rewards": np.array(rewards),
        "done": done_at,
        "pos": np.array(frames),
        "vel": np.array(vframes),
    }


def run_evogym(jobs: list[tuple], workers: int = 2) -> list[dict]:
    """evogym episodes in `workers` spawned processes (evogym is one C++ sim per robot)."""
    if workers <= 1:
        return [evogym_episode(j) for j in jobs]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        return list(pool.map(evogym_episode, jobs, chunksize=max(1, len(jobs) // (4 * workers))))


def engine_episodes(
    env_id: str, bodies, kinds_seeds, n_steps: int, record: bool = False
) -> list[dict]:
    """The same episodes on the engine, all in one batch; finished robots drop out."""
    from morphdistill.sim.engine import EngineBatch

    batch = EngineBatch(env_id, bodies)
    n = batch.n
    rewards = [[] for _ in range(n)]
    frames = [[] for _ in range(n)]
    vframes = [[] for _ in range(n)]
    done_at = [-1] * n
    for t in range(n_steps):
        acts = [
            None
            if done_at[b] >= 0
            else action(kinds_seeds[b][0], kinds_seeds[b][1], int(batch.n_actuators[b]), t)
            for b in range(n)
        ]
        if all(a is None for a in acts):
            break
        res = batch.step(acts)
        for b in range(n):
            if acts[b] is None:
                continue
            rewards[b].append(res.reward[b])
            if record:
                pos, vel = batch.robot_points(b)
                frames[b].append(pos)
                vframes[b].append(vel)
            if res.unstable[b] or res.goal[b]:
                done_at[b] = t
    return [
        {
            "rewards": np.array(rewards[b]),
            "done": done_at[b],
            "pos": np.array(frames[b]),
            "vel": np.array(vframes[b]),
        }
        for b in range(n)
    ]
