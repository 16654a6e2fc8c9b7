"""Crash-safe file writes and JSON-lines reading, shared by every stage's run folder."""

from __future__ import annotations

import errno
import json
import logging
import os
from collections.abc import Callable, Sequence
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


def package_versions(*packages: str) -> dict[str, str]:
    """Python's version and each package's (`not installed` where absent), for a run's record."""
    import sys
    from importlib import metadata

    out = {"python": sys.version.split()[0]}
    for pkg in packages:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def read_run_doc(
    run: str | Path,
    kind: str | tuple[str, ...],
    what: str,
    command: str,
    error: type[Exception],
) -> tuple[dict[str, Any], Path]:
    """(config.json document, its path) of a run folder of `kind` (or one of several kinds);
    `error` says why not.

    Args:
        what: the run named in the message, e.g. "a distillation run".
        command: the command that makes one, e.g. "morphdistill distill --out".
    """
    kinds = (kind,) if isinstance(kind, str) else kind
    run = Path(run)
    path = run / "config.json"
    if not run.is_dir():
        raise error(f"run folder {run} does not exist")
    if not path.is_file():
        raise error(f"{run} is not a run folder (no config.json)")
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:  # unreadable, not UTF-8, not JSON
        raise error(
            f"cannot read {path}: {type(exc).__name__}: {exc}; the run's record is damaged: "
            f"restore the file, or start a new run (`{command}`)"
        ) from None
    if not isinstance(doc, dict):
        raise error(
            f"cannot read {path}: expected a JSON object; got {type(doc).__name__}; restore the "
            f"file, or start a new run (`{command}`)"
        )
    if doc.get("kind") is None:
        raise error(f"{path} names no run kind; {run} is not a morphdistill run folder")
    if doc["kind"] not in kinds:
        raise error(f"{run} is a {doc['kind']!r} run, not {what} (`{command}`)")
    return doc, path


def load_newest_checkpoint(
    found: Sequence[Path],
    read: Callable[[Path], Any],
    *,
    error: type[Exception],
    log: logging.Logger,
    accept: Callable[[Any], None] | None = None,
    quarantine: bool = True,
) -> tuple[Any, Path] | None:
    """The newest checkpoint that reads and fits, as (what `read` returned, its path); None if
    `found` is empty. The one fallback of every run kind (search, distill, TD3).

    Args:
        found: checkpoint files or folders, oldest first.
        read: reads one; raises `error` (its message names the file) when it cannot.
        error: the run kind's error; raised when there are checkpoints but none is good.
        log: where each bad checkpoint is named.
        accept: may raise (any exception) to reject a checkpoint that reads but does not fit the
            run (shapes, counts, NaN or infinite values); it is then treated like a corrupt one.
        quarantine: rename each bad one `*.corrupt` (a resume: kept for inspection, never
            overwritten by the resumed run); read-only views pass False.
    """
    errors = []
    for path in reversed(found):
        try:
            value = read(path)
            if accept is not None:
                try:
                    accept(value)
                except Exception as exc:
                    raise error(
                        f"checkpoint {path} does not fit this run ({type(exc).__name__}: "
                        f"{' '.join(str(exc).split())[:200]})"
                    ) from None
        except error as exc:
            said = " ".join(str(exc).split())  # one line, whatever the reader's exception said
            log.error("%s; falling back to the previous checkpoint", said)
            errors.append(said)
            if quarantine:
                bad = path.with_name(path.name + ".corrupt")
                n = 1
                while bad.exists():  # an earlier quarantined one keeps its name
                    n += 1
                    bad = path.with_name(f"{path.name}.corrupt-{n}")
                os.replace(path, bad)
                log.error("kept the unreadable file as %s", bad)
            continue
        return value, path
    if errors:
        raise error("no readable checkpoint: " + "; ".join(errors))
    return None
