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
import re
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill import runs
from morphdistill.errors import MorphdistillError
from morphdistill.fileio import atomic_write_bytes
from morphdistill.runs import load_newest_checkpoint

FORMAT = "morphdistill.search.checkpoint/1"
_NAME = re.compile(r"^ckpt-(\d{8})\.npz$")
_META = "__meta__"

log = logging.getLogger("morphdistill.search")


class CheckpointError(MorphdistillError, RuntimeError):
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
    return runs.list_checkpoints(folder, _NAME)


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
    runs.prune_checkpoints(list_checkpoints(folder), keep)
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
    folder: Path,
    quarantine: bool = True,
    accept: Callable[[dict[str, Any]], None] | None = None,
) -> tuple[dict[str, Any], dict[str, Any], Path] | None:
    """The newest readable checkpoint in `folder` as (state, run meta, path), or None if none.

    Unreadable ones are logged with their file name and, with `quarantine` (resume), renamed
    `*.corrupt` so that the resumed run never overwrites them. Read-only views pass False.
    `accept(state)` may raise (any exception) to reject a checkpoint that reads but does not fit
    the run (wrong shapes, kinds, counts); it is then treated exactly like a corrupt one.

    Raises:
        CheckpointError: there are checkpoints but none is readable.
    """
    found = load_newest_checkpoint(
        [path for _, path in list_checkpoints(folder)],
        read_checkpoint,
        error=CheckpointError,
        log=log,
        accept=None if accept is None else (lambda state_meta: accept(state_meta[0])),
        quarantine=quarantine,
    )
    if found is None:
        return None
    (state, meta), path = found
    return state, meta, path


def check_search_state(state: dict[str, Any], kind: str, n_par: int, n_bodies: int = 1) -> None:
    """Raise ValueError unless a searcher state's arrays fit the run (explore or evolve).

    Checks the shapes and counts `load_state_dict` would otherwise take on trust: one row per
    elite or individual, `n_par` weights per controller, `n_bodies` fixed bodies (evolve), 5x5
    bodies, finite parameters.
    """
    gen = state.get("generation")
    if isinstance(gen, bool) or not isinstance(gen, int) or gen < 0:
        raise ValueError(f"generation must be an integer >= 0; got {gen!r}")

    def arr(name: str, ndim: int) -> np.ndarray:
        if name not in state:
            raise ValueError(f"missing array {name!r}")
        a = np.asarray(state[name])
        if a.ndim != ndim:
            raise ValueError(f"{name} has shape {a.shape}; expected {ndim} dimension(s)")
        if a.dtype.kind not in "fiub":
            raise ValueError(f"{name} has dtype {a.dtype}; expected numbers")
        return a

    if kind == "explore":
        if state.get("kind") != "map_elites":
            raise ValueError(f"not a MAP-Elites state (kind={state.get('kind')!r})")
        dim = state.get("solution_dim")
        if dim not in (-1, n_par):
            raise ValueError(f"solution_dim is {dim!r}; the controller has {n_par} weights")
        index = arr("index", 1)
        n = len(index)
        shapes = {
            "fitness": (n,),
            "params": (n, n_par),
        }
        bodies = np.asarray(state.get("bodies"))
        if bodies.shape not in ((n, 5, 5), (n, 25)):
            raise ValueError(f"bodies has shape {bodies.shape}; expected ({n}, 5, 5)")
        if n and (index.min() < 0 or len(np.unique(index)) != n):
            raise ValueError("index holds negative or repeated cells")
        if n and dim == -1:
            raise ValueError("state has elites but no solution_dim")
    else:
        if state.get("kind") != "afpo":
            raise ValueError(f"not an AFPO state (kind={state.get('kind')!r})")
        if not state.get("has_pop"):
            return
        params = arr("params", 2)
        n = len(params)
        k = n_bodies
        shapes = {
            "params": (n, n_par),
            "fitness": (n,),
            "age": (n,),
            "ids": (n,),
            "parent": (n,),
            "detail": (n, k),
        }
        if n < 1:
            raise ValueError("the population is empty")
        if state.get("has_bodies"):
            bodies = np.asarray(state.get("bodies"))
            if bodies.shape != (n, 5, 5):
                raise ValueError(f"bodies has shape {bodies.shape}; expected ({n}, 5, 5)")
    for name, shape in shapes.items():
        a = arr(name, len(shape))
        if a.shape != shape:
            raise ValueError(f"{name} has shape {a.shape}; expected {shape}")
    if not np.isfinite(np.asarray(state["params"], dtype=np.float64)).all():
        raise ValueError("params hold NaN or infinite values")
    if kind == "explore" and len(index) and index.max() >= 625:
        raise ValueError(f"index holds cell {int(index.max())}; the map has cells 0-624")
    fitness = np.asarray(state["fitness"], dtype=np.float64)
    if np.isinf(fitness).any():
        raise ValueError("fitness holds infinite values")
    if kind == "explore" or state.get("has_bodies"):
        from morphdistill.bodies import InvalidBodyError, validate

        for i, body in enumerate(np.asarray(state["bodies"]).reshape(-1, 5, 5)):
            try:
                validate(body, min_actuators=1 if kind == "explore" else 0)
            except InvalidBodyError as exc:
                raise ValueError(f"body {i} is not a valid body ({exc})") from None
