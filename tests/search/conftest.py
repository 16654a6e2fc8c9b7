"""Search test fixtures: a cheap controller initialiser and a deterministic fake evaluate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

P_FAKE = 12  # weights per fake controller: the searchers do not care how many


def _fake_init(rng: np.random.Generator) -> np.ndarray:
    return rng.normal(0.0, 1.0, size=P_FAKE)


@pytest.fixture
def fake_init():
    """A cheap controller initialiser (P_FAKE weights) so unit tests need no torch."""
    return _fake_init


@dataclass
class FakeResult:
    returns: np.ndarray
    errors: list
    env_steps: int

    @property
    def fitness(self) -> np.ndarray:
        return self.returns.mean(axis=1)


def fake_evaluate(
    task,
    bodies,
    params,
    *,
    kind,
    repeats,
    seed,
    executor=None,
    backend="evogym",
    max_decisions=None,
):
    """Fitness = a function of body and weights, plus noise from `seed`: deterministic per seed."""
    bodies = np.asarray(bodies)
    params = np.asarray(params)
    rng = np.random.default_rng(seed)
    base = (bodies == 3).sum(axis=(1, 2)) * 0.01 + np.tanh(params[:, :4].sum(axis=1)) * 0.1
    returns = base[:, None] + rng.normal(0, 0.01, size=(len(bodies), repeats))
    return FakeResult(returns, [None] * len(bodies), len(bodies) * repeats * 50)


@pytest.fixture
def fake_eval():
    return fake_evaluate
