"""Progress bars for long commands: shown when stderr is a terminal, off with `--no-progress`.

Stage code asks for a bar with `progress_bar(...)`; the CLI decides whether bars show with the
`progress(enabled)` context (None: only on a terminal). Imports tqdm only when a bar is shown.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

_ENABLED: ContextVar[bool | None] = ContextVar("morphdistill_progress", default=None)


@contextmanager
def progress(enabled: bool | None) -> Iterator[None]:
    """Within the block, bars show if `enabled` (None: when stderr is a terminal)."""
    token = _ENABLED.set(enabled)
    try:
        yield
    finally:
        _ENABLED.reset(token)


class _NoBar:
    """Stands in for a tqdm bar that is not shown."""

    def __init__(self, initial: int = 0) -> None:
        self.n = initial

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_postfix(self, *args: Any, **kwargs: Any) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(total: int, initial: int = 0, desc: str = "", unit: str = "step") -> Any:
    """A tqdm bar (or a silent stand-in with the same `update`/`set_postfix`/`close`/`n`)."""
    show = _ENABLED.get()
    if show is None:
        show = sys.stderr.isatty()
    if not show:
        return _NoBar(initial)
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=desc, unit=unit, dynamic_ncols=True)
