"""The assessment's statistics on hand-made returns: ratio, rank-sum verdicts, t-test, failures."""

from __future__ import annotations

import numpy as np
import pytest

from morphdistill.distill.assess import compare


def _returns(seed=0):
    rng = np.random.default_rng(seed)
    teacher_mean = np.array([2.0, 1.0, 0.5, -0.5, 3.0, -1.0])
    teacher = teacher_mean[:, None] + rng.normal(0, 0.05, size=(6, 10))
    student = teacher_mean[:, None] + rng.normal(0, 0.05, size=(6, 10))
    student[4] -= 2.5  # clearly worse on body 4
    student[5] += 1.5  # clearly better on body 5
    return student, teacher


def test_verdicts_and_counts():
    student, teacher = _returns()
    out = compare(student, teacher, offset=-10.0)
    assert out["verdict"][4] == "worse" and out["verdict"][5] == "better"
    assert out["verdict"][:4] == ["match"] * 4
    assert (out["matched"], out["worse"], out["better"], out["failed"]) == (4, 1, 1, 0)
    assert out["p_ranksum"][4] < 0.05 and np.all(out["p_ranksum"][:4] >= 0.05)


def test_ratio_is_shifted_and_plain_ratio_only_for_positive_teachers():
    student, teacher = _returns()
    out = compare(student, teacher, offset=-10.0)
    s, t = student.mean(1), teacher.mean(1)
    assert np.allclose(out["ratio"], (s + 10) / (t + 10))
    assert np.all(out["ratio"] > 0)  # negative returns still give a meaningful, positive ratio
    assert np.allclose(out["plain_ratio"][[0, 1, 2, 4]], s[[0, 1, 2, 4]] / t[[0, 1, 2, 4]])
    assert np.isnan(out["plain_ratio"][[3, 5]]).all()
    assert np.allclose(out["difference"], s - t)
    plain = compare(student, teacher, offset=0.0)
    assert np.allclose(plain["ratio"], s / t)  # offset 0 is the paper's plain ratio


def test_t_test_detects_a_uniformly_worse_student_and_not_a_matching_one():
    rng = np.random.default_rng(3)
    teacher = rng.uniform(1, 5, size=(30, 1)) + rng.normal(0, 0.05, size=(30, 10))
    same = teacher.mean(1, keepdims=True) + rng.normal(0, 0.05, size=(30, 10))
    worse = 0.7 * same - 3.0
    assert compare(same, teacher)["p_ttest"] > 0.05
    bad = compare(worse, teacher)
    assert bad["p_ttest"] < 1e-6 and bad["mean_ratio"] < 1 and bad["t_statistic"] < 0


def test_failed_bodies_are_counted_and_left_out():
    student, teacher = _returns()
    student[2] = np.nan
    out = compare(student, teacher)
    assert out["verdict"][2] == "failed" and out["failed"] == 1
    assert np.isfinite(out["mean_ratio"]) and np.isfinite(out["p_ttest"])
    ok = np.delete(out["ratio"], 2)
    assert out["mean_ratio"] == pytest.approx(ok.mean())
