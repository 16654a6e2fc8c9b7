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
        kind = doc["kind"] if isinstance(doc, dict) else None
        if kind is None:
            raise RunError(f"{path} names no run kind; {run} is not a morphdistill run folder")
        if kind not in ("explore", "evolve"):
            raise RunError(
                f"{run} is a {kind!r} run, not an explore or evolve run (the search commands "
                "read those)"
            )
        cls = {"explore": ExploreConfig, "evolve": EvolveConfig}[kind]
        return kind, config_from_dict(cls, doc["config"], str(path))
    except RunError:
        raise
    except (ConfigError, ValueError, KeyError, TypeError, AttributeError, OSError) as exc:
        raise RunError(f"cannot read {path}: {type(exc).__name__}: {exc}") from None
