"""Statistics the paper uses, in one place: relative performance and its tests.

* **Relative performance** (paper, section 2 "Statistical testing"): student fitness / teacher
  fitness. A plain ratio is only meaningful when the teacher's fitness is positive: with the
  paper's reward shaping (-0.05 per decision) a robot that stands still scores -5, and two negative
  numbers give a positive ratio that rewards the worse one. So `relative_performance` uses the
  paper's ratio when every teacher fitness is > 0 and otherwise, for all bodies alike, the shifted
  ratio (s - offset) / (t - offset) with offset -10 (below the reward floor of about -8). The
  returned `label` names which one was used; captions and table headers print it.
* **One-sample t-test** of the ratios against 1 (paper; `scipy.stats.ttest_1samp`).
* **Wilcoxon signed-rank** of student - teacher over bodies (`scipy.stats.wilcoxon`): paired and
  free of any offset, so it does not depend on the ratio's definition.
* **Wilcoxon rank-sum** for two samples (paper; `scipy.stats.ranksums`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

DEFAULT_OFFSET = -10.0
PAPER_LABEL = "relative performance = student / teacher (paper)"


def shifted_label(offset: float = DEFAULT_OFFSET) -> str:
    """The fallback's name as captions and tables print it."""
    return (
        f"relative performance = (student - ({offset:g})) / (teacher - ({offset:g})) "
        "(shifted fallback: some teacher fitness <= 0, where the paper's ratio is undefined)"
    )


@dataclass(frozen=True)
class RelPerf:
    """Relative performances of a set of bodies.

    Attributes:
        values: (n,) float64 ratios (NaN where a fitness is missing).
        kind: "paper" (student / teacher) or "shifted" (the fallback).
        label: the definition used, for captions and table headers.
        offset: the shift of the fallback (0.0 for the paper's ratio).
    """

    values: np.ndarray
    kind: str
    label: str
    offset: float


def paper_ratio(student: Any, teacher: Any) -> np.ndarray:
    """student / teacher where teacher > 0, NaN elsewhere."""
    s = np.asarray(student, dtype=np.float64)
    t = np.asarray(teacher, dtype=np.float64)
    pos = t > 0
    return np.where(pos, s / np.where(pos, t, 1.0), np.nan)


def shifted_ratio(student: Any, teacher: Any, offset: float = DEFAULT_OFFSET) -> np.ndarray:
    """(student - offset) / (teacher - offset)."""
    s = np.asarray(student, dtype=np.float64)
    t = np.asarray(teacher, dtype=np.float64)
    return (s - offset) / (t - offset)


def relative_performance(student: Any, teacher: Any, offset: float = DEFAULT_OFFSET) -> RelPerf:
    """The paper's ratio if every (finite) teacher fitness is > 0, else the shifted fallback.

    One definition for the whole set, so a mean over bodies never mixes the two.
    """
    t = np.asarray(teacher, dtype=np.float64)
    finite = t[np.isfinite(t)]
    if len(finite) and bool(np.all(finite > 0)):
        return RelPerf(paper_ratio(student, teacher), "paper", PAPER_LABEL, 0.0)
    return RelPerf(
        shifted_ratio(student, teacher, offset), "shifted", shifted_label(offset), float(offset)
    )


@dataclass(frozen=True)
class TestResult:
    """One test, as stats.json stores it."""

    name: str
    test: str
    n: int
    statistic: float
    p: float
    alternative: str

    def as_dict(self) -> dict[str, Any]:
        def clean(v: float) -> float | None:
            return None if v is None or not math.isfinite(v) else float(v)

        return {
            "name": self.name,
            "test": self.test,
            "n": int(self.n),
            "statistic": clean(self.statistic),
            "p": clean(self.p),
            "alternative": self.alternative,
        }


_ALTS = ("two-sided", "greater", "less")


def _check_alt(alternative: str) -> None:
    if alternative not in _ALTS:
        raise ValueError(f"alternative must be one of {', '.join(_ALTS)}; got {alternative!r}")


def ttest_1samp(
    x: Any, popmean: float = 1.0, alternative: str = "two-sided", name: str = "ratio vs 1"
) -> TestResult:
    """One-sample t-test of the finite values of `x` against `popmean` (NaN result if n < 2)."""
    from scipy import stats

    _check_alt(alternative)
    x = np.asarray(x, dtype=np.float64)
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return TestResult(name, "ttest_1samp", len(x), math.nan, math.nan, alternative)
    r = stats.ttest_1samp(x, popmean, alternative=alternative)
    return TestResult(name, "ttest_1samp", len(x), float(r.statistic), float(r.pvalue), alternative)


def signed_rank(
    student: Any,
    teacher: Any,
    alternative: str = "two-sided",
    name: str = "student - teacher (signed-rank)",
) -> TestResult:
    """Wilcoxon signed-rank test of the paired differences student - teacher (finite pairs).

    Zero differences are dropped (scipy's default, `zero_method="wilcox"`). All-zero or fewer than
    one non-zero difference gives NaN statistic and p.
    """
    from scipy import stats

    _check_alt(alternative)
    s = np.asarray(student, dtype=np.float64)
    t = np.asarray(teacher, dtype=np.float64)
    ok = np.isfinite(s) & np.isfinite(t)
    d = s[ok] - t[ok]
    if not np.any(d != 0):
        return TestResult(name, "wilcoxon_signed_rank", len(d), math.nan, math.nan, alternative)
    r = stats.wilcoxon(d, alternative=alternative)
    return TestResult(
        name, "wilcoxon_signed_rank", len(d), float(r.statistic), float(r.pvalue), alternative
    )


def rank_sum(
    a: Any, b: Any, alternative: str = "two-sided", name: str = "a vs b (rank-sum)"
) -> TestResult:
    """Wilcoxon rank-sum test of two independent samples (finite values); n = len(a) + len(b)."""
    from scipy import stats

    _check_alt(alternative)
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if len(a) == 0 or len(b) == 0:
        return TestResult(name, "ranksums", len(a) + len(b), math.nan, math.nan, alternative)
    r = stats.ranksums(a, b, alternative=alternative)
    return TestResult(
        name, "ranksums", len(a) + len(b), float(r.statistic), float(r.pvalue), alternative
    )


def mean_se(x: Any, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error (ddof=1; 0 where only one value) over `axis`, ignoring NaN."""
    x = np.asarray(x, dtype=np.float64)
    n = np.sum(np.isfinite(x), axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        m = np.nanmean(x, axis=axis)
        sd = np.nanstd(x, axis=axis, ddof=1) if np.max(n, initial=0) > 1 else np.zeros_like(m)
        se = np.where(n > 1, sd / np.sqrt(np.maximum(n, 1)), 0.0)
    return m, se
