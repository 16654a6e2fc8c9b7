"""One registry of names (morphdistill.names): light to import, and every name is real."""

from __future__ import annotations

import subprocess
import sys

import pytest

from morphdistill import names


def test_the_registry_imports_nothing_heavy():
    # validation reads it at import time, and the config modules (rl.config on purpose) stay free
    # of numpy through it
    code = (
        "import sys; import morphdistill.names, morphdistill.validation; "
        "heavy = [m for m in ('numpy', 'torch', 'scipy', 'numba') if m in sys.modules]; "
        "print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_every_task_resolves_to_its_spec():
    from morphdistill.sim import get_task

    assert [get_task(t).name for t in names.TASKS] == list(names.TASKS)
    assert names.DEFAULT_TASK in names.TASKS


def test_every_controller_kind_builds():
    from morphdistill.controllers import KINDS, n_params
    from morphdistill.controllers.models import MODELS

    assert set(MODELS) == set(names.CONTROLLER_KINDS) and KINDS == names.CONTROLLER_KINDS
    assert all(n_params(k) > 0 for k in names.CONTROLLER_KINDS)
    assert names.DEFAULT_CONTROLLER in names.CONTROLLER_KINDS


def test_backends_executors_and_recipes_are_the_packages_own():
    from morphdistill import validation as V
    from morphdistill.distill.config import recipes
    from morphdistill.evaluation.executors import EXECUTORS
    from morphdistill.sim import BACKENDS, DEFAULT_BACKEND

    assert BACKENDS is names.BACKENDS and DEFAULT_BACKEND == names.DEFAULT_BACKEND
    assert EXECUTORS is names.EXECUTORS and V.EXECUTORS is names.EXECUTORS
    assert tuple(recipes()) == names.RECIPES and names.DEFAULT_RECIPE in names.RECIPES


def test_configs_and_the_cli_read_the_registry():
    from morphdistill import configs
    from morphdistill.cli import build_parser
    from morphdistill.distill.config import DistillConfig
    from morphdistill.experiments.framework import PRESETS as STUDY_PRESETS
    from morphdistill.rl.config import TD3Config
    from morphdistill.search.config import EvolveConfig, ExploreConfig

    for cls in (ExploreConfig, EvolveConfig, DistillConfig, TD3Config):
        tables = set(configs.preset_file(cls)) - {cls.PRESETS_FROM.layer}
        assert tables == set(names.RUN_PRESETS), cls.__name__
        with pytest.raises(cls.PRESETS_FROM.error, match="unknown preset"):
            configs.load_config(cls, "huge")
    assert STUDY_PRESETS is names.STUDY_PRESETS
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices
    for command in ("explore", "evolve", "distill", "train-td3"):
        preset = next(a for a in sub[command]._actions if a.dest == "preset")
        assert tuple(preset.choices) == names.RUN_PRESETS, command
    for command in ("study", "reproduce"):
        preset = next(a for a in sub[command]._actions if a.dest == "preset")
        assert tuple(preset.choices) == names.STUDY_PRESETS, command
