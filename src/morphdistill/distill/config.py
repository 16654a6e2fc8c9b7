"""The distillation run's config: one frozen dataclass, TOML presets (`presets/distill.toml`)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, ClassVar

from morphdistill.configs import (
    PresetSource,
    config_from_dict,
    config_to_dict,
    layer_tables,
    layer_values,
    load_config,
    to_json,
)
from morphdistill.errors import MorphdistillError
from morphdistill.names import (
    BACKENDS,
    DEFAULT_BACKEND,
    DEFAULT_CONTROLLER,
    DEFAULT_DEVICE,
    DEFAULT_RECIPE,
    DEVICES,
)
from morphdistill.names import CONTROLLER_KINDS as MODELS

# Beside MODELS: wider / deeper Global FC students, global_fc_w{width}_d{depth} (see models.py).
DTYPES = ("float64", "float32")
LOSSES = ("all", "actuators")
SAMPLINGS = ("pooled", "per_teacher")
DAGGER_BODIES = ("teachers", "between", "both")


_WIDE = re.compile(r"^global_fc_w([1-9]\d{0,3})_d([1-8])$")


class DistillConfigError(MorphdistillError, ValueError):
    """A config value, preset or TOML file that cannot be used; the message says why."""


@dataclass(frozen=True)
class DistillConfig:
    """Everything that decides a distillation run's result (executors do not).

    Attributes:
        teachers: which map elites teach: `all`, `top:K%` (floor(K% x n) fittest), `spread:N`
            (N elites spread over the descriptor plane) or `best:N`.
        model: the student: global_fc, global_tx or modular_fc.
        episodes: noisy episodes recorded per teacher (paper: 100).
        max_decisions: decisions per episode when recording and assessing; 0 keeps the task's (100).
        train_fraction: share of the pooled, shuffled pairs used for training; the rest validates
            (paper: 0.8, split at the pair level).
        collect_block: teachers per `evaluate` call while recording. Part of the config because
            each block gets its own noise stream; it bounds the memory of one call.
        steps: Adam steps (paper: 100,000).
        batch_size: samples per step, drawn uniformly with replacement (paper: 128). For the modular
            student a sample is one active voxel, as in the authors' modular dataset.
        lr: Adam learning rate (paper: 1e-3).
        val_every: steps between validation MSEs in metrics.jsonl (paper: 100).
        val_samples: validation pairs in the fixed, seeded validation subset; 0 uses all of them.
        checkpoint_every: steps between checkpoints (the last step always gets one).
        keep_checkpoints: how many recent checkpoints to keep.
        torch_threads: torch's intra-op threads while training; 0 keeps torch's default. In the
            config because the last bits of a float reduction can depend on the thread count, so
            a resume must use the same. 1 is fastest for these small models on a busy machine.
            A float32 Global Tx on the CPU with N > 1 splits each batch over N threads instead
            (`distill.tx_backward`): 2 for it on 2 cores.
        seed: seeds the recording noise, the shuffle, torch's initialization and the batches.
        backend: physics backend for recording and assessing (`evogym` is the reference).
        assess_runs: noisy episodes per body for the student and for each teacher (paper: 10).
        ratio_offset: the shift of the relative performance's fallback, (student - offset) /
            (teacher - offset), used when some teacher's fitness is not positive (else the
            paper's student / teacher; `morphdistill.stats.relative_performance`). The default -10
            is below the task's reward floor (about -8), so both sides are positive.
        recipe: the name of the recipe (`presets/distill.toml` table `recipe.NAME`) applied over
            the preset; `paper` (the default) changes nothing. Recorded for the record.
        dtype: float64 (the authors'; bit for bit as before) or float32 (faster; a test shows the
            assessed student is no worse on the same data).
        device: cpu (default), cuda, or auto (cuda when available). Where the student trains.
        loss: all (the paper: MSE over all 25 output slots) or actuators (MSE over each pair's
            actuator slots only, the slots its body can use).
        sampling: pooled (the paper with one archive file: uniform over all pairs) or
            per_teacher (batch_size // T pairs from each teacher, the authors' balancing when
            several dataset files are given, as for the 81 fixed-body combinations).
        dagger_iters: DAgger rounds after the first training (0: none, the paper). Each round rolls
            the student out on every teacher's body, labels the visited observations with that
            teacher's noise-free action, adds them to the training pairs and trains on.
        dagger_episodes: student episodes per body per DAgger round.
        dagger_bodies: the bodies of the DAgger rounds: teachers (each teacher's own, labelled by
            it), between (the bodies on one-voxel paths between `dagger_pairs` random teacher
            pairs, labelled by the closest teacher: `distill.augment`) or both.
        dagger_pairs: teacher pairs whose paths give the "between" bodies.
        augment: morphological augmentation (`distill.augment`): one-voxel neighbours per
            teacher body recorded with that teacher's controller and trained on beside the
            teachers' pairs (0: none, the paper).
        augment_episodes: noisy episodes recorded per neighbour.
        dagger_steps: Adam steps per DAgger round (on the aggregated pairs).
        lr_decay_steps: 0 (the paper: a constant learning rate) or the number of Adam steps over
            which the learning rate falls from `lr` to `lr * lr_final` along a half cosine; it
            stays there after. A function of the step alone, so a resume is exact.
        lr_final: the fraction of `lr` reached at `lr_decay_steps` (in (0, 1]).
        stream_above_mb: a dataset whose pairs (training and validation, float64) take more than
            this many MiB is not loaded: every batch is read from `dataset.h5` (`train.streams`),
            so training's memory stays bounded by a batch, not the dataset (docs/distill.md,
            "Memory"). 0 streams every dataset. Does not change the result: the same batches
            give the same parameters bit for bit (tested).
    """

    teachers: str = "all"
    model: str = DEFAULT_CONTROLLER
    episodes: int = 100
    max_decisions: int = 0
    train_fraction: float = 0.8
    collect_block: int = 32
    steps: int = 100_000
    batch_size: int = 128
    lr: float = 1e-3
    val_every: int = 100
    val_samples: int = 4096
    checkpoint_every: int = 5000
    keep_checkpoints: int = 2
    torch_threads: int = 1
    seed: int = 0
    backend: str = DEFAULT_BACKEND
    assess_runs: int = 10
    ratio_offset: float = -10.0
    recipe: str = DEFAULT_RECIPE
    dtype: str = "float64"
    device: str = DEFAULT_DEVICE
    loss: str = "all"
    sampling: str = "pooled"
    dagger_iters: int = 0
    dagger_episodes: int = 10
    dagger_steps: int = 20_000
    dagger_bodies: str = "teachers"
    dagger_pairs: int = 30
    augment: int = 0
    augment_episodes: int = 5
    lr_decay_steps: int = 0
    lr_final: float = 0.01
    stream_above_mb: int = 1024
    PRESETS_FROM: ClassVar[PresetSource] = PresetSource(
        "distill.toml", DistillConfigError, layer="recipe"
    )

    def __post_init__(self) -> None:
        if self.model not in MODELS and not _WIDE.match(self.model):
            raise DistillConfigError(
                f"unknown model {self.model!r}; choose one of {', '.join(MODELS)} or "
                "global_fc_w{WIDTH}_d{DEPTH} (e.g. global_fc_w256_d2)"
            )
        for name, choices in (
            ("dtype", DTYPES),
            ("device", DEVICES),
            ("loss", LOSSES),
            ("sampling", SAMPLINGS),
            ("dagger_bodies", DAGGER_BODIES),
        ):
            if getattr(self, name) not in choices:
                raise DistillConfigError(
                    f"{name} must be one of {', '.join(choices)}; got {getattr(self, name)!r}"
                )
        for name in ("dagger_iters", "stream_above_mb", "augment"):
            if getattr(self, name) < 0:
                raise DistillConfigError(f"{name} must be >= 0; got {getattr(self, name)}")
        for name in ("dagger_episodes", "dagger_steps", "dagger_pairs", "augment_episodes"):
            if getattr(self, name) < 1:
                raise DistillConfigError(f"{name} must be >= 1; got {getattr(self, name)}")
        if self.sampling == "per_teacher" and self.model == "modular_fc":
            raise DistillConfigError(
                "sampling = per_teacher is for global students (global_fc*, global_tx); the "
                "modular student samples voxel rows"
            )
        for name in (
            "episodes",
            "collect_block",
            "steps",
            "batch_size",
            "val_every",
            "checkpoint_every",
            "keep_checkpoints",
            "assess_runs",
        ):
            if getattr(self, name) < 1:
                raise DistillConfigError(f"{name} must be >= 1; got {getattr(self, name)}")
        if self.max_decisions < 0:
            raise DistillConfigError(
                f"max_decisions must be >= 0 (0: the task's); got {self.max_decisions}"
            )
        if self.torch_threads < 0:
            raise DistillConfigError(
                f"torch_threads must be >= 0 (0: torch's default); got {self.torch_threads}"
            )
        if self.val_samples < 0:
            raise DistillConfigError(f"val_samples must be >= 0 (0: all); got {self.val_samples}")
        if not 0.0 < self.train_fraction < 1.0:
            raise DistillConfigError(f"train_fraction must be in (0, 1); got {self.train_fraction}")
        from morphdistill import validation as V

        V.check_float(DistillConfigError, "lr", self.lr, lo=0.0, lo_open=True)
        V.check_int(DistillConfigError, "lr_decay_steps", self.lr_decay_steps, lo=0)
        V.check_float(DistillConfigError, "lr_final", self.lr_final, lo=0.0, lo_open=True, hi=1.0)
        V.check_float(DistillConfigError, "ratio_offset", self.ratio_offset)
        V.check_int(DistillConfigError, "seed", self.seed, lo=0, hi=V.SEED_MAX)
        if self.backend not in BACKENDS:
            raise DistillConfigError(
                f"unknown backend {self.backend!r}; known: {', '.join(BACKENDS)}"
            )
        V.check_limits(DistillConfigError, "distill", self)
        if self.collect_block * self.episodes > V.MAX_EPISODES_PER_CALL:
            raise DistillConfigError(
                f"collect_block x episodes must be <= {V.MAX_EPISODES_PER_CALL:,} episodes per "
                f"recording call; got {self.collect_block:,} x {self.episodes:,}; lower "
                "collect_block"
            )
        from morphdistill.distill.teachers import parse_spec

        parse_spec(self.teachers)


def recipes() -> dict[str, dict[str, Any]]:
    """The named recipes (tables `recipe.NAME` of `presets/distill.toml`): config values applied
    over the budget preset when an option or study names `recipe`. `paper` is empty (the paper's
    recipe is the dataclass default)."""
    return layer_tables(DistillConfig)


def recipe_values(recipe: str) -> dict[str, Any]:
    """The values of recipe `recipe` (plus `recipe = NAME`)."""
    return layer_values(DistillConfig, recipe)


__all__ = [
    "DistillConfig",
    "DistillConfigError",
    "config_from_dict",
    "config_to_dict",
    "load_config",
    "recipe_values",
    "recipes",
    "to_json",
]
