"""The TD3 run's config: one frozen dataclass, TOML presets (`[td3.NAME]` of `presets/td3.toml`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

from morphdistill.configs import (
    PresetSource,
    config_from_dict,
    config_to_dict,
    load_config,
    to_json,
)
from morphdistill.errors import MorphdistillError
from morphdistill.names import BACKENDS, DEFAULT_BACKEND, DEFAULT_DEVICE, DEVICES

BUDGETS = ("per_body", "total")


class TD3ConfigError(MorphdistillError, ValueError):
    """A config value, preset or TOML file that cannot be used; the message says why."""


@dataclass(frozen=True)
class TD3Config:
    """Everything that decides a TD3 run's result. Defaults: CleanRL's `td3_continuous_action.py`
    (the paper says it started from CleanRL and gives no hyper-parameters), except the actor,
    which is the paper's Global FC (201-32-25, ReLU); see docs/td3.md.

    Attributes:
        steps: environment transitions to train for (CleanRL total_timesteps 1e6), per body or in
            all as `budget` says.
        budget: how `steps`, `learning_starts` and `eval_every` count: `per_body` (default) counts
            each body's own transitions, so a joint run on K bodies trains for K x steps in all
            and every body sees what an isolated run sees (as AFPO's joint runs evaluate every
            body in every generation); `total` counts all bodies together (SB3's num_timesteps).
        learning_starts: transitions of uniform random actions before learning (CleanRL 25e3).
        buffer_size: replay buffer capacity in transitions (CleanRL 1e6).
        batch_size: replay samples per gradient step (CleanRL 256).
        lr: Adam learning rate of actor and critics (CleanRL 3e-4).
        gamma: discount (CleanRL 0.99).
        tau: target-network Polyak rate (CleanRL 0.005).
        policy_noise: target policy smoothing noise std, in units of half the action range
            (CleanRL 0.2).
        noise_clip: clip of that noise, same units (CleanRL 0.5).
        exploration_noise: Gaussian exploration noise std, same units (CleanRL 0.1).
        policy_frequency: critic updates per actor (and target) update (CleanRL 2).
        gradient_steps: gradient steps per vectorised step; -1 = one per transition collected
            (CleanRL's ratio: one update per environment step).
        critic_hidden: hidden layer sizes of each of the two critics (CleanRL 256, 256).
        max_decisions: decisions per episode, training and evaluation; 0 keeps the task's (100).
        eval_every: transitions between evaluations (also evaluated at 0 and at the end).
        eval_episodes: noisy episodes per body per evaluation (the paper's fitness: 5).
        checkpoint_every: evaluations between checkpoints (the last one always gets one).
        keep_checkpoints: how many recent checkpoints to keep.
        torch_threads: torch's intra-op threads while training; 0 keeps torch's default. In the
            config because the last bits of a float reduction can depend on the thread count.
        seed: seeds the environment noise, SB3 (torch init, exploration, replay sampling) and
            the evaluations.
        backend: physics backend (`engine` default; `evogym` is the reference, slower, and its
            checkpoints cannot hold the episodes in progress).
        device: where the networks train: cpu (default), cuda, or auto (cuda when torch sees a
            GPU). The last bits of a float reduction can differ across devices.
    """

    steps: int = 1_000_000
    budget: str = "per_body"
    learning_starts: int = 25_000
    buffer_size: int = 1_000_000
    batch_size: int = 256
    lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    exploration_noise: float = 0.1
    policy_frequency: int = 2
    gradient_steps: int = -1
    critic_hidden: tuple[int, ...] = (256, 256)
    max_decisions: int = 0
    eval_every: int = 10_000
    eval_episodes: int = 5
    checkpoint_every: int = 1
    keep_checkpoints: int = 2
    torch_threads: int = 1
    seed: int = 0
    backend: str = DEFAULT_BACKEND
    device: str = DEFAULT_DEVICE
    # a user's file may hold its keys in a [td3] table; a config written before `budget` existed
    # counted its transitions over all bodies together: it reads as budget `total`
    PRESETS_FROM: ClassVar[PresetSource] = PresetSource(
        "td3.toml",
        TD3ConfigError,
        table=("td3",),
        file_table="td3",
        old_defaults={"budget": "total"},
    )

    def __post_init__(self) -> None:
        for name in (
            "steps",
            "buffer_size",
            "batch_size",
            "policy_frequency",
            "eval_every",
            "eval_episodes",
            "checkpoint_every",
            "keep_checkpoints",
        ):
            if getattr(self, name) < 1:
                raise TD3ConfigError(f"{name} must be >= 1; got {getattr(self, name)}")
        for name in ("learning_starts", "max_decisions", "torch_threads", "seed"):
            if getattr(self, name) < 0:
                raise TD3ConfigError(f"{name} must be >= 0; got {getattr(self, name)}")
        if self.gradient_steps < -1 or self.gradient_steps == 0:
            raise TD3ConfigError(
                f"gradient_steps must be >= 1, or -1 (one per transition); got "
                f"{self.gradient_steps}"
            )
        if not self.critic_hidden or any(
            not isinstance(h, int) or isinstance(h, bool) or h < 1 for h in self.critic_hidden
        ):
            raise TD3ConfigError(
                f"critic_hidden must be a non-empty list of layer sizes >= 1; got "
                f"{list(self.critic_hidden)}"
            )
        if not self.lr > 0:
            raise TD3ConfigError(f"lr must be > 0; got {self.lr}")
        for name in ("gamma", "tau"):
            if not 0.0 < getattr(self, name) <= 1.0:
                raise TD3ConfigError(f"{name} must be in (0, 1]; got {getattr(self, name)}")
        for name in ("policy_noise", "noise_clip", "exploration_noise"):
            if not getattr(self, name) >= 0:
                raise TD3ConfigError(f"{name} must be >= 0; got {getattr(self, name)}")
        if self.backend not in BACKENDS:
            raise TD3ConfigError(f"unknown backend {self.backend!r}; known: {', '.join(BACKENDS)}")
        if self.device not in DEVICES:
            raise TD3ConfigError(f"device must be one of {', '.join(DEVICES)}; got {self.device!r}")
        if self.budget not in BUDGETS:
            raise TD3ConfigError(f"budget must be one of {', '.join(BUDGETS)}; got {self.budget!r}")
        from morphdistill import validation as V

        V.check_limits(TD3ConfigError, "train-td3", self)

    def for_bodies(self, n_bodies: int) -> TD3Config:
        """The same run with its counts over all `n_bodies` bodies together (budget `total`)."""
        if self.budget == "total":
            return self
        k = int(n_bodies)
        return dataclasses.replace(
            self,
            budget="total",
            steps=self.steps * k,
            learning_starts=self.learning_starts * k,
            eval_every=self.eval_every * k,
        )


__all__ = [
    "BUDGETS",
    "TD3Config",
    "TD3ConfigError",
    "config_from_dict",
    "config_to_dict",
    "load_config",
    "to_json",
]
