"""Every figure's verdict, computed from the run's numbers by a rule written once (docs/studies.md).

A verdict says whether our numbers show the paper's finding: `agrees`, `differs`, `inconclusive`
(measured, but the numbers cannot tell), or `not judged` (the finding cannot show at this scale:
teachers that barely move cannot test "the student matches its teachers"). Each rule is a pure
function of plain numbers, so a test can feed it numbers that agree and numbers that differ; each
returns a `Verdict` whose `rule` and `evidence` the paper page prints beside it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

AGREES, DIFFERS, INCONCLUSIVE, NOT_JUDGED = "agrees", "differs", "inconclusive", "not judged"
VERDICTS = (AGREES, DIFFERS, INCONCLUSIVE, NOT_JUDGED)
ALPHA = 0.05  # the paper's threshold for every test
MOVE_MARGIN = 0.5  # fitness above standing still (-0.05 per decision) that counts as moving
PAPER_MAP_GENERATIONS = 20_000
PAPER_MAP_CELLS = 296
CELLS_TOLERANCE = 0.10  # a map within 10% of the paper's 296 cells has "as many" cells
FEW_MIGRATIONS = 0.05  # "very limited": below 5% of the insertions into the map
MANY_MIGRATIONS = 0.20  # above 20%: not limited
MIN_COMBINATIONS = 9  # Fig. 4: fewer distilled combinations cannot show "teacher level"
MIN_BODIES = 20  # Figs. 11-12: fewer bodies (runs) per sample: a non-significant test says nothing


@dataclass(frozen=True)
class Verdict:
    """A figure's (or one finding's) verdict with the rule that gave it and the numbers it read."""

    verdict: str
    rule: str
    evidence: str = ""

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"verdict must be one of {VERDICTS}; got {self.verdict!r}")

    def fields(self) -> dict[str, str]:
        """The study.json keys of a figure entry."""
        return {
            "verdict": self.verdict,
            "verdict_rule": self.rule,
            "verdict_evidence": self.evidence,
        }


def combine(parts: Sequence[Verdict], rule: str) -> Verdict:
    """Several findings of one figure: `differs` if any differs; `agrees` if every judged one
    agrees; `not judged` if none could be judged; else `inconclusive`."""
    judged = [p for p in parts if p.verdict != NOT_JUDGED]
    evidence = "; ".join(f"{p.verdict}: {p.evidence}" for p in parts if p.evidence)
    if any(p.verdict == DIFFERS for p in judged):
        return Verdict(DIFFERS, rule, evidence)
    if not judged:
        return Verdict(NOT_JUDGED, rule, evidence)
    if all(p.verdict == AGREES for p in judged):
        return Verdict(AGREES, rule, evidence)
    return Verdict(INCONCLUSIVE, rule, evidence)


def _p(p: float | None) -> str:
    return "n/a" if p is None or not math.isfinite(p) else f"{p:.3g}"


def _finite(p: float | None) -> bool:
    return p is not None and math.isfinite(p)


def moving(fitness: float, still: float) -> bool:
    """True when a fitness is more than `MOVE_MARGIN` above standing still."""
    return bool(np.isfinite(fitness) and fitness > still + MOVE_MARGIN)


# ---- Fig. 2 ---------------------------------------------------------------------------------
def fig2() -> Verdict:
    """Fig. 2 draws the four bodies: it states no finding, so nothing can be judged."""
    return Verdict(NOT_JUDGED, "Fig. 2 shows the four fixed bodies; it states no finding to test")


# ---- Fig. 3 ---------------------------------------------------------------------------------
FIG3_AFPO_RULE = (
    "AFPO: agrees if the joint run's final fitness (mean over repetitions) is below the isolated "
    "runs' on every body; differs if it is at or above them on at least half of the bodies; "
    "inconclusive between; not judged if no isolated run moves (final > standing still + "
    f"{MOVE_MARGIN:g})"
)
FIG3_TD3_RULE = (
    "TD3: agrees if the joint run's final fitness is below the isolated runs' on at least one "
    "body (joint training fails to match isolated training); differs if it is at or above them on "
    f"every body; not judged if no isolated run moves (final > standing still + {MOVE_MARGIN:g})"
)


def fig3_afpo(isolated: Mapping[str, float], joint: Mapping[str, float], still: float) -> Verdict:
    """`isolated` / `joint`: body -> final fitness (mean over repetitions)."""
    bodies = list(isolated)
    ev = ", ".join(f"{b} joint {joint[b]:.3g} vs isolated {isolated[b]:.3g}" for b in bodies)
    if not any(moving(isolated[b], still) for b in bodies):
        return Verdict(NOT_JUDGED, FIG3_AFPO_RULE, f"isolated runs do not move ({ev})")
    below = [b for b in bodies if joint[b] < isolated[b]]
    if len(below) == len(bodies):
        return Verdict(AGREES, FIG3_AFPO_RULE, ev)
    if len(bodies) - len(below) >= len(bodies) / 2:
        return Verdict(DIFFERS, FIG3_AFPO_RULE, ev)
    return Verdict(INCONCLUSIVE, FIG3_AFPO_RULE, ev)


def fig3_td3(isolated: Mapping[str, float], joint: Mapping[str, float], still: float) -> Verdict:
    """As `fig3_afpo`, for the TD3 half of the figure."""
    bodies = [b for b in isolated if b in joint]
    ev = ", ".join(f"{b} joint {joint[b]:.3g} vs isolated {isolated[b]:.3g}" for b in bodies)
    if not bodies or not any(moving(isolated[b], still) for b in bodies):
        return Verdict(NOT_JUDGED, FIG3_TD3_RULE, f"isolated runs do not move ({ev})")
    below = [b for b in bodies if joint[b] < isolated[b]]
    if below:
        return Verdict(AGREES, FIG3_TD3_RULE, ev)
    return Verdict(DIFFERS, FIG3_TD3_RULE, ev)


# ---- Figs. 4, 6, 7, 8, 9: a student against its teachers ------------------------------------
TEACHER_LEVEL_RULE = (
    "agrees if neither the t-test of the relative performances against 1 nor the signed-rank "
    "test of student - teacher rejects teacher level (p >= .05); differs if both reject it "
    "(p < .05); inconclusive if one does; not judged if the teachers barely move (mean teacher "
    f"fitness <= standing still + {MOVE_MARGIN:g}: matching them says nothing)"
)


def teacher_level(
    p_ttest: float | None, p_signed: float | None, mean_teacher: float, still: float
) -> Verdict:
    """Is a student at teacher level (Figs. 6, 8, 9)?"""
    ev = f"t-test p = {_p(p_ttest)}, signed-rank p = {_p(p_signed)}"
    ev += f", mean teacher fitness {mean_teacher:.4g} (standing still {still:g})"
    if not moving(mean_teacher, still):
        return Verdict(NOT_JUDGED, TEACHER_LEVEL_RULE, ev)
    if not (_finite(p_ttest) and _finite(p_signed)):
        return Verdict(INCONCLUSIVE, TEACHER_LEVEL_RULE, ev)
    if p_ttest >= ALPHA and p_signed >= ALPHA:
        return Verdict(AGREES, TEACHER_LEVEL_RULE, ev)
    if p_ttest < ALPHA and p_signed < ALPHA:
        return Verdict(DIFFERS, TEACHER_LEVEL_RULE, ev)
    return Verdict(INCONCLUSIVE, TEACHER_LEVEL_RULE, ev)


FIG7_RULE = (
    TEACHER_LEVEL_RULE
    + "; and per body (rank-sum, p < .05): differs if the student matches on fewer than half of "
    "the bodies or is worse on more than twice the paper's share (5 of 35); an agreeing test "
    "with fewer than 70% of the bodies matched is inconclusive"
)


def fig7(
    p_ttest: float | None,
    p_signed: float | None,
    mean_teacher: float,
    still: float,
    match: int,
    worse: int,
    n: int,
) -> Verdict:
    """The spread teachers: the tests over bodies and the paper's per-body count (28 / 5 / 2)."""
    base = teacher_level(p_ttest, p_signed, mean_teacher, still)
    ev = f"{base.evidence}; {match} match, {worse} worse of {n} bodies (paper 28, 5 of 35)"
    if base.verdict == NOT_JUDGED:
        return Verdict(NOT_JUDGED, FIG7_RULE, ev)
    frac = match / max(n, 1)
    if frac < 0.5 or worse > 2 * 5 / 35 * n:
        return Verdict(DIFFERS, FIG7_RULE, ev)
    if base.verdict == AGREES and frac < 0.7:
        return Verdict(INCONCLUSIVE, FIG7_RULE, ev)
    return Verdict(base.verdict, FIG7_RULE, ev)


