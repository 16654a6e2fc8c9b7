"""Atomic, pickle-free checkpoints of searcher state: `.npz` arrays + one JSON metadata member.

Files are `RUN/checkpoints/ckpt-GGGGGGGG.npz` (G = completed generations). Each is written to a
temporary file in the same folder, flushed to disk, then renamed over its final name, so a crash
leaves either the old set or the new one, never half a file. Only the newest `keep` are kept.
Loading tries the newest first; an unreadable one is reported by name, renamed `*.corrupt`
(kept for inspection, never overwritten) and the previous one is tried.
"""

from __future__ import annotations

import json
import logging
import os
import re
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill.fileio import atomic_write_bytes

FORMAT = "morphdistill.search.checkpoint/1"
_NAME = re.compile(r"^ckpt-(\d{8})\.npz$")
_META = "__meta__"

log = logging.getLogger("morphdistill.search")


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read; the message names the file."""


def _split(state: dict[str, Any]) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Top-level ndarrays go to the npz, the rest (JSON-able) to the metadata."""
    meta, arrays = {}, {}
    for k, v in state.items():
        if isinstance(v, np.ndarray):
            arrays[k] = v
        else:
            meta[k] = v
    return meta, arrays


def checkpoint_path(folder: Path, generation: int) -> Path:
    """`folder/ckpt-GGGGGGGG.npz`."""
    return Path(folder) / f"ckpt-{generation:08d}.npz"


def list_checkpoints(folder: Path) -> list[tuple[int, Path]]:
    """(generation, path) of the checkpoints in `folder`, oldest first."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    out = []
    for p in folder.iterdir():
        m = _NAME.match(p.name)
        if m:
            out.append((int(m.group(1)), p))
    return sorted(out)


def save_checkpoint(
    folder: Path, state: dict[str, Any], meta: dict[str, Any] | None = None, keep: int = 3
) -> Path:
    """Write `state` (its `generation` names the file) atomically; prune to the newest `keep`.

    Args:
        folder: the checkpoint folder (created if missing).
        state: a searcher `state_dict()`: top-level ndarrays plus JSON-able values.
        meta: run bookkeeping stored alongside (wall time, env steps, ...).
        keep: checkpoints to keep.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    st_meta, arrays = _split(state)
    if _META in arrays:
        raise ValueError(f"state key {_META!r} is reserved")
    header = {"format": FORMAT, "state": st_meta, "run": meta or {}, "arrays": sorted(arrays)}
    blob = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    path = checkpoint_path(folder, int(state["generation"]))
    atomic_write_bytes(path, lambda f: np.savez(f, **{_META: blob}, **arrays))
    for _, old in list_checkpoints(folder)[:-keep]:
        old.unlink(missing_ok=True)
    return path


def read_checkpoint(path: Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(state, run meta) of one checkpoint file.

    Raises:
        CheckpointError: unreadable, truncated, corrupt (zip CRC) or not a checkpoint.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            members = {k: z[k] for k in z.files}  # reads every member: CRC checked
        header = json.loads(bytes(members.pop(_META)).decode())
    except FileNotFoundError:
        raise CheckpointError(f"checkpoint {path} does not exist") from None
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise CheckpointError(f"checkpoint {path} is truncated or corrupt ({exc})") from None
    if header.get("format") != FORMAT:
        raise CheckpointError(
            f"checkpoint {path} has format {header.get('format')!r}; expected {FORMAT}"
        )
    missing = sorted(set(header["arrays"]) - set(members))
    if missing:
        raise CheckpointError(f"checkpoint {path} lacks arrays {missing}")
    state = {**header["state"], **members}
    m = _NAME.match(path.name)
    if m and int(m.group(1)) != int(state.get("generation", -1)):
        raise CheckpointError(
            f"checkpoint {path} holds generation {state.get('generation')}, not {int(m.group(1))}"
        )
    return state, header["run"]


def load_latest(
    folder: Path, quarantine: bool = True
) -> tuple[dict[str, Any], dict[str, Any], Path] | None:
    """The newest readable checkpoint in `folder` as (state, run meta, path), or None if none.

    Unreadable ones are logged with their file name and, with `quarantine` (resume), renamed
    `*.corrupt` so that the resumed run never overwrites them. Read-only views pass False.

    Raises:
        CheckpointError: there are checkpoints but none is readable.
    """
    found = list_checkpoints(folder)
    errors = []
    for _, path in reversed(found):
        try:
            state, meta = read_checkpoint(path)
        except CheckpointError as exc:
            log.error("%s; falling back to the previous checkpoint", exc)
            errors.append(str(exc))
            if quarantine:
                bad = path.with_name(path.name + ".corrupt")
                os.replace(path, bad)
                log.error("kept the unreadable file as %s", bad)
            continue
        return state, meta, path
    if errors:
        raise CheckpointError("no readable checkpoint: " + "; ".join(errors))
    return None
