"""The physics-backend interface: a batch of robots, each in its own world, stepped in lock-step.

Everything the paper adds on top (observations, noise, action repeat, penalties, episode limits)
lives in `morphdistill.sim.rollout` and is shared by every backend, so a backend only moves physics:
`evogym` (the real simulator, one C++ sim per robot) and `engine` (the batched port).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from morphdistill.names import BACKENDS, DEFAULT_BACKEND
from morphdistill.sim.physics import BackendUnavailableError, PhysicsBatch, StepResult

__all__ = [
    "BACKENDS",
    "DEFAULT_BACKEND",
    "BackendUnavailableError",
    "PhysicsBatch",
    "StepResult",
    "make_batch",
]


def make_batch(backend: str, env_id: str, bodies: Sequence[np.ndarray]) -> PhysicsBatch:
    """Build a PhysicsBatch of `bodies` (each (5, 5) int8, validated) on the named backend."""
    if backend == "evogym":
        from morphdistill.sim.evogym_backend import EvogymBatch

        return EvogymBatch(env_id, bodies)
    if backend == "engine":
        from morphdistill.sim.engine import EngineBatch

        return EngineBatch(env_id, bodies)
    raise ValueError(f"unknown backend {backend!r}; known: {', '.join(BACKENDS)}")
