"""Tasks (Walker, BridgeWalker) and physics backends behind one batch-first interface.

Observation features, action mapping and reward shaping live here, once. evogym is imported only
when the evogym backend is built.
"""

from morphdistill.sim.backend import (
    BACKENDS,
    DEFAULT_BACKEND,
    BackendUnavailableError,
    PhysicsBatch,
    StepResult,
    make_batch,
)
from morphdistill.sim.rollout import Policy, RolloutResult, rollout
from morphdistill.sim.tasks import (
    BRIDGE_WALKER,
    TASKS,
    WALKER,
    TaskSpec,
    UnknownTaskError,
    get_task,
)

__all__ = [
    "BACKENDS",
    "BRIDGE_WALKER",
    "DEFAULT_BACKEND",
    "TASKS",
    "WALKER",
    "BackendUnavailableError",
    "PhysicsBatch",
    "Policy",
    "RolloutResult",
    "StepResult",
    "TaskSpec",
    "UnknownTaskError",
    "get_task",
    "make_batch",
    "rollout",
]
