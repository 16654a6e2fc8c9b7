"""A search run folder's names, its error and its config reader: what every reader of run folders
(runner, archive views, plots, distill, studies) needs, without importing the runner."""

from __future__ import annotations

import json
from pathlib import Path

from morphdistill.search.config import (
    ConfigError,
    EvolveConfig,
    ExploreConfig,
    config_from_dict,
)

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.jsonl"
LOG_FILE = "log.txt"
CKPT_DIR = "checkpoints"


class RunError(ValueError):
    """A run folder that cannot be created or resumed; the message says what to do."""


def read_run_config(run: Path) -> tuple[str, ExploreConfig | EvolveConfig]:
    """(kind, config) of a run folder ("explore" or "evolve").

    Raises:
        RunError: not a run folder, or its config is unreadable.
    """
    run = Path(run)
    path = run / CONFIG_FILE
    if not run.is_dir():
        raise RunError(f"run folder {run} does not exist")
    if not path.is_file():
        raise RunError(f"{run} is not a run folder (no {CONFIG_FILE})")
    try:
        doc = json.loads(path.read_text())
        kind = doc["kind"]
        cls = {"explore": ExploreConfig, "evolve": EvolveConfig}[kind]
        return kind, config_from_dict(cls, doc["config"], str(path))
    except (json.JSONDecodeError, KeyError, TypeError, ConfigError) as exc:
        raise RunError(f"cannot read {path}: {exc}") from None
