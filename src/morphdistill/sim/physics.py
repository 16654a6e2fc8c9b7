"""The types every physics backend shares: one step's result, the batch protocol, the error of a
backend that is not installed. Kept apart from `sim.backend` (which picks a backend and imports
them lazily), so backends import these without an import circle."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from morphdistill.errors import MorphdistillError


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


class BackendUnavailableError(MorphdistillError, RuntimeError):
    """The backend's compiled part is not installed."""
