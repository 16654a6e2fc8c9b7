"""Synthetic distillation data for the tests: plausible global views and a learnable target."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from morphdistill.bodies import random_body
from morphdistill.distill.dataset import Recorded, split, write_dataset
from morphdistill.distill.teachers import Teachers


def synthetic_obs(bodies: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Global views (B, 201) of `bodies` (B, 5, 5): the one-hot of each cell's material, random
    volume and velocity on occupied cells, a time signal, then N(0, 0.01) on everything."""
    b = len(bodies)
    cells = np.zeros((b, 25, 8))
    mats = bodies.reshape(b, 25)
    cells[np.arange(b)[:, None], np.arange(25)[None, :], mats] = 1.0
    occupied = mats > 0
    cells[..., 5:8] = rng.normal(0.0, 0.3, size=(b, 25, 3)) * occupied[..., None]
    t = np.sin(np.pi * rng.integers(0, 25, size=b) / 25)
    obs = np.concatenate([cells.reshape(b, 200), t[:, None]], axis=1)
    return obs + rng.normal(0.0, 0.01, size=obs.shape)


def local_target(obs: np.ndarray) -> np.ndarray:
    """(B, 25) targets in (0.6, 1.6) from each cell's own volume and velocity: learnable by
    all three students (the modular one only sees a neighbourhood)."""
    cells = obs[:, :200].reshape(len(obs), 25, 8)
    return 1.1 + 0.45 * np.tanh(2.0 * cells[..., 5] - 1.5 * cells[..., 6] + cells[..., 7])


def synthetic_dataset(path: Path, n_teachers: int = 4, pairs_each: int = 300, seed: int = 0):
    """Write a dataset file of random teachers' bodies with `local_target` actions; return the
    Recorded pairs and the teachers."""
    rng = np.random.default_rng(seed)
    bodies = np.stack([random_body(rng) for _ in range(n_teachers)]).astype(np.int8)
    who = np.repeat(np.arange(n_teachers, dtype=np.int32), pairs_each)
    obs = synthetic_obs(bodies[who], rng)
    act = local_target(obs) + rng.normal(0.0, 0.01, size=(len(obs), 25))
    step = np.tile(np.arange(pairs_each, dtype=np.int32), n_teachers)
    rec = Recorded(obs, act, who, step, rng.normal(size=(n_teachers, 2)))
    teachers = Teachers(
        bodies=bodies,
        params=rng.normal(size=(n_teachers, 7289)),
        fitness=np.sort(rng.normal(size=n_teachers))[::-1].copy(),
        cells=np.stack([(bodies > 0).sum((1, 2)), np.isin(bodies, (3, 4)).sum((1, 2))], 1),
        spec="all",
    )
    tr, va = split(len(obs), 0.8, np.random.default_rng(seed + 1))
    write_dataset(path, rec, teachers, tr, va, {"task": "walker", "seed": seed})
    return rec, teachers, tr, va
