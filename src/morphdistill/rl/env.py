"""The bodies as one SB3 `VecEnv`: one sub-environment per body, all stepped in one physics batch.

Every sub-environment has the same padded spaces: the 201-long global observation and 25 action
slots (targets in [0.6, 1.6]) of which only the body's actuator slots reach the simulator. Episode
semantics are `sim.rollout`'s, line for line: N(0, 0.01) noise on the observation and on the
action, each decision held for `action_repeat` env steps (rewards summed, stopping at goal or
instability), -0.05 per decision, `max_decisions` decisions. Goal and instability *terminate*
(no bootstrapping); the decision limit *truncates* (`TimeLimit.truncated`, SB3 bootstraps).

Noise: episode e of body b draws from `item_seed(SeedSequence(seed), b, e)` (the same derivation
`evaluation.evaluate` uses for (body, repeat)), observation then action noise at each decision,
so the first R episodes of a fixed policy here return exactly what `evaluate(..., repeats=R,
seed=seed)` returns for that policy. After an episode's last decision one more observation is drawn
from its stream (SB3's `terminal_observation`); it does not change the episode.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from morphdistill.bodies import validate
from morphdistill.evaluation.evaluate import item_seed
from morphdistill.sim.backend import DEFAULT_BACKEND, make_batch
from morphdistill.sim.observation import (
    GLOBAL_SIZE,
    N_CELLS,
    active_cells,
    cell_features,
    global_view,
    time_signal,
)
from morphdistill.sim.tasks import TaskSpec, get_task


def _row_state(sim) -> dict[str, np.ndarray]:
    """The per-robot state arrays of an engine batch: its ndarray attributes with B rows."""
    return {
        k: v
        for k, v in vars(sim).items()
        if isinstance(v, np.ndarray) and v.ndim >= 1 and v.shape[0] == sim.n
    }


def reset_rows(sim, rows: Sequence[int]) -> None:
    """Put robots `rows` of a PhysicsBatch back to their initial state, the others untouched.

    The PhysicsBatch interface only resets the whole batch. A backend with `reset_rows` is used as
    is; evogym resets its per-robot environments; the engine (all state in arrays with one row
    per robot) is reset whole and the other robots' rows are written back.
    """
    rows = [int(b) for b in rows]
    if not rows:
        return
    if hasattr(sim, "reset_rows"):
        sim.reset_rows(rows)
        return
    envs = getattr(sim, "envs", None)
    if envs is not None:
        for b in rows:
            envs[b].reset()
        return
    keep = np.setdiff1d(np.arange(sim.n), rows)
    saved = {k: v[keep].copy() for k, v in _row_state(sim).items()}
    sim.reset()
    for k, v in saved.items():
        getattr(sim, k)[keep] = v


class BodiesVecEnv(VecEnv):
    """B bodies as B sub-environments of one SB3 VecEnv, stepped together in one physics batch.

    Args:
        task: task id or spec.
        bodies: B valid (5, 5) bodies.
        seed: root of the noise streams (episode e of body b uses `item_seed(root, b, e)`).
        backend: physics backend name (`engine` or `evogym`).
        max_decisions: decisions per episode; None keeps the task's (100).

    Attributes:
        raw_obs: (B, 201) float64, the current noisy observations (SB3 gets them as float32).
        episode: (B,) int64, episodes started per body.
        decision: (B,) int64, decisions taken in the current episode.
    """

    def __init__(
        self,
        task: str | TaskSpec,
        bodies: Sequence[np.ndarray],
        *,
        seed: int | np.random.SeedSequence = 0,
        backend: str = DEFAULT_BACKEND,
        max_decisions: int | None = None,
    ) -> None:
        self.spec = get_task(task)
        self.bodies = [validate(b) for b in bodies]
        n = len(self.bodies)
        if n == 0:
            raise ValueError("bodies must hold at least one body; got none")
        self.limit = self.spec.max_decisions if max_decisions is None else int(max_decisions)
        if self.limit < 1:
            raise ValueError(f"max_decisions must be >= 1; got {self.limit}")
        self.backend = backend
        self.root = (
            seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(int(seed))
        )
        self.render_mode = None
        self.sim = make_batch(backend, self.spec.env_id, self.bodies)
        self._acts = [active_cells(b) for b in self.bodies]
        self.raw_obs = np.zeros((n, GLOBAL_SIZE))
        self.episode = np.zeros(n, np.int64)
        self.decision = np.zeros(n, np.int64)
        self.ep_return = np.zeros(n)
        self.rngs: list[np.random.Generator | None] = [None] * n
        # Finished exploration episodes since the last `pop_episode_stats` (per body).
        self.finished_returns: list[list[float]] = [[] for _ in range(n)]
        self._actions: np.ndarray | None = None
        obs_space = spaces.Box(-np.inf, np.inf, (GLOBAL_SIZE,), np.float32)
        act_space = spaces.Box(
            np.float32(self.spec.action_low),
            np.float32(self.spec.action_high),
            (N_CELLS,),
            np.float32,
        )
        super().__init__(n, obs_space, act_space)

    # ------------------------------------------------------------------ episodes
    def _start(self, b: int) -> None:
        self.rngs[b] = np.random.default_rng(item_seed(self.root, b, int(self.episode[b])))
        self.episode[b] += 1
        self.decision[b] = 0
        self.ep_return[b] = 0.0

    def _observe(self, b: int) -> np.ndarray:
        pos, vel = self.sim.robot_points(b)
        t = time_signal(int(self.decision[b]), self.spec.time_period)
        clean = global_view(cell_features(self.bodies[b], pos, vel), t)
        return clean + self.rngs[b].normal(0.0, self.spec.obs_noise_std, GLOBAL_SIZE)

    def _obs32(self) -> np.ndarray:
        return self.raw_obs.astype(np.float32)

    def reset(self) -> np.ndarray:
        """Start a new episode on every body; (B, 201) float32 observations."""
        self.sim.reset()
        for b in range(self.num_envs):
            self._start(b)
            self.raw_obs[b] = self._observe(b)
        self._reset_seeds()
        self._reset_options()
        return self._obs32()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, N_CELLS)

    def step_wait(self):
        """One decision on every body; finished bodies start a new episode (SB3's auto-reset)."""
        spec, n = self.spec, self.num_envs
        if self._actions is None:
            raise RuntimeError("step_wait called without step_async")
        actions = self._actions.copy()
        self._actions = None
        for b in range(n):
            actions[b] += self.rngs[b].normal(0.0, spec.act_noise_std, N_CELLS)
        send = [actions[b][self._acts[b]] for b in range(n)]
        rewards = np.zeros(n)
        goal = np.zeros(n, bool)
        unstable = np.zeros(n, bool)
        stepping = np.ones(n, bool)
        for _ in range(spec.action_repeat):
            if not stepping.any():
                break
            res = self.sim.step([send[b] if stepping[b] else None for b in range(n)])
            idx = np.flatnonzero(stepping)
            rewards[idx] += res.reward[idx]
            # Accumulated step by step, in rollout's order, so returns match it to the last bit.
            self.ep_return[idx] += res.reward[idx]
            goal[idx] |= res.goal[idx]
            unstable[idx] |= res.unstable[idx]
            stepping &= ~(res.goal | res.unstable)
        rewards -= spec.decision_penalty
        self.decision += 1
        self.ep_return -= spec.decision_penalty
        terminated = goal | unstable
        truncated = (self.decision >= self.limit) & ~terminated
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        for b in range(n):
            self.raw_obs[b] = self._observe(b)
            if dones[b]:
                infos[b]["terminal_observation"] = self.raw_obs[b].astype(np.float32)
                infos[b]["TimeLimit.truncated"] = bool(truncated[b])
                infos[b]["episode"] = {"r": float(self.ep_return[b]), "l": int(self.decision[b])}
                infos[b]["reached_goal"] = bool(goal[b])
                infos[b]["unstable"] = bool(unstable[b])
                self.finished_returns[b].append(float(self.ep_return[b]))
        done_rows = np.flatnonzero(dones)
        if done_rows.size:
            reset_rows(self.sim, done_rows)
            for b in done_rows:
                self._start(int(b))
                self.raw_obs[b] = self._observe(int(b))
        return self._obs32(), rewards.astype(np.float32), dones, infos

    def pop_episode_stats(self) -> list[list[float]]:
        """Per body, the returns of the episodes finished since the last call."""
        out, self.finished_returns = self.finished_returns, [[] for _ in range(self.num_envs)]
        return out

    # ------------------------------------------------------------------ checkpoint
    def can_snapshot(self) -> bool:
        """Whether the physics state can be saved (the engine: yes; evogym's C++ sims: no)."""
        return getattr(self.sim, "envs", None) is None and not hasattr(self.sim, "reset_rows")

    def state_dict(self) -> dict[str, Any]:
        """Counters, noise streams, observations and (engine) physics arrays, for a checkpoint."""
        state: dict[str, Any] = {
            "episode": self.episode.copy(),
            "decision": self.decision.copy(),
            "ep_return": self.ep_return.copy(),
            "raw_obs": self.raw_obs.copy(),
            "rng_states": [None if r is None else r.bit_generator.state for r in self.rngs],
            "finished_returns": [list(x) for x in self.finished_returns],
        }
        if self.can_snapshot():
            state["sim"] = {k: v.copy() for k, v in _row_state(self.sim).items()}
        return state

    def load_state_dict(self, state: dict[str, Any]) -> bool:
        """Restore `state_dict()`. Returns False if the physics could not be restored: the caller
        must then `reset()` (new episodes; the counters continue, so noise streams stay fresh)."""
        self.episode = np.asarray(state["episode"], np.int64).copy()
        self.finished_returns = [list(x) for x in state["finished_returns"]]
        sim_state = state.get("sim")
        if sim_state is None or not self.can_snapshot():
            return False
        self.decision = np.asarray(state["decision"], np.int64).copy()
        self.ep_return = np.asarray(state["ep_return"], np.float64).copy()
        self.raw_obs = np.asarray(state["raw_obs"], np.float64).copy()
        for b, st in enumerate(state["rng_states"]):
            rng = np.random.default_rng()
            rng.bit_generator.state = st
            self.rngs[b] = rng
        current = _row_state(self.sim)
        for k, v in sim_state.items():
            if k not in current or current[k].shape != v.shape:
                return False
        for k, v in sim_state.items():
            current[k][...] = v
        return True

    def resume_without_physics(self) -> np.ndarray:
        """New episodes on every body after a checkpoint without physics (episode counts kept)."""
        return self.reset()

    # ------------------------------------------------------------------ VecEnv plumbing
    def close(self) -> None:
        self.sim.close()

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        return [
            getattr(self, method_name)(*method_args, **method_kwargs)
            for _ in self._indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._indices(indices)]
