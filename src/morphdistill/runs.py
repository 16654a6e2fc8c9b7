"""The run folder: the one place that creates, locks, reads and writes one.

Every run kind (explore and evolve in `search`, distill, TD3 in `rl`, the studies in
`experiments`) keeps its bookkeeping here::

    RUN/config.json       kind, resolved config, package versions (`write_config`, `read_run_doc`)
    RUN/.lock             held while a process writes into the folder (`run_lock`,
                          `new_run_lock`)
    RUN/log.txt           the run's log, appended across resumes (`run_log`)
    RUN/metrics.jsonl     one JSON object per line (`append_metrics`, `truncate_metrics`)
    RUN/checkpoints/      files or folders named by their step (`list_checkpoints`,
                          `prune_checkpoints`, `load_newest_checkpoint`)

What each kind stores in them (the checkpoint formats, the metrics rows) stays with the kind. The
crash-safe writers themselves are `fileio`'s. Only the standard library, `errors` and `fileio` are
imported here, so any floor of the package may use it.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from morphdistill.errors import UsageError
from morphdistill.fileio import atomic_write_text

CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.jsonl"
LOG_FILE = "log.txt"
CKPT_DIR = "checkpoints"
LOCK_FILE = ".lock"
STAGES_FILE = "stages.jsonl"  # a study or reproduce run: one line per finished stage
STUDY_FILE = "study.json"  # a study's figures, verdicts and numbers (written last)
UNSEEN_FILE = "unseen.json"  # an `unseen` run's summary
SHOWCASE_FILE = "showcase.json"  # a `showcase` run: a shipped controller on a few bodies
LOG_FORMAT = "%(asctime)s %(levelname)s %(message)s"

# The packages whose versions each run kind records in its config.json (the numbers depend on them).
PACKAGES = {
    "search": ("morphdistill", "numpy", "ribs", "torch", "evogym"),
    "distill": ("morphdistill", "numpy", "torch", "h5py", "scipy", "evogym"),
    "td3": ("morphdistill", "numpy", "torch", "stable-baselines3", "gymnasium", "evogym"),
    "study": ("morphdistill", "numpy", "scipy", "ribs", "torch", "h5py", "matplotlib", "evogym"),
}


# ---- config and versions -------------------------------------------------------------------------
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


def versions(kind: str) -> dict[str, str]:
    """Python, the versions of the packages of `PACKAGES[kind]` and of the engine's compiler
    (numba, llvmlite), and the CPU (`machine`)."""
    return {**package_versions(*PACKAGES[kind], "numba", "llvmlite"), "cpu": machine()}


def machine() -> str:
    """The CPU model and the SIMD level numpy dispatches to, e.g. "AMD EPYC; numpy X86_V3".

    Runs are bit-for-bit deterministic on one kind of CPU; on another, numpy's vectorised
    exp/tanh/sin (picked at run time by the CPU's SIMD level) can differ in the last bit and
    evolution amplifies that (docs/design.md, "Determinism"), so a run records where it ran."""
    import platform

    import numpy as np

    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        found = list(np.__config__.CONFIG["SIMD Extensions"]["found"])
    except (AttributeError, KeyError, TypeError):
        found = ["unknown"]
    levels = [f for f in found if f.startswith("X86_V")]  # x86: the highest level says it all
    simd = max(levels) if levels else ",".join(found) or "baseline"
    return f"{model}; numpy {simd}"


def other_machine(doc: dict[str, Any]) -> str | None:
    """A one-line warning when the run document `doc` was made on another kind of CPU than this
    one (its results then need not continue bit for bit); None when the same or unrecorded."""
    was = (doc.get("versions") or {}).get("cpu")
    now = machine()
    if was is None or was == now:
        return None
    return (
        f"this run was made on '{was}' and continues on '{now}': on another kind of CPU the "
        "last bits of vectorised math can differ, so it need not end where an uninterrupted run "
        'would have (docs/design.md, "Determinism")'
    )


def warn_if_other_machine(run: str | Path, logger: logging.Logger | None = None) -> str | None:
    """On resuming `run`: say on stderr (and in `logger`) when it was made on another kind of
    CPU (`other_machine`); returns the warning or None."""
    import sys

    try:
        doc = json.loads((Path(run) / CONFIG_FILE).read_text())
    except (OSError, ValueError):
        return None
    text = other_machine(doc) if isinstance(doc, dict) else None
    if text is not None:
        print(f"{run}: warning: {text}", file=sys.stderr)
        if logger is not None:
            logger.warning(text)
    return text


def write_config(run: str | Path, doc: dict[str, Any], indent: int = 2) -> Path:
    """Write `RUN/config.json` atomically (sorted keys, a final newline)."""
    return write_json(Path(run) / CONFIG_FILE, doc, indent)


def write_json(path: str | Path, doc: dict[str, Any], indent: int = 2) -> Path:
    """Write a JSON document of a run folder atomically (sorted keys, a final newline)."""
    return atomic_write_text(path, json.dumps(doc, indent=indent, sort_keys=True) + "\n")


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
    path = run / CONFIG_FILE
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


# ---- the lock ------------------------------------------------------------------------------------
class RunLockedError(UsageError):
    """Another process holds the run folder's lock."""


@contextmanager
def run_lock(folder: str | Path) -> Iterator[Path]:
    """Hold an exclusive OS lock (`fcntl.flock`) on `folder/.lock` for the block.

    The file holds the holder's pid. The kernel releases the lock when the process ends, however
    it ends (SIGKILL included), so a stale `.lock` file never blocks anyone. Locks are per open
    file: a second `run_lock` on the same folder fails even within one process.

    Raises:
        RunLockedError: another writer holds the lock; the message names its pid.
    """
    import fcntl

    folder = Path(folder)
    path = folder / LOCK_FILE
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
        finally:
            os.close(fd)
        raise RunLockedError(
            f"{folder} is in use by process {holder} (lock {path}); wait for it to finish or "
            "stop it, then try again"
        ) from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield path
    finally:
        try:
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)


