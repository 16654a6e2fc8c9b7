"""How `engine_vs_evogym.py` judges its 2-thread figure (the rounds, not the timing)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import engine_vs_evogym as bench


def _rounds(par: list[float], pace: list[float]) -> list[tuple]:
    """Rounds (evogym, engine 1 thread, engine 2 threads, pace) with the given 2/1 ratios."""
    return [(100.0, 1000.0, 1000.0 * r, p) for r, p in zip(par, pace, strict=True)]


def test_judged_on_the_rounds_whose_cores_kept_pace():
    # 20 rounds in pace at 1.95x, 20 out of pace at 1.40x: the figure is the in-pace one
    rounds = _rounds([1.95] * 20 + [1.40] * 20, [1.01] * 20 + [1.30] * 20)
    med, q1, q3, used, all_med, judged = bench._scaling(rounds)
    assert judged and used == 20
    assert med == pytest.approx(1.95) and q1 == pytest.approx(1.95) and q3 == pytest.approx(1.95)
    assert all_med == pytest.approx((1.95 + 1.40) / 2)


def test_too_few_rounds_in_pace_is_not_judged():
    # 9 rounds in pace (< 10), the rest out: the all-rounds median, and no verdict
    rounds = _rounds([2.0] * 9 + [1.5] * 41, [1.0] * 9 + [1.5] * 41)
    med, _, _, used, all_med, judged = bench._scaling(rounds)
    assert not judged and used == 50 and med == all_med == pytest.approx(1.5)
    # 10 in pace but fewer than a fifth of 60 rounds: still no verdict
    rounds = _rounds([2.0] * 10 + [1.5] * 50, [1.0] * 10 + [1.5] * 50)
    assert not bench._scaling(rounds)[5]


def test_without_a_pace_probe_every_round_is_used():
    rounds = _rounds([1.8, 1.9, 2.0], [np.nan] * 3)
    med, _, _, used, _, judged = bench._scaling(rounds)
    assert judged and used == 3 and med == pytest.approx(1.9)
