"""Controller files: one `.npz` holding the kind, the flat parameters and JSON metadata."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from morphdistill.controllers.params import n_params
from morphdistill.errors import MorphdistillError
from morphdistill.fileio import atomic_write_bytes


class ControllerFileError(MorphdistillError, ValueError):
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
    """Read (kind, params, meta) from a controller file or `pretrained:NAME` (a shipped one,
    `controllers.pretrained`). Parameters are float64 whatever the file stores.

    Raises:
        ControllerFileError: one line naming the file and the problem, for anything that is not
            a usable controller file: missing, a folder, empty, truncated, a corrupt zip or
            deflate stream, a `.npy` array, text, a pickle, an unknown kind, parameters of the
            wrong shape or with NaN/inf values; an unknown `pretrained:NAME`.
    """
    from morphdistill.controllers.pretrained import PretrainedError, resolve

    try:
        path = resolve(path)
    except PretrainedError as exc:
        raise ControllerFileError(str(exc)) from None
    if path.is_dir():
        raise ControllerFileError(
            f"cannot read controller file {path}: it is a folder; expected a .npz file"
        )
    if not path.is_file():
        raise ControllerFileError(f"controller file not found: {path}")
    if path.stat().st_size == 0:
        raise ControllerFileError(f"cannot read controller file {path}: it is empty (0 bytes)")
    with open(path, "rb") as fh:
        head = fh.read(6)
    if head.startswith(b"\x93NUMPY"):
        raise ControllerFileError(
            f"cannot read controller file {path}: it is a bare .npy array; expected the .npz "
            "that "
            "save_controller writes (kind, params, meta)"
        )
    if not head.startswith(b"PK"):
        raise ControllerFileError(
            f"cannot read controller file {path}: not a .npz (zip) file; expected the file "
            "that "
            "save_controller writes"
        )
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [k for k in ("kind", "params") if k not in data.files]
            if missing:
                raise ControllerFileError(
                    f"cannot read controller file {path}: it lacks {', '.join(missing)}; it holds "
                    f"{', '.join(data.files) or 'nothing'}"
                )
            kind_arr, params_arr = data["kind"], data["params"]
            meta_arr = data["meta"] if "meta" in data.files else None
    except ControllerFileError:
        raise
    except Exception as exc:  # zipfile, zlib, EOF, format errors: all mean an unusable file
        raise ControllerFileError(
            f"cannot read controller file {path}: truncated or corrupt ({type(exc).__name__}: "
            f"{_one_line(exc)})"
        ) from None
    if kind_arr.shape != () or kind_arr.dtype.kind != "U":
        raise ControllerFileError(f"cannot read controller file {path}: 'kind' is not a name")
    kind = str(kind_arr)
    if params_arr.dtype.kind not in "fiu":
        raise ControllerFileError(
            f"cannot read controller file {path}: params must be numbers; got {params_arr.dtype}"
        )
    params = np.asarray(params_arr, dtype=np.float64)
    meta: dict = {}
    if meta_arr is not None:
        try:
            meta = json.loads(str(meta_arr))
        except (json.JSONDecodeError, ValueError) as exc:
            raise ControllerFileError(
                f"cannot read controller file {path}: bad meta ({exc})"
            ) from None
        if not isinstance(meta, dict):
            raise ControllerFileError(
                f"cannot read controller file {path}: meta is not a JSON object"
            )
    from morphdistill.controllers.params import UnknownControllerError

    try:
        expected = n_params(kind)
    except UnknownControllerError as exc:
        raise ControllerFileError(f"{path}: {exc}") from None
    if params.shape != (expected,):
        raise ControllerFileError(
            f"{path}: {kind} needs {expected} parameters; the file has shape {params.shape}"
        )
    bad = ~np.isfinite(params)
    if bad.any():
        raise ControllerFileError(
            f"{path}: {int(bad.sum())} of {expected} parameters are NaN or infinite"
        )
    return kind, params, meta


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:200]
