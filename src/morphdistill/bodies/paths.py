"""Distances between bodies and one-voxel-at-a-time paths from one body to another."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from morphdistill.bodies.grid import as_body, is_valid


def hamming(a: np.ndarray, b: np.ndarray) -> int:
    """Number of cells whose material differs."""
    return int(np.count_nonzero(as_body(a) != as_body(b)))


def transition(
    a: np.ndarray, b: np.ndarray, rng: np.random.Generator, min_actuators: int = 1
) -> Iterator[tuple[int, np.ndarray]]:
    """Walk from `a` to `b` setting one differing cell to b's material at a time, in a seeded order.

    Yields (transition step, body) for the valid bodies on the way: the step is the number of cells
    changed so far (0 for `a`, hamming(a, b) for `b`), so steps skip the invalid bodies between.
    `a` comes first and `b` last when both are valid.
    """
    cur, target = as_body(a).copy(), as_body(b)
    cells = np.argwhere(cur != target)
    order = rng.permutation(len(cells))
    if is_valid(cur, min_actuators):
        yield 0, cur.copy()
    for step, k in enumerate(order, 1):
        i, j = cells[k]
        cur[i, j] = target[i, j]
        if is_valid(cur, min_actuators):
            yield step, cur.copy()


def body_path(
    a: np.ndarray, b: np.ndarray, rng: np.random.Generator, min_actuators: int = 1
) -> Iterator[np.ndarray]:
    """The valid bodies of `transition(a, b, rng, min_actuators)`, without their steps: consecutive
    bodies differ by one or more cells."""
    for _, body in transition(a, b, rng, min_actuators):
        yield body
