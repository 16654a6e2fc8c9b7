"""Random bodies and body mutation, as in the authors' code (docs/paper-facts.md, section 6)."""

from __future__ import annotations

import numpy as np

from morphdistill.bodies.grid import (
    N_MATERIALS,
    SHAPE,
    is_connected,
    largest_component,
    n_active,
    n_voxels,
    shift_bottom_left,
)

MIN_ACTUATORS = 2  # both operators reject bodies with fewer actuators
MIN_MUTANT_VOXELS = 5  # 20% of 25: mutants may not shrink below this
MUTATION_RATE = 0.1
_MAX_TRIES = 10_000


def random_body(rng: np.random.Generator) -> np.ndarray:
    """Uniform materials; keep the largest component with >= 2 actuators; shift bottom-left."""
    for _ in range(_MAX_TRIES):
        body = largest_component(rng.integers(0, N_MATERIALS, size=SHAPE).astype(np.int8))
        if n_active(body) >= MIN_ACTUATORS and is_connected(body):
            return shift_bottom_left(body)
    raise RuntimeError("could not sample a valid body")  # pragma: no cover - probability ~0


def mutate_body(
    parent: np.ndarray, rng: np.random.Generator, rate: float = MUTATION_RATE
) -> np.ndarray:
    """Per voxel, with probability `rate`, switch to another material; keep it if still connected.

    Repeated until the child has >= 5 voxels and >= 2 actuators and differs from the parent.
    """
    parent = np.asarray(parent, dtype=np.int8)
    for _ in range(_MAX_TRIES):
        child = parent.copy()
        for i in range(SHAPE[0]):
            for j in range(SHAPE[1]):
                if rng.random() < rate:
                    old = child[i, j]
                    choices = [m for m in range(N_MATERIALS) if m != old]
                    child[i, j] = choices[rng.integers(len(choices))]
                    if not is_connected(child):
                        child[i, j] = old
        child = shift_bottom_left(child)
        if (
            n_voxels(child) >= MIN_MUTANT_VOXELS
            and n_active(child) >= MIN_ACTUATORS
            and not np.array_equal(child, parent)
        ):
            return child
    raise RuntimeError("could not mutate body into a valid, different child")


def mutated_sample(rng: np.random.Generator, mutations: int = 10) -> np.ndarray:
    """A `random_body` mutated `mutations` times in a row (`mutate_body`), as a lineage of
    MAP-Elites children is: the "mutated" bodies of the engine's benchmarks and checks."""
    body = random_body(rng)
    for _ in range(mutations):
        body = mutate_body(body, rng)
    return body
