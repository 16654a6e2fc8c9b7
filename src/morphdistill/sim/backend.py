"""The physics-backend interface: a batch of robots, each in its own world, stepped in lock-step.

Everything the paper adds on top (observations, noise, action repeat, penalties, episode limits)
lives in `morphdistill.sim.rollout` and is shared by every backend, so a backend only moves physics:
`evogym` (the real simulator, one C++ sim per robot) and `engine` (the batched port).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np


@dataclass
class StepResult:
    """What one env step (30 physics updates) returned for each robot of a batch.

    Attributes:
        reward: (B,) float64, evogym's own reward for the step: delta x of the robot's centre of
            mass (x0.1 units), -3 if unstable, +1 on reaching the goal. NaN for skipped robots.
        goal: (B,) bool, the centre of mass passed the task's goal this step.
        unstable: (B,) bool, evogym reported an unstable simulation this step.
    """

    reward: np.ndarray
    goal: np.ndarray
    unstable: np.ndarray


class PhysicsBatch(Protocol):
    """B robots, each in its own copy of the task's world, stepped in lock-step.

    Robots whose action is None in `step` are skipped (finished episodes drop out).
    """

    n: int

    def reset(self) -> None:
        """Put every robot back to its initial state."""

    def step(self, actions: Sequence[np.ndarray | None]) -> StepResult:
        """One env step. `actions[b]` is (n_actuators_b,) float64 in [0.6, 1.6] or None."""

    def robot_points(self, b: int) -> tuple[np.ndarray, np.ndarray]:
        """Robot b's point-mass positions and velocities, each (2, N) float64, x0.1 units,
        in evogym's point order (the order `object_pos_at_time(t, 'robot')` returns)."""

    def close(self) -> None:
        """Free resources."""


class BackendUnavailableError(RuntimeError):
    """The backend's compiled part is not installed."""


BACKENDS = ("evogym", "engine")
# The batched port, proven equal to evogym by the parity suite (tests/sim/engine, docs/engine.md);
# evogym stays the reference, one `--backend evogym` away.
DEFAULT_BACKEND = "engine"


def make_batch(backend: str, env_id: str, bodies: Sequence[np.ndarray]) -> PhysicsBatch:
    """Build a PhysicsBatch of `bodies` (each (5, 5) int8, validated) on the named backend."""
    if backend == "evogym":
        from morphdistill.sim.evogym_backend import EvogymBatch

        return EvogymBatch(env_id, bodies)
    if backend == "engine":
        from morphdistill.sim.engine import EngineBatch

        return EngineBatch(env_id, bodies)
    raise ValueError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
