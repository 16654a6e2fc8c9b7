"""Run configs for `explore` (MAP-Elites) and `evolve` (AFPO): frozen dataclasses, TOML presets.

A config holds everything that decides a run's result. How it is computed (executor, workers,
backend address) is chosen per invocation and may change on `--resume` without changing the result.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from morphdistill.configs import (
    PresetSource,
    config_from_dict,
    config_to_dict,
    load_config,
    to_json,
)
from morphdistill.errors import MorphdistillError
from morphdistill.names import (
    DEFAULT_BACKEND,
    DEFAULT_CONTROLLER,
    DEFAULT_TASK,
    is_controller_kind,
)

JOINT = ("min", "mean", "max")


class ConfigError(MorphdistillError, ValueError):
    """A config, preset or TOML file that cannot be used; the message says why."""


@dataclass(frozen=True)
class ExploreConfig:
    """MAP-Elites run (`morphdistill explore`).

    Attributes:
        task: task name or id (`walker`, `bridgewalker`).
        generations: ask/tell cycles in total; the first is 16 random bodies (paper: 20,000).
        seed: seeds the searcher and, per generation, the evaluation noise.
        repeats: episodes per evaluation; fitness is their mean (paper: 5).
        max_decisions: decisions per episode; 0 keeps the task's (100).
        batch_size: parent cells picked per generation (paper: 16).
        n_random: extra random newcomers per generation (paper's text: 0; the code had a flag).
        body_mutation_prob: chance a child is a body mutation rather than a controller mutation.
        sigma: standard deviation of N(0, sigma) added to every weight by a controller mutation.
        voxel_mutation_rate: per-voxel change probability of a body mutation.
        controller: evolved controller kind.
        backend: physics backend: `engine` (default, the batched port) or `evogym` (the
            reference).
        checkpoint_every: generations between checkpoints (the last generation always gets one).
        keep_checkpoints: how many recent checkpoints to keep.
    """

    task: str = DEFAULT_TASK
    generations: int = 20000
    seed: int = 0
    repeats: int = 5
    max_decisions: int = 0
    batch_size: int = 16
    n_random: int = 0
    body_mutation_prob: float = 0.5
    sigma: float = 0.1
    voxel_mutation_rate: float = 0.1
    controller: str = DEFAULT_CONTROLLER
    backend: str = DEFAULT_BACKEND
    checkpoint_every: int = 50
    keep_checkpoints: int = 3
    PRESETS_FROM: ClassVar[PresetSource] = PresetSource("explore.toml", ConfigError)

    def __post_init__(self) -> None:
        from morphdistill import validation as V

        _check_common(self)
        V.check_int(ConfigError, "batch_size", self.batch_size, lo=1)
        V.check_float(ConfigError, "body_mutation_prob", self.body_mutation_prob, 0.0, 1.0)
        V.check_float(ConfigError, "voxel_mutation_rate", self.voxel_mutation_rate, 0.0, 1.0)
        V.check_limits(ConfigError, "explore", self)
        _check_episodes(self, self.batch_size + self.n_random, "batch_size + n_random")


@dataclass(frozen=True)
class EvolveConfig:
    """AFPO run (`morphdistill evolve`) on one fixed body or several at once.

    Attributes:
        task: task name or id.
        bodies: body names or text forms; several are evaluated jointly.
        joint: how per-body fitness is combined: min (paper), mean or max.
        generations: ask/tell cycles in total, the initial population's evaluation included.
        seed: seeds the searcher and the per-generation evaluation noise.
        repeats: episodes per evaluation (paper: 5).
        max_decisions: decisions per episode; 0 keeps the task's (100).
        population: survivors per generation (paper: 16).
        n_random: random newcomers per generation.
        sigma: standard deviation of N(0, sigma) added to every weight.
        controller: evolved controller kind.
        init_params: path of a controller file (`morphdistill.controllers.save_controller`) or
            `pretrained:NAME`, every initial individual and newcomer starts from (finetuning);
            empty: random init.
        backend: physics backend.
        checkpoint_every: generations between checkpoints.
        keep_checkpoints: how many recent checkpoints to keep.
    """

    task: str = DEFAULT_TASK
    bodies: tuple[str, ...] = ("biped",)
    joint: str = "min"
    generations: int = 300
    seed: int = 0
    repeats: int = 5
    max_decisions: int = 0
    population: int = 16
    n_random: int = 1
    sigma: float = 0.1
    controller: str = DEFAULT_CONTROLLER
    init_params: str = ""
    backend: str = DEFAULT_BACKEND
    checkpoint_every: int = 10
    keep_checkpoints: int = 3
    PRESETS_FROM: ClassVar[PresetSource] = PresetSource("evolve.toml", ConfigError)

    def __post_init__(self) -> None:
        _check_common(self)
        if not self.bodies:
            raise ConfigError("evolve needs at least one body (--body NAME_OR_TEXT)")
        if self.joint not in JOINT:
            raise ConfigError(f"joint must be one of {', '.join(JOINT)}; got {self.joint!r}")
        from morphdistill import validation as V

        V.check_int(ConfigError, "population", self.population, lo=1)
        if not isinstance(self.init_params, str):
            raise ConfigError(f"init_params must be a file path; got {self.init_params!r}")
        V.check_limits(ConfigError, "evolve", self)
        n = (self.population + self.n_random) * len(self.bodies)
        _check_episodes(self, n, "(population + n_random) x bodies")


def _check_common(cfg: Any) -> None:
    from morphdistill import validation as V

    err = ConfigError
    for name in ("generations", "repeats", "checkpoint_every", "keep_checkpoints"):
        V.check_int(err, name, getattr(cfg, name), lo=1)
    V.check_int(err, "seed", cfg.seed, lo=0, hi=V.SEED_MAX)
    V.check_int(err, "max_decisions", cfg.max_decisions, lo=0, note=" (0: the task's)")
    V.check_int(err, "n_random", cfg.n_random, lo=0)
    V.check_float(err, "sigma", cfg.sigma, lo=0.0)
    V.check_choice(err, "backend", cfg.backend, V.BACKENDS)
    if not is_controller_kind(cfg.controller):
        raise err(
            f"unknown controller {cfg.controller!r}; known: {', '.join(V.CONTROLLERS)} and "
            "global_fc_wW_dD (a wider Global FC)"
        )
    if not isinstance(cfg.task, str) or not cfg.task:
        raise ConfigError(f"task must be a task name (walker, bridgewalker); got {cfg.task!r}")


def _check_episodes(cfg: Any, items: int, what: str) -> None:
    """One generation's episodes (items x repeats) within what one evaluation call may hold."""
    from morphdistill import validation as V

    if items * cfg.repeats > V.MAX_EPISODES_PER_CALL:
        raise ConfigError(
            f"{what} x repeats must be <= {V.MAX_EPISODES_PER_CALL:,} episodes per generation; "
            f"got {items:,} x {cfg.repeats:,}; lower one of them"
        )


__all__ = [
    "ConfigError",
    "EvolveConfig",
    "ExploreConfig",
    "config_from_dict",
    "config_to_dict",
    "load_config",
    "to_json",
]