FIG4_RULE = (
    "per body, over the combinations: differs if the student is below its teacher with both the "
    "t-test of the ratios against 1 and the signed-rank test at p < .05 on any body; agrees if "
    f"no body differs and at least {MIN_COMBINATIONS} combinations were distilled; inconclusive "
    "otherwise; not judged if the teachers barely move on every body"
)


def fig4(
    rows: Sequence[tuple[str, float, float | None, float | None, float]], n_combo: int, still: float
) -> Verdict:
    """`rows`: (body, mean ratio, t-test p, signed-rank p, mean teacher fitness) per body."""
    ev = "; ".join(
        f"{b} ratio {m:.4g} (t p = {_p(pt)}, signed p = {_p(pw)})" for b, m, pt, pw, _ in rows
    )
    ev += f"; {n_combo} combinations"
    if not any(moving(t, still) for *_, t in rows):
        return Verdict(NOT_JUDGED, FIG4_RULE, ev)
    below = fig4_below(rows)
    if below:
        return Verdict(DIFFERS, FIG4_RULE, ev + f"; below on {', '.join(below)}")
    if n_combo >= MIN_COMBINATIONS:
        return Verdict(AGREES, FIG4_RULE, ev)
    return Verdict(INCONCLUSIVE, FIG4_RULE, ev)