@contextmanager
def new_run_lock(folder: str | Path) -> Iterator[Path]:
    """Create `folder` and hold its lock while a new run writes into it; if the block ends before
    the run wrote its config.json, remove what this made (a rejected request leaves nothing)."""
    path = Path(folder)
    created = not path.exists()
    path.mkdir(parents=True, exist_ok=True)
    try:
        with run_lock(path) as lock:
            yield lock
    finally:
        if path.is_dir() and not (path / CONFIG_FILE).exists():
            if created and {p.name for p in path.iterdir()} <= {LOCK_FILE}:
                shutil.rmtree(path, ignore_errors=True)
            elif not created:
                (path / LOCK_FILE).unlink(missing_ok=True)


# ---- the log -------------------------------------------------------------------------------------
@contextmanager
def run_log(run: str | Path, logger: logging.Logger | str) -> Iterator[logging.Handler]:
    """Append `logger`'s records (INFO and up) to `RUN/log.txt` for the block."""
    logger = logging.getLogger(logger) if isinstance(logger, str) else logger
    handler = logging.FileHandler(Path(run) / LOG_FILE)
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        yield handler
    finally:
        logger.removeHandler(handler)
        handler.close()


# ---- metrics -------------------------------------------------------------------------------------
def append_metrics(path: str | Path, rows: Sequence[dict[str, Any]], fsync: bool = False) -> None:
    """Append one JSON line per row to a metrics file (flushed; with `fsync`, on disk)."""
    with open(path, "a") as f:
        for row in rows:
            f.write(json.dumps(row) + "\n")
        f.flush()
        if fsync:
            os.fsync(f.fileno())


def truncate_metrics(path: str | Path, key: str, upto: float) -> int:
    """Keep the metrics lines whose `key` is at most `upto` (a resume recomputes the rest); a
    torn or malformed line, or one without `key`, goes too. Returns how many lines went.

    The file is rewritten (atomically) only when a line goes or its last line lacks a newline.
    """
    path = Path(path)
    if not path.exists():
        return 0
    text = path.read_text()
    kept, dropped = [], 0
    for line in text.splitlines():
        try:
            keep = json.loads(line)[key] <= upto
        except (json.JSONDecodeError, KeyError, TypeError, IndexError):
            keep = False
        if keep:
            kept.append(line)
        else:
            dropped += 1
    if dropped or (text and not text.endswith("\n")):
        atomic_write_text(path, "".join(k + "\n" for k in kept))
    return dropped


# ---- checkpoints ---------------------------------------------------------------------------------
def list_checkpoints(
    folder: str | Path,
    pattern: str | re.Pattern[str],
    complete: Callable[[Path], bool] | None = None,
) -> list[tuple[int, Path]]:
    """(step, path) of the checkpoints in `folder`, oldest first.

    Args:
        pattern: a checkpoint's name; its first group is the step (e.g. `ckpt-(\\d{8})\\.npz`).
        complete: a checkpoint folder whose files are all there; others are left out.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    name = re.compile(pattern) if isinstance(pattern, str) else pattern
    out = []
    for p in folder.iterdir():
        m = name.match(p.name)
        if m and (complete is None or complete(p)):
            out.append((int(m.group(1)), p))
    return sorted(out)


def prune_checkpoints(found: Sequence[tuple[int, Path]], keep: int) -> None:
    """Remove all but the newest `keep` of `found` (oldest first): files and folders alike."""
    for _, old in list(found)[: max(len(found) - keep, 0)]:
        if old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
        else:
            old.unlink(missing_ok=True)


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
