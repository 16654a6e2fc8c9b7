"""Batch-first episodes of the paper's task on any physics backend.

One function, `rollout`, runs a batch of independent episodes in lock-step: per decision it builds
every live robot's observation, adds N(0, 0.01) noise, asks the policy for the whole batch at once,
adds action noise, sends only the actuator slots to the backend for `action_repeat` env steps
(summing rewards, stopping a robot at goal or instability), and charges the decision penalty.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from morphdistill.bodies import as_body
from morphdistill.sim.backend import DEFAULT_BACKEND, PhysicsBatch, make_batch
from morphdistill.sim.observation import (
    GLOBAL_SIZE,
    N_CELLS,
    active_cells,
    cell_features,
    global_view,
    time_signal,
)
from morphdistill.sim.tasks import TaskSpec, get_task


class Policy(Protocol):
    """Maps the noisy global views of some batch items to their 25 action slots."""

    def __call__(self, rows: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """`rows` (n,) item indices, `obs` (n, 201) -> actions (n, 25), row-major slots."""


@dataclass
class RolloutResult:
    """Per item: return, decisions used, goal / instability flags, optional transitions.

    Attributes:
        returns: (B,) float64 episode returns (evogym reward + paper shaping).
        decisions: (B,) int64 decisions taken.
        reached_goal: (B,) bool.
        unstable: (B,) bool.
        sim_steps: (B,) int64 simulation (env) steps taken.
        transitions: with `record`, per item (obs (T, 201), act (T, 25)) float64: the noisy
            global observation and the noisy 25-slot action of every decision.
        points: with `record_points`, per item the robot's point positions (T + 1, 2, N) at
            every decision and at the end (for rendering).
    """

    returns: np.ndarray
    decisions: np.ndarray
    reached_goal: np.ndarray
    unstable: np.ndarray
    sim_steps: np.ndarray
    transitions: list[tuple[np.ndarray, np.ndarray]] | None = field(default=None)
    points: list[np.ndarray] | None = field(default=None)


def rollout(
    task: str | TaskSpec,
    bodies: Sequence[np.ndarray],
    policy: Policy,
    rngs: Sequence[np.random.Generator],
    *,
    backend: str | PhysicsBatch = DEFAULT_BACKEND,
    max_decisions: int | None = None,
    record: bool = False,
    record_points: bool = False,
) -> RolloutResult:
    """Run one episode per body, all in lock-step.

    Args:
        task: task id or spec.
        bodies: B bodies, (5, 5) int8 each.
        policy: the batch policy.
        rngs: one Generator per item; item b draws observation then action noise from rngs[b]
            at each decision, so results do not depend on how items are batched.
        backend: backend name, or an already built PhysicsBatch of these bodies.
        max_decisions: override the task's decision limit (short test episodes).
        record: keep the (observation, action) pairs.
        record_points: keep the robot's point positions at every decision.
    """
    spec = get_task(task)
    bodies = [as_body(b) for b in bodies]
    n = len(bodies)
    if len(rngs) != n:
        raise ValueError(f"need one rng per body; got {len(rngs)} for {n} bodies")
    limit = spec.max_decisions if max_decisions is None else int(max_decisions)
    sim = make_batch(backend, spec.env_id, bodies) if isinstance(backend, str) else backend
    owns_sim = isinstance(backend, str)
    acts_idx = [active_cells(b) for b in bodies]
    returns = np.zeros(n)
    decisions = np.zeros(n, np.int64)
    sim_steps = np.zeros(n, np.int64)
    goal = np.zeros(n, bool)
    unstable = np.zeros(n, bool)
    alive = np.ones(n, bool)
    logs: list[tuple[list, list]] = [([], []) for _ in range(n)]
    frames: list[list[np.ndarray]] = [[] for _ in range(n)]
    try:
        sim.reset()
        state = _State(returns, decisions, sim_steps, goal, unstable, alive)
        if hasattr(sim, "decide"):
            _batched_loop(
                spec, sim, rngs, policy, limit, state, logs, frames, record, record_points
            )
        else:
            args = (bodies, acts_idx, rngs, policy, limit, state, logs, frames)
            _python_loop(spec, sim, *args, record, record_points)
        if record_points:
            for b in range(n):
                frames[b].append(sim.robot_points(b)[0].copy())
    finally:
        if owns_sim:
            sim.close()
    transitions = None
    if record:
        transitions = [
            (
                np.asarray(o, dtype=np.float64).reshape(-1, GLOBAL_SIZE),
                np.asarray(a, dtype=np.float64).reshape(-1, N_CELLS),
            )
            for o, a in logs
        ]
    points = [np.stack(f) for f in frames] if record_points else None
    return RolloutResult(returns, decisions, goal, unstable, sim_steps, transitions, points)


@dataclass
class _State:
    """Per-item episode counters, updated in place by the decision loops."""

    returns: np.ndarray
    decisions: np.ndarray
    sim_steps: np.ndarray
    goal: np.ndarray
    unstable: np.ndarray
    alive: np.ndarray


def _python_loop(
    spec, sim, bodies, acts_idx, rngs, policy, limit, st, logs, frames, record, record_points
):
    """Any backend: per-robot observations and noise, one `sim.step` per env step."""
    n = len(bodies)
    returns, decisions, sim_steps = st.returns, st.decisions, st.sim_steps
    goal, unstable, alive = st.goal, st.unstable, st.alive
    for k in range(limit):
        rows = np.flatnonzero(alive)
        if rows.size == 0:
            break
        t = time_signal(k, spec.time_period)
        obs = np.empty((rows.size, GLOBAL_SIZE))
        for j, b in enumerate(rows):
            pos, vel = sim.robot_points(int(b))
            if record_points:
                frames[b].append(pos.copy())
            clean = global_view(cell_features(bodies[b], pos, vel), t)
            obs[j] = clean + rngs[b].normal(0.0, spec.obs_noise_std, GLOBAL_SIZE)
        actions = np.asarray(policy(rows, obs), dtype=np.float64)
        if actions.shape != (rows.size, N_CELLS):
            raise ValueError(f"policy returned shape {actions.shape}; expected ({rows.size}, 25)")
        for j, b in enumerate(rows):
            actions[j] += rngs[b].normal(0.0, spec.act_noise_std, N_CELLS)
            if record:
                logs[b][0].append(obs[j].copy())
                logs[b][1].append(actions[j].copy())
        stepping = alive.copy()
        for _ in range(spec.action_repeat):
            if not stepping.any():
                break
            send: list[np.ndarray | None] = [None] * n
            for j, b in enumerate(rows):
                if stepping[b]:
                    send[b] = actions[j][acts_idx[b]]
            res = sim.step(send)
            idx = np.flatnonzero(stepping)
            returns[idx] += res.reward[idx]
            sim_steps[idx] += 1
            goal[idx] |= res.goal[idx]
            unstable[idx] |= res.unstable[idx]
            stepping &= ~(res.goal | res.unstable)
        returns[rows] -= spec.decision_penalty
        decisions[rows] += 1
        alive &= ~(goal | unstable)


NOISE_BLOCK = 20  # decisions of noise drawn per item at once by the batched loop


def _check_actions(actions: np.ndarray, n_rows: int) -> np.ndarray:
    actions = np.asarray(actions, dtype=np.float64)
    if actions.shape != (n_rows, N_CELLS):
        raise ValueError(f"policy returned shape {actions.shape}; expected ({n_rows}, 25)")
    return actions


def _batched_loop(spec, sim, rngs, policy, limit, st, logs, frames, record, record_points):
    """The engine: observations of the whole batch in one call, noise drawn per item in blocks of
    decisions, one `sim.decide` call per decision (all its env steps). Returns bit-for-bit what
    `_python_loop` returns: each item's generator yields the same numbers in the same order
    (observation then action noise per decision; numpy's normal() keeps no state between calls,
    so one draw of (D, 226) equals D pairs of draws of 201 and 25), every value is computed by the
    same floating-point operations in the same order.
    """
    n = len(rngs)
    obs_std, act_std = spec.obs_noise_std, spec.act_noise_std
    same_std = obs_std == act_std
    width = GLOBAL_SIZE + N_CELLS
    noise = np.empty((n, NOISE_BLOCK, width))
    for k in range(limit):
        rows = np.flatnonzero(st.alive)
        if rows.size == 0:
            break
        slot = k % NOISE_BLOCK
        if slot == 0:
            block = min(NOISE_BLOCK, limit - k)
            for b in rows:
                if same_std:
                    noise[b, :block] = rngs[b].normal(0.0, obs_std, (block, width))
                else:  # one generator call per draw, in the per-decision order
                    for d in range(block):
                        noise[b, d, :GLOBAL_SIZE] = rngs[b].normal(0.0, obs_std, GLOBAL_SIZE)
                        noise[b, d, GLOBAL_SIZE:] = rngs[b].normal(0.0, act_std, N_CELLS)
        t = time_signal(k, spec.time_period)
        if record_points:
            for b in rows:
                frames[b].append(sim.robot_points(int(b))[0].copy())
        obs = sim.observe(rows, t, noise[rows, slot, :GLOBAL_SIZE])
        actions = _check_actions(policy(rows, obs), rows.size)
        actions = actions + noise[rows, slot, GLOBAL_SIZE:]
        if record:
            for j, b in enumerate(rows):
                logs[b][0].append(obs[j].copy())
                logs[b][1].append(actions[j].copy())
        reward, taken, goal_now, unstable_now = sim.decide(rows, actions, spec.action_repeat)
        for r in range(spec.action_repeat):
            m = taken > r
            if not m.any():
                break
            st.returns[rows[m]] += reward[m, r]
        st.sim_steps[rows] += taken
        st.goal[rows] |= goal_now
        st.unstable[rows] |= unstable_now
        st.returns[rows] -= spec.decision_penalty
        st.decisions[rows] += 1
        st.alive &= ~(st.goal | st.unstable)