def fig4_below(rows: Sequence[tuple[str, float, float | None, float | None, float]]) -> list[str]:
    """The bodies of `fig4`'s rows on which the student is significantly below its teacher (both
    tests p < .05 and a mean ratio < 1)."""
    return [
        b
        for b, m, pt, pw, _ in rows
        if _finite(pt) and _finite(pw) and pt < ALPHA and pw < ALPHA and m < 1
    ]


def all_teacher_level(parts: Sequence[Verdict], rule: str) -> Verdict:
    """Figs. 8 and 9: several students; each judged by `teacher_level`."""
    return combine(parts, rule)


# ---- Fig. 5 ---------------------------------------------------------------------------------
FIG5_RULE = (
    f"migrations: agrees if they are below {FEW_MIGRATIONS:.0%} of all insertions into the map "
    f"(the paper: 'very limited'), differs above {MANY_MIGRATIONS:.0%}, inconclusive between; "
    f"cells: judged only at the paper's {PAPER_MAP_GENERATIONS:,} generations (agrees within "
    f"{CELLS_TOLERANCE:.0%} of {PAPER_MAP_CELLS}, else differs), not judged on a shorter run"
)


def fig5(generations: int, cells: int, migrations: float, insertions: float) -> Verdict:
    """The map: how many cells, and how rare migrations are."""
    share = migrations / insertions if insertions > 0 else math.nan
    ev_m = f"{int(migrations)} migrations of {int(insertions)} insertions ({share:.2%})"
    if not math.isfinite(share):
        mig = Verdict(NOT_JUDGED, FIG5_RULE, ev_m)
    elif share < FEW_MIGRATIONS:
        mig = Verdict(AGREES, FIG5_RULE, ev_m)
    elif share > MANY_MIGRATIONS:
        mig = Verdict(DIFFERS, FIG5_RULE, ev_m)
    else:
        mig = Verdict(INCONCLUSIVE, FIG5_RULE, ev_m)
    ev_c = f"{cells} cells after {generations:,} generations (paper {PAPER_MAP_CELLS} after 20,000)"
    if generations < PAPER_MAP_GENERATIONS:
        cel = Verdict(NOT_JUDGED, FIG5_RULE, ev_c)
    elif abs(cells - PAPER_MAP_CELLS) <= CELLS_TOLERANCE * PAPER_MAP_CELLS:
        cel = Verdict(AGREES, FIG5_RULE, ev_c)
    else:
        cel = Verdict(DIFFERS, FIG5_RULE, ev_c)
    return combine([mig, cel], FIG5_RULE)


# ---- Fig. 10 --------------------------------------------------------------------------------
FIG10_RULE = (
    "on the example pair's unseen bodies: agrees if every student beats the closest map "
    "controller on more than half of the transition steps; differs if every student does so on "
    "fewer than half; inconclusive otherwise; not judged without unseen bodies on the pair or "
    "when neither controller moves on any of them"
)


