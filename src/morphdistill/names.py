"""The one registry of names: tasks, physics backends, executors, controller kinds, presets and
distillation recipes. The CLI, the configs and the validation read them from here.

Imports nothing, so `validation` and the config modules (`rl.config` on purpose) stay free of
numpy. tests/test_names.py checks that the packages behind each name agree: every task resolves
in `sim.tasks`, every controller kind builds in `controllers.models`, every recipe is a table of
`presets/distill.toml`.
"""

from __future__ import annotations

__all__ = [
    "BACKENDS",
    "CONTROLLER_KINDS",
    "DEFAULT_BACKEND",
    "DEFAULT_CONTROLLER",
    "DEFAULT_RECIPE",
    "DEFAULT_TASK",
    "EXECUTORS",
    "RECIPES",
    "RUN_PRESETS",
    "STUDY_PRESETS",
    "TASKS",
    "WIDE_KIND",
    "is_controller_kind",
]

# Tasks by their short names (`sim.tasks` holds the versioned specs and the aliases).
TASKS = ("walker", "bridgewalker")
DEFAULT_TASK = "walker"

# Physics backends. The engine is the batched port, proven equal to evogym by the parity suite
# (tests/sim/engine, docs/engine.md); evogym stays the reference, one `--backend evogym` away.
BACKENDS = ("evogym", "engine")
DEFAULT_BACKEND = "engine"

# Where a batch of evaluations runs (`evaluation.executors`).
EXECUTORS = ("serial", "process", "dask")

# Controller models, in the paper's order (Global FC, Global Tx, Modular FC). Wider or deeper Global
# FC variants (`global_fc_w512_d2`) are built from a pattern, not listed.
CONTROLLER_KINDS = ("global_fc", "global_tx", "modular_fc")
DEFAULT_CONTROLLER = "global_fc"
# a wider / deeper Global FC (`controllers.models.GlobalMLP`): width 1-9999, depth 1-8
WIDE_KIND = r"^global_fc_w([1-9]\d{0,3})_d([1-8])$"


def is_controller_kind(kind: object) -> bool:
    """A kind a controller file may hold: one of CONTROLLER_KINDS or a WIDE_KIND name."""
    import re

    return isinstance(kind, str) and (kind in CONTROLLER_KINDS or bool(re.match(WIDE_KIND, kind)))


# Where students and TD3 train (`--device`): auto is cuda when torch sees a GPU, else cpu.
DEVICES = ("cpu", "cuda", "auto")
DEFAULT_DEVICE = "cpu"

# Budgets of the run commands (explore, evolve, distill, train-td3) and of the studies.
RUN_PRESETS = ("smoke", "demo", "paper")
STUDY_PRESETS = ("smoke", "demo", "laptop", "paper")

# Named distillation recipes: the tables `recipe.NAME` of presets/distill.toml, in file order.
RECIPES = ("paper", "wide", "wider", "dagger", "augment", "dagger_between")
DEFAULT_RECIPE = "paper"
