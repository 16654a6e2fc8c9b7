"""Controller files: one `.npz` holding the kind, the flat parameters and JSON metadata."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from morphdistill.controllers.params import n_params
from morphdistill.fileio import atomic_write_bytes


class ControllerFileError(ValueError):
    """A controller file that is missing, unreadable or inconsistent."""


def save_controller(
    path: str | Path, kind: str, params: np.ndarray, meta: dict | None = None
) -> Path:
    """Write atomically (temp file + rename) and return the path."""
    path = Path(path)
    params = np.asarray(params, dtype=np.float64)
    if params.shape != (n_params(kind),):
        raise ValueError(
            f"{kind} parameters must have shape ({n_params(kind)},); got {params.shape}"
        )
    meta_text = np.array(json.dumps(meta or {}))
    return atomic_write_bytes(
        path, lambda fh: np.savez(fh, kind=np.array(kind), params=params, meta=meta_text)
    )


def load_controller(path: str | Path) -> tuple[str, np.ndarray, dict]:
    """Read (kind, params, meta); raises ControllerFileError naming the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise ControllerFileError(f"controller file not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            kind = str(data["kind"])
            params = np.asarray(data["params"], dtype=np.float64)
            meta = json.loads(str(data["meta"])) if "meta" in data else {}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError) as exc:
        raise ControllerFileError(f"cannot read controller file {path}: {exc}") from None
    from morphdistill.controllers.params import UnknownControllerError

    try:
        expected = n_params(kind)
    except UnknownControllerError as exc:
        raise ControllerFileError(f"{path}: {exc}") from None
    if params.shape != (expected,):
        raise ControllerFileError(
            f"{path}: {kind} needs {expected} parameters; the file has shape {params.shape}"
        )
    return kind, params, meta
