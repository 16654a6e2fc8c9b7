"""Crash-safe file writes and JSON-lines reading, shared by every stage (the run folder's own
bookkeeping is `runs`)."""

from __future__ import annotations

import errno
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any


def atomic_write_bytes(path: str | Path, write: Callable[[Any], None]) -> Path:
    """Call `write(fileobj)` on a temp file next to `path`, fsync, then rename it to `path`.

    A crash or a failed write (disk full, read-only folder) leaves either the old file or the new
    one, never half a file, and no temp file; the OSError goes to the caller (`cli.main` prints
    it as one line).
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder, not a file", str(path))
    if path.exists() and not path.is_file():  # a device or FIFO: never replace it with a file
        raise OSError(errno.EINVAL, "not a regular file; refusing to replace it", str(path))
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:  # name the file the user asked for, not our temp file
        if exc.filename is not None and str(exc.filename) != str(tmp):
            raise
        raise OSError(exc.errno, f"cannot write: {exc.strerror or exc}", str(path)) from None
    finally:
        if tmp.exists():
            tmp.unlink()
    try:  # make the rename itself durable
        fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:  # pragma: no cover - not all filesystems allow it
        pass
    return path


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Atomically replace a text file."""
    return atomic_write_bytes(path, lambda f: f.write(text.encode()))


def save_figure(fig: Any, path: str | Path) -> Path:
    """Write a matplotlib figure atomically; the format follows the file's suffix."""
    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    return atomic_write_bytes(path, lambda f: fig.savefig(f, format=fmt))


def read_jsonl(path: str | Path) -> list[dict]:
    """The parsed lines of a JSON-lines file; a torn (unparsable) line is skipped."""
    path = Path(path)
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out
