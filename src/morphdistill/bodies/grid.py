"""The 5x5 voxel body: materials, validation, descriptors, placement and the text form."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from morphdistill.errors import MorphdistillError

SHAPE = (5, 5)
EMPTY, RIGID, SOFT, H_ACT, V_ACT = 0, 1, 2, 3, 4
N_MATERIALS = 5
ACTIVE_MATERIALS = (H_ACT, V_ACT)
# 4-neighbourhood: evogym joins voxels only through shared edges.
_FOUR_CONNECTED = ndimage.generate_binary_structure(2, 1)


class InvalidBodyError(MorphdistillError, ValueError):
    """A body that cannot be simulated; the message names the problem."""


def as_body(body: object) -> np.ndarray:
    """Return `body` as a (5, 5) int8 array, raising InvalidBodyError on a bad shape or material."""
    arr = np.asarray(body)
    if arr.shape != SHAPE:
        raise InvalidBodyError(f"body must be 5x5 with materials 0-4; got shape {arr.shape}")
    if arr.dtype.kind not in "iub":
        if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
            arr = arr.astype(np.int64)
        else:
            raise InvalidBodyError(f"body must hold integer materials 0-4; got dtype {arr.dtype}")
    if arr.size and (arr.min() < 0 or arr.max() >= N_MATERIALS):
        bad = sorted({int(v) for v in arr.ravel() if not 0 <= v < N_MATERIALS})
        raise InvalidBodyError(f"material out of range: {bad} (materials are 0-4)")
    return arr.astype(np.int8)


def is_connected(body: np.ndarray) -> bool:
    """True if the non-empty voxels form one 4-connected component (False for an empty body)."""
    _, n = ndimage.label(np.asarray(body) != EMPTY, structure=_FOUR_CONNECTED)
    return n == 1


def largest_component(body: np.ndarray) -> np.ndarray:
    """Keep only the largest 4-connected component (ties: the first in label order)."""
    body = np.asarray(body)
    labels, n = ndimage.label(body != EMPTY, structure=_FOUR_CONNECTED)
    if n <= 1:
        return body.copy()
    sizes = np.bincount(labels.ravel())[1:]
    keep = int(np.argmax(sizes)) + 1
    return np.where(labels == keep, body, EMPTY).astype(body.dtype)


def n_voxels(body: np.ndarray) -> int:
    """Number of non-empty voxels."""
    return int(np.count_nonzero(np.asarray(body)))


def n_active(body: np.ndarray) -> int:
    """Number of actuator voxels (materials 3 and 4)."""
    return int(np.isin(np.asarray(body), ACTIVE_MATERIALS).sum())


def descriptors(body: np.ndarray) -> tuple[int, int]:
    """The paper's MAP-Elites descriptors: (number of voxels, number of active voxels)."""
    return n_voxels(body), n_active(body)


def validate(body: object, min_actuators: int = 1) -> np.ndarray:
    """Check a body and return it as (5, 5) int8.

    Raises:
        InvalidBodyError: wrong shape, material out of range, empty, not 4-connected, or fewer
            than `min_actuators` actuator voxels.
    """
    arr = as_body(body)
    if n_voxels(arr) == 0:
        raise InvalidBodyError("body is empty")
    if not is_connected(arr):
        raise InvalidBodyError("not connected (voxels must join through shared edges)")
    if n_active(arr) < min_actuators:
        raise InvalidBodyError(
            f"too few actuators: {n_active(arr)} (need at least {min_actuators} of materials 3/4)"
        )
    return arr


def is_valid(body: object, min_actuators: int = 1) -> bool:
    """True if `validate` accepts the body."""
    try:
        validate(body, min_actuators)
    except InvalidBodyError:
        return False
    return True


def shift_bottom_left(body: np.ndarray) -> np.ndarray:
    """Roll rows down until the last row is occupied and columns left until the first is."""
    out = np.asarray(body).copy()
    if not out.any():
        return out
    while not out[-1].any():
        out = np.roll(out, 1, axis=0)
    while not out[:, 0].any():
        out = np.roll(out, -1, axis=1)
    return out


def format_body(body: np.ndarray) -> str:
    """Text form: rows top to bottom joined by '/', '.' for empty, e.g. '...../33333/...'."""
    arr = as_body(body)
    return "/".join("".join("." if v == EMPTY else str(int(v)) for v in row) for row in arr)


def parse_body(text: str) -> np.ndarray:
    """Parse the text form ('.' or '0' for empty); the inverse of `format_body`."""
    rows = text.strip().split("/")
    if len(rows) != SHAPE[0] or any(len(r) != SHAPE[1] for r in rows):
        raise InvalidBodyError(
            f"body text must be 5 rows of 5 characters joined by '/'; got {text.strip()!r}"
        )
    table = {".": 0, "0": 0, "1": 1, "2": 2, "3": 3, "4": 4}
    bad = sorted({c for r in rows for c in r if c not in table})
    if bad:
        raise InvalidBodyError(f"material out of range: {bad} (use . or 0-4)")
    return np.array([[table[c] for c in r] for r in rows], dtype=np.int8)


def body_key(body: np.ndarray) -> bytes:
    """A hashable key for a body (for sets and dicts)."""
    return as_body(body).tobytes()
