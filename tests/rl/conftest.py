"""TD3 fixtures: one tiny real joint run on two bodies, made once per session through the CLI."""

from __future__ import annotations

from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3", reason="TD3 needs the rl extra: pip install -e '.[rl]'")

# Two bodies, 200 transitions (100 vectorised steps), learning from transition 60 on, evaluations
# at 0, 100 and 200 of 2 episodes of 5 decisions: seconds, but every part of the loop runs.
RUN_ARGS = [
    "--task",
    "walker",
    "--body",
    "biped",
    "--body",
    "worm",
    "--preset",
    "smoke",
    "--max-decisions",
    "5",
    "--eval-every",
    "100",
    "--learning-starts",
    "60",
    "--seed",
    "4",
    "--no-progress",
]


def run_args(steps: int, folder: Path) -> list[str]:
    """`train-td3` options of the tiny run (2 evaluation episodes, from a TOML file in folder)."""
    path = folder / "tiny.toml"
    # budget "total": these runs' counts are over both bodies (a per-body test is beside them)
    path.write_text('[td3]\neval_episodes = 2\nbudget = "total"\n')
    return [*RUN_ARGS, "--steps", str(steps), "--config", str(path)]


@pytest.fixture(scope="session")
def td3_args():
    """`run_args` for the tests."""
    return run_args


@pytest.fixture(scope="session")
def joint_run(tmp_path_factory) -> Path:
    """A real 200-step TD3 run on biped + worm (engine backend), made by `train-td3`."""
    from morphdistill.cli import main

    folder = tmp_path_factory.mktemp("td3")
    run = folder / "joint"
    assert main(["train-td3", *run_args(200, folder), "--out", str(run)]) == 0
    return run
