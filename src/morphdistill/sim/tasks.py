"""Versioned task specs: the paper's semantics on top of an evogym environment, held in one place.

A task id is `<name>-v<version>`, e.g. `walker-v1`. Changing any semantic below means a new version.
"""

from __future__ import annotations

from dataclasses import dataclass

from morphdistill.errors import MorphdistillError


@dataclass(frozen=True)
class TaskSpec:
    """Everything that defines an episode of the paper's task.

    Attributes:
        name: short name used on the command line (`walker`, `bridgewalker`).
        version: semantic version of this spec (the `-vN` of the task id).
        env_id: the evogym environment providing world, start position, reward and goal.
        action_repeat: simulation steps each decision is held for (rewards summed).
        max_decisions: decisions per episode (evogym's 500-step limit / action_repeat).
        decision_penalty: subtracted once per decision ("finish as fast as possible").
        obs_noise_std: standard deviation of N(0, s) added to every observation entry.
        act_noise_std: standard deviation of N(0, s) added to every action output.
        action_low, action_high: the controller output range (target length / rest length).
        time_period: decisions per period of the time signal sin(pi * (k mod P) / P).
        goal_bonus: evogym's reward for reaching the goal (informational; evogym applies it).
        unstable_penalty: evogym's reward on instability (informational; evogym applies it).
        goal_x: evogym's goal, the robot's centre-of-mass x (x0.1 units) that ends the episode.
    """

    name: str
    version: int
    env_id: str
    action_repeat: int = 5
    max_decisions: int = 100
    decision_penalty: float = 0.05
    obs_noise_std: float = 0.01
    act_noise_std: float = 0.01
    action_low: float = 0.6
    action_high: float = 1.6
    time_period: int = 25
    goal_bonus: float = 1.0
    unstable_penalty: float = 3.0
    goal_x: float = 9.9

    @property
    def task_id(self) -> str:
        """The versioned id, e.g. `walker-v1`."""
        return f"{self.name}-v{self.version}"

    @property
    def max_sim_steps(self) -> int:
        """Simulation steps in a full episode."""
        return self.max_decisions * self.action_repeat


WALKER = TaskSpec(name="walker", version=1, env_id="Walker-v0", goal_x=9.9)
BRIDGE_WALKER = TaskSpec(name="bridgewalker", version=1, env_id="BridgeWalker-v0", goal_x=6.0)

TASKS: dict[str, TaskSpec] = {t.task_id: t for t in (WALKER, BRIDGE_WALKER)}
_ALIASES = {
    "walker": WALKER,
    "walker-v0": WALKER,
    "bridgewalker": BRIDGE_WALKER,
    "bridgewalker-v0": BRIDGE_WALKER,
    "bridge": BRIDGE_WALKER,
}


class UnknownTaskError(MorphdistillError, ValueError):
    """A task name that is not registered."""


def get_task(task: str | TaskSpec) -> TaskSpec:
    """Resolve a task id, alias (`walker`) or evogym id (`Walker-v0`) to its spec."""
    if isinstance(task, TaskSpec):
        return task
    key = task.strip().lower()
    if key in TASKS:
        return TASKS[key]
    if key in _ALIASES:
        return _ALIASES[key]
    known = ", ".join(sorted(TASKS)) + " (aliases: walker, bridgewalker)"
    raise UnknownTaskError(f"unknown task {task!r}; known: {known}")
