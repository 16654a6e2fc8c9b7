"""morphdistill.stats on hand-made numbers with known answers; migrations on a hand-made
sequence of parent and child cells."""

import math

import numpy as np
import pytest

from morphdistill import stats as S
from morphdistill.search.map_elites import count_migrations


def test_paper_ratio_when_every_teacher_is_positive():
    r = S.relative_performance([2.0, 3.0, 1.0], [4.0, 6.0, 0.5])
    assert r.kind == "paper"
    assert r.label == S.PAPER_LABEL and "student / teacher" in r.label
    np.testing.assert_allclose(r.values, [0.5, 0.5, 2.0])


def test_shifted_fallback_is_named_and_used_for_every_body():
    # one teacher <= 0: the paper's ratio is undefined there, so the whole set uses the fallback
    r = S.relative_performance([-1.0, 2.0], [-2.0, 4.0])
    assert r.kind == "shifted" and r.offset == -10.0
    assert "shifted fallback" in r.label and "(-10)" in r.label
    np.testing.assert_allclose(r.values, [9.0 / 8.0, 12.0 / 14.0])
    # the paper's ratio alone is NaN where the teacher is not positive
    p = S.paper_ratio([-1.0, 2.0], [-2.0, 4.0])
    assert math.isnan(p[0]) and p[1] == 0.5


def test_ttest_known_answer():
    # x = 1, 2, 3 against 1: t = (2 - 1) / (1 / sqrt 3) = sqrt 3, df 2, where the t CDF is
    # 1/2 + t / (2 sqrt(t^2 + 2)), so the two-sided p is 1 - sqrt(3) / sqrt(5)
    t = S.ttest_1samp([1.0, 2.0, 3.0, np.nan], 1.0)
    assert t.n == 3 and t.test == "ttest_1samp"
    assert t.statistic == pytest.approx(math.sqrt(3))
    assert t.p == pytest.approx(1 - math.sqrt(3 / 5))
    g = S.ttest_1samp([1.0, 2.0, 3.0], 1.0, alternative="greater")
    assert g.p == pytest.approx((1 - math.sqrt(3 / 5)) / 2)


def test_signed_rank_known_answer():
    # five positive differences: W- = 0; exact two-sided p = 2 / 2^5
    student = np.array([2.0, 4.0, 6.0, 8.0, 10.0])
    teacher = student - np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    w = S.signed_rank(student, teacher)
    assert w.n == 5 and w.test == "wilcoxon_signed_rank"
    assert w.statistic == 0.0
    assert w.p == pytest.approx(2 / 32)
    # an offset-free test: shifting both sides changes nothing
    assert S.signed_rank(student - 100, teacher - 100).p == pytest.approx(w.p)
    # one-sided, student greater: p = 1 / 32
    assert S.signed_rank(student, teacher, alternative="greater").p == pytest.approx(1 / 32)
    # no difference at all: no test
    assert math.isnan(S.signed_rank([1.0, 2.0], [1.0, 2.0]).p)


def test_rank_sum_known_answer():
    # a = 1,2,3 vs b = 4,5,6: rank sum 6, mean 10.5, sd sqrt(3*3*7/12); normal approximation
    r = S.rank_sum([1.0, 2.0, 3.0], [4.0, 5.0, 6.0])
    z = (6 - 10.5) / math.sqrt(9 * 7 / 12)
    assert r.statistic == pytest.approx(z)
    assert r.p == pytest.approx(math.erfc(abs(z) / math.sqrt(2)))
    assert r.as_dict() == {
        "name": r.name,
        "test": "ranksums",
        "n": 6,
        "statistic": pytest.approx(z),
        "p": pytest.approx(r.p),
        "alternative": "two-sided",
    }


def test_bad_alternative_is_rejected():
    with pytest.raises(ValueError, match="alternative must be one of"):
        S.ttest_1samp([1.0, 2.0], alternative="bigger")


def test_mean_se():
    m, se = S.mean_se([[1.0, 2.0], [3.0, 6.0]], axis=0)
    np.testing.assert_allclose(m, [2.0, 4.0])
    np.testing.assert_allclose(se, [1.0, 2.0])  # sd sqrt(2) and sqrt(8), over sqrt(2)


def test_migrations_on_a_hand_made_generation():
    origin = np.array(["body", "body", "controller", "body", "random", "body", "body"])
    parent = np.array([3, 3, 3, 5, -1, 7, 7])
    child = np.array([4, 3, 9, 6, 2, 8, 8])
    inserted = np.array([True, True, True, False, True, True, False])
    # 0: body mutation, 3 -> 4, entered: a migration
    # 1: stayed in its parent's cell; 2: a controller mutation; 3: moved but did not enter;
    # 4: a random newcomer; 5: 7 -> 8 entered: a migration; 6: moved, not entered
    assert count_migrations(origin, parent, child, inserted) == 2
    assert count_migrations(origin[:0], parent[:0], child[:0], inserted[:0]) == 0
