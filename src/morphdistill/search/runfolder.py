"""A search run folder's names, its error and its config reader: what every reader of run folders
(runner, archive views, plots, distill, studies) needs, without importing the runner."""

from __future__ import annotations

from pathlib import Path

from morphdistill.errors import MorphdistillError
from morphdistill.runs import CKPT_DIR, CONFIG_FILE, LOG_FILE, METRICS_FILE, read_run_doc
from morphdistill.search.config import (
    ConfigError,
    EvolveConfig,
    ExploreConfig,
    config_from_dict,
)

__all__ = ["CKPT_DIR", "CONFIG_FILE", "LOG_FILE", "METRICS_FILE", "RunError", "read_run_config"]


class RunError(MorphdistillError, ValueError):
    """A run folder that cannot be created or resumed; the message says what to do."""


def read_run_config(run: Path) -> tuple[str, ExploreConfig | EvolveConfig]:
    """(kind, config) of a run folder ("explore" or "evolve").

    Raises:
        RunError: not a run folder, or its config is unreadable.
    """
    doc, path = read_run_doc(
        run,
        ("explore", "evolve"),
        "an explore or evolve run",
        "morphdistill explore --out` or `morphdistill evolve --out",
        RunError,
    )
    kind = doc["kind"]
    try:
        cls = {"explore": ExploreConfig, "evolve": EvolveConfig}[kind]
        return kind, config_from_dict(cls, doc["config"], str(path))
    except (ConfigError, ValueError, KeyError, TypeError, AttributeError, OSError) as exc:
        raise RunError(f"cannot read {path}: {type(exc).__name__}: {exc}") from None
