"""How `engine_vs_evogym.py` judges its 2-thread figure (the rounds, not the timing)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import engine_vs_evogym as bench


def _rounds(par: list[float], work: list[float]) -> list[tuple]:
    """Rounds (evogym, engine 1 thread, engine 2 threads, work ratio) with these 2/1 ratios."""
    return [(100.0, 1000.0, 1000.0 * r, w) for r, w in zip(par, work, strict=True)]


def test_judged_on_the_rounds_whose_work_took_as_long_on_2_threads():
    # 20 rounds of the same work time (+-2 %) at 1.95x; 20 where 2 threads slowed the work
    # (1.04, 1.30) and 10 where a spell slowed the 1-thread slice (0.80, a flattering 2.3x)
    rounds = _rounds(
        [1.95] * 20 + [1.40] * 20 + [2.30] * 10,
        [1.01] * 10 + [0.99] * 10 + [1.04] * 10 + [1.3] * 10 + [0.8] * 10,
    )
    med, q1, q3, used, _, judged, how = bench._scaling(rounds)
    assert judged and used == 20 and how == "same work"
    assert med == pytest.approx(1.95) and q1 == pytest.approx(1.95) and q3 == pytest.approx(1.95)
    assert bench._same_count(rounds) == "20 of 50"


def test_too_few_rounds_of_the_same_work_time_is_judged_work_corrected():
    # the cores slow each other down in every round but 9: each round's 2/1 ratio times its work
    # ratio puts the robots' time back to its 1-thread length (1.92x here, whatever the slowdown)
    work = [1.0] * 9 + list(np.linspace(1.1, 1.4, 41))
    rounds = _rounds([1.92 / w for w in work], work)
    med, q1, q3, used, all_med, judged, how = bench._scaling(rounds)
    assert judged and how == "work-corrected" and used == 50
    assert med == pytest.approx(1.92) and q1 == pytest.approx(1.92) and q3 == pytest.approx(1.92)
    assert all_med < 1.92 / 1.1  # the plain median pays the machine's slowdown
    # 10 qualify but fewer than a fifth of 60 rounds: work-corrected too
    rounds = _rounds([2.0] * 10 + [1.5] * 50, [1.0] * 10 + [1.25] * 50)
    assert bench._scaling(rounds)[6] == "work-corrected"
    # one core slower than the other: the step waits for it, the work ratio averages both, so
    # the corrected figure stays below the engine's own 2.0 (it never flatters)
    s = 1.3
    rounds = _rounds([2.0 / s] * 20, [(1 + s) / 2] * 20)
    got = bench._scaling(rounds)[0]
    assert got == pytest.approx((1 + s) / s) and got < 2.0
    # fewer than 10 rounds at all: not judged
    rounds = _rounds([1.5] * 8, [1.3] * 8)
    assert not bench._scaling(rounds)[5]


def test_without_a_counter_every_round_is_used():
    rounds = _rounds([1.8, 1.9, 2.0], [np.nan] * 3)
    med, _, _, used, _, judged, how = bench._scaling(rounds)
    assert judged and used == 3 and med == pytest.approx(1.9) and how == "all rounds"
