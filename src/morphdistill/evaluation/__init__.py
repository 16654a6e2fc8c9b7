"""Rollout and fitness for a batch of (body, controller); executors (serial, process, dask)."""

from morphdistill.evaluation.evaluate import EvalResult, evaluate, item_seed, joint_fitness
from morphdistill.evaluation.executors import (
    EXECUTORS,
    DaskExecutor,
    Outcome,
    ProcessExecutor,
    SerialExecutor,
    make_executor,
)

__all__ = [
    "EXECUTORS",
    "DaskExecutor",
    "EvalResult",
    "Outcome",
    "ProcessExecutor",
    "SerialExecutor",
    "evaluate",
    "item_seed",
    "joint_fitness",
    "make_executor",
]