def fig10(better: Mapping[str, int], n_steps: int, any_moving: bool) -> Verdict:
    """`better`: model -> transition steps on which its student beats the closest elite."""
    ev = ", ".join(f"{m} better on {k} of {n_steps} steps" for m, k in better.items())
    if n_steps == 0 or not better or not any_moving:
        return Verdict(NOT_JUDGED, FIG10_RULE, ev or "no unseen body on the pair")
    if all(k > n_steps / 2 for k in better.values()):
        return Verdict(AGREES, FIG10_RULE, ev)
    if all(k < n_steps / 2 for k in better.values()):
        return Verdict(DIFFERS, FIG10_RULE, ev)
    return Verdict(INCONCLUSIVE, FIG10_RULE, ev)


# ---- Fig. 11 --------------------------------------------------------------------------------
FIG11_RULE = (
    "per student: agrees if the one-sided t-test of the ratio > 1 and the one-sided signed-rank "
    "test of student - closest > 0 both give p < .05 (the paper: p < .001); differs if not, on at "
    f"least {MIN_BODIES} unseen bodies; inconclusive on fewer; the figure: differs if any student "
    "differs, agrees if all agree"
)


def fig11_student(
    label: str, p_ttest: float | None, p_signed: float | None, above: int, n: int, mean_ratio: float
) -> Verdict:
    """One full-map student against the closest map controller on the unseen bodies."""
    ev = (
        f"{label}: above the diagonal on {above} of {n}, mean ratio {mean_ratio:.4g}, "
        f"t-test p = {_p(p_ttest)}, signed-rank p = {_p(p_signed)}"
    )
    if _finite(p_ttest) and _finite(p_signed) and p_ttest < ALPHA and p_signed < ALPHA:
        return Verdict(AGREES, FIG11_RULE, ev)
    if n < MIN_BODIES:
        return Verdict(INCONCLUSIVE, FIG11_RULE, ev + f" (fewer than {MIN_BODIES} bodies)")
    return Verdict(DIFFERS, FIG11_RULE, ev)


# ---- Fig. 12 --------------------------------------------------------------------------------
FIG12_RULE = (
    "speed, the paper's metric (generations to q of the run's final performance, q = .90/.95/.99) "
    "per task and q, rank-sum test of the two starts: agrees if the distilled start is faster "
    "(p < .05) everywhere; differs if it is slower (p < .05) anywhere, or not faster where at "
    f"least {MIN_BODIES} runs per start could be compared; inconclusive otherwise; not judged "
    "where no run has a positive final performance (the metric is undefined there). Final "
    "fitness: differs if the rank-sum test finds a difference (p < .05) on a task, agrees if it "
    f"finds none with at least {MIN_BODIES} runs per start on every task, inconclusive otherwise"
)


def fig12(
    speed: Sequence[tuple[str, float, float, float | None, int]],
    finals: Sequence[tuple[str, float | None, int]],
) -> Verdict:
    """`speed`: (cell, median student, median closest, p, runs per start) per task and q;
    `finals`: (task, p of the final fitness rank-sum test, runs per start) per task."""
    parts = []
    for cell, ms, mc, p, n in speed:
        ev = f"{cell}: median {ms:g} vs {mc:g} generations, p = {_p(p)}, {n} runs per start"
        if n == 0:
            parts.append(Verdict(NOT_JUDGED, FIG12_RULE, ev))
        elif _finite(p) and p < ALPHA and ms < mc:
            parts.append(Verdict(AGREES, FIG12_RULE, ev))
        elif (_finite(p) and p < ALPHA and ms > mc) or n >= MIN_BODIES:
            parts.append(Verdict(DIFFERS, FIG12_RULE, ev))
        else:
            parts.append(Verdict(INCONCLUSIVE, FIG12_RULE, ev))
    for task, p, n in finals:
        ev = f"{task} final fitness: p = {_p(p)}, {n} runs per start"
        if n == 0:
            parts.append(Verdict(NOT_JUDGED, FIG12_RULE, ev))
        elif _finite(p) and p < ALPHA:
            parts.append(Verdict(DIFFERS, FIG12_RULE, ev))
        elif n >= MIN_BODIES:
            parts.append(Verdict(AGREES, FIG12_RULE, ev))
        else:  # a small sample finds "no difference" whatever the truth
            parts.append(Verdict(INCONCLUSIVE, FIG12_RULE, ev))
    return combine(parts, FIG12_RULE)
