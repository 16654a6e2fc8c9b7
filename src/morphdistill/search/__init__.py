"""Search: MAP-Elites (pyribs GridArchive + the authors' emitter) and AFPO, both ask/tell.

The searchers never call the simulator; `runner.run_search` drives either one with
`morphdistill.evaluation.evaluate`, run folders, checkpoints and resume. Names below load lazily so
that `import morphdistill.search.cli` stays light.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "MapElites": "map_elites",
    "MapElitesParams": "map_elites",
    "Genomes": "map_elites",
    "emit_children": "map_elites",
    "map_stats": "map_elites",
    "QD_OFFSET": "map_elites",
    "Afpo": "afpo",
    "AfpoParams": "afpo",
    "dominators": "afpo",
    "select_survivors": "afpo",
    "ExploreConfig": "config",
    "EvolveConfig": "config",
    "load_config": "config",
    "run_search": "runner",
    "RunError": "runner",
    "CheckpointError": "checkpoint",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"morphdistill.search.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'morphdistill.search' has no attribute {name!r}")
