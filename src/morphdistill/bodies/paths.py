"""Distances between bodies and one-voxel-at-a-time paths from one body to another."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from morphdistill.bodies.grid import as_body, is_valid


def hamming(a: np.ndarray, b: np.ndarray) -> int:
    """Number of cells whose material differs."""
    return int(np.count_nonzero(as_body(a) != as_body(b)))


def body_path(
    a: np.ndarray, b: np.ndarray, rng: np.random.Generator, min_actuators: int = 1
) -> Iterator[np.ndarray]:
    """Walk from `a` to `b` setting one differing cell to b's material at a time, in a seeded order.

    Every cell change accumulates; only valid intermediate bodies are yielded, so consecutive
    yielded bodies differ by one or more cells. `a` comes first and `b` last when both are valid.
    """
    cur, target = as_body(a).copy(), as_body(b)
    cells = np.argwhere(cur != target)
    order = rng.permutation(len(cells))
    if is_valid(cur, min_actuators):
        yield cur.copy()
    for k in order:
        i, j = cells[k]
        cur[i, j] = target[i, j]
        if is_valid(cur, min_actuators):
            yield cur.copy()
