"""The reference backend: one real evogym simulation per robot, stepped in a Python loop."""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

from morphdistill.sim.physics import BackendUnavailableError, StepResult
from morphdistill.sim.tasks import TASKS

_GOAL_X = {t.env_id: t.goal_x for t in TASKS.values()}


def _import_evogym():
    try:
        with warnings.catch_warnings():
            # evogym imports pkg_resources, deprecated upstream; harmless while setuptools<81.
            warnings.simplefilter("ignore", UserWarning)
            import evogym
            import evogym.envs
            import gymnasium as gym
            from evogym.envs.base import EvoGymBase
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise BackendUnavailableError(
            f"the evogym backend needs the compiled evogym ({exc}); run `make setup` "
            "or scripts/build-evogym"
        ) from exc
    # evogym prints its version to stdout on the first sim; keep stdout for our own output.
    evogym.EvoSim._has_displayed_version = True
    return evogym, gym, EvoGymBase


class EvogymBatch:
    """B evogym environments, one per body. Reward, goal and instability exactly as
    evogym's Walker-v0 / BridgeWalker-v0 `step` (evogym/envs/walk.py), without its print."""

    def __init__(self, env_id: str, bodies: Sequence[np.ndarray]) -> None:
        evogym, gym, self._base = _import_evogym()
        if env_id not in _GOAL_X:
            raise ValueError(f"unsupported evogym environment {env_id!r}")
        self._goal_x = _GOAL_X[env_id]
        self.envs = []
        for body in bodies:
            body = np.asarray(body, dtype=np.int64)
            env = gym.make(env_id, body=body, connections=evogym.get_full_connectivity(body))
            self.envs.append(env.unwrapped)
        self.n = len(self.envs)

    def reset(self) -> None:
        for env in self.envs:
            env.reset()

    def step(self, actions: Sequence[np.ndarray | None]) -> StepResult:
        reward = np.full(self.n, np.nan)
        goal = np.zeros(self.n, bool)
        unstable = np.zeros(self.n, bool)
        for b, (env, a) in enumerate(zip(self.envs, actions, strict=True)):
            if a is None:
                continue
            pos_1 = env.object_pos_at_time(env.get_time(), "robot")
            # EvoGymBase.step clips to [0.6, 1.6] and runs the C++ step; returns "unstable".
            unstable[b] = bool(self._base.step(env, {"robot": np.asarray(a, dtype=np.float64)}))
            pos_2 = env.object_pos_at_time(env.get_time(), "robot")
            r = np.mean(pos_2, 1)[0] - np.mean(pos_1, 1)[0]
            if unstable[b]:
                r -= 3.0
            if np.mean(pos_2, 1)[0] > self._goal_x:
                goal[b] = True
                r += 1.0
            reward[b] = r
        return StepResult(reward=reward, goal=goal, unstable=unstable)

    def robot_points(self, b: int) -> tuple[np.ndarray, np.ndarray]:
        env = self.envs[b]
        t = env.get_time()
        return env.object_pos_at_time(t, "robot"), env.object_vel_at_time(t, "robot")

    def close(self) -> None:
        for env in self.envs:
            env.close()
        self.envs = []
