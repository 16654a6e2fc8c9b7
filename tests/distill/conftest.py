"""Distillation fixtures: a tiny real map, made once per session by the CLI."""

from __future__ import annotations

from pathlib import Path

import pytest

MAP_ARGS = ["--preset", "smoke", "--generations", "2", "--max-decisions", "5", "--seed", "3"]


@pytest.fixture(scope="session")
def tiny_map(tmp_path_factory) -> Path:
    """A real 2-generation MAP-Elites run (evogym, 5 decisions per episode), made by the CLI."""
    from morphdistill.cli import main

    run = tmp_path_factory.mktemp("map") / "map"
    assert main(["explore", *MAP_ARGS, "--no-progress", "--out", str(run)]) == 0
    return run
