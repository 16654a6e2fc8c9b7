"""Every figure's verdict rule, fed numbers that agree and numbers that differ with the paper."""

from __future__ import annotations

import pytest

from morphdistill.experiments import verdicts as V

STILL = -5.0  # standing still over 100 decisions


def test_fig2_states_no_finding():
    assert V.fig2().verdict == "not judged"


def test_fig3_afpo():
    iso = {"biped": 2.0, "worm": 1.5, "triped": 1.0, "block": 0.5}
    below = {b: f - 1 for b, f in iso.items()}
    assert V.fig3_afpo(iso, below, STILL).verdict == "agrees"
    above = {b: f + 1 for b, f in iso.items()}
    assert V.fig3_afpo(iso, above, STILL).verdict == "differs"
    one = {**below, "worm": 1.6}
    assert V.fig3_afpo(iso, one, STILL).verdict == "inconclusive"
    still = {b: STILL for b in iso}
    assert V.fig3_afpo(still, still, STILL).verdict == "not judged"


def test_fig3_td3():
    iso = {"biped": 2.0, "worm": 1.5}
    assert V.fig3_td3(iso, {"biped": 2.5, "worm": 0.0}, STILL).verdict == "agrees"
    assert V.fig3_td3(iso, {"biped": 2.5, "worm": 1.6}, STILL).verdict == "differs"
    assert V.fig3_td3({"biped": -4.9}, {"biped": -4.95}, STILL).verdict == "not judged"


def test_teacher_level_figs_6_8_9():
    assert V.teacher_level(0.4, 0.6, 1.0, STILL).verdict == "agrees"
    assert V.teacher_level(0.001, 0.01, 1.0, STILL).verdict == "differs"
    assert V.teacher_level(0.001, 0.3, 1.0, STILL).verdict == "inconclusive"
    # teachers that stand still: "matching" them tests nothing
    assert V.teacher_level(0.4, 0.6, STILL + 0.2, STILL).verdict == "not judged"
    parts = [V.teacher_level(0.4, 0.6, 1.0, STILL), V.teacher_level(0.001, 0.01, 1.0, STILL)]
    assert V.all_teacher_level(parts, "r").verdict == "differs"
    assert V.all_teacher_level(parts[:1], "r").verdict == "agrees"


def test_fig7_counts_bodies_as_the_paper():
    assert V.fig7(0.5, 0.5, 1.0, STILL, 28, 5, 35).verdict == "agrees"
    assert V.fig7(0.5, 0.5, 1.0, STILL, 15, 20, 35).verdict == "differs"
    assert V.fig7(0.5, 0.5, 1.0, STILL, 22, 5, 35).verdict == "inconclusive"  # 63% matched


def test_fig4():
    ok = [(b, 0.99, 0.5, 0.6, 1.0) for b in ("biped", "worm", "triped", "block")]
    assert V.fig4(ok, 81, STILL).verdict == "agrees"
    assert V.fig4(ok, 4, STILL).verdict == "inconclusive"  # too few combinations
    bad = [*ok[:3], ("block", 0.7, 0.001, 0.01, 1.0)]
    v = V.fig4(bad, 81, STILL)
    assert v.verdict == "differs" and "below on block" in v.evidence
    still = [(b, 1.0, 0.5, 0.5, STILL) for b in ("biped", "worm")]
    assert V.fig4(still, 81, STILL).verdict == "not judged"


def test_fig5():
    assert V.fig5(20_000, 290, 30, 5000).verdict == "agrees"
    assert V.fig5(20_000, 150, 30, 5000).verdict == "differs"  # too few cells at full scale
    assert V.fig5(1_500, 150, 30, 5000).verdict == "agrees"  # cells not judged, migrations are
    assert V.fig5(1_500, 150, 2000, 5000).verdict == "differs"  # 40% migrations
    assert V.fig5(1_500, 150, 500, 5000).verdict == "inconclusive"
    assert V.fig5(0, 0, 0, 0).verdict == "not judged"


def test_fig10():
    assert V.fig10({"Global FC": 8, "Modular FC": 7}, 10, True).verdict == "agrees"
    assert V.fig10({"Global FC": 2, "Modular FC": 3}, 10, True).verdict == "differs"
    assert V.fig10({"Global FC": 8, "Modular FC": 3}, 10, True).verdict == "inconclusive"
    assert V.fig10({"Global FC": 8}, 10, False).verdict == "not judged"
    assert V.fig10({}, 0, True).verdict == "not judged"


def test_fig11_student():
    assert V.fig11_student("FC", 1e-4, 1e-3, 250, 357, 1.5).verdict == "agrees"
    assert V.fig11_student("FC", 0.4, 0.3, 150, 357, 0.98).verdict == "differs"
    assert V.fig11_student("FC", 0.4, 0.3, 5, 10, 0.98).verdict == "inconclusive"


def test_fig12():
    fast = [("walker 95%", 20.0, 60.0, 0.001, 40)]
    same_final = [("walker", 0.5, 40)]
    assert V.fig12(fast, same_final).verdict == "agrees"
    slow = [("walker 95%", 80.0, 60.0, 0.01, 40)]
    assert V.fig12(slow, same_final).verdict == "differs"
    assert V.fig12(fast, [("walker", 0.001, 40)]).verdict == "differs"  # finals differ
    not_faster = [("walker 95%", 50.0, 60.0, 0.3, 40)]
    assert V.fig12(not_faster, same_final).verdict == "differs"  # enough runs to have seen it
    few = [("walker 95%", 50.0, 60.0, 0.3, 4)]
    assert V.fig12(few, [("walker", 0.5, 4)]).verdict == "inconclusive"
    none = [("walker 95%", float("nan"), float("nan"), None, 0)]
    assert V.fig12(none, [("walker", None, 0)]).verdict == "not judged"


def test_combine_and_bad_verdicts():
    a = V.Verdict("agrees", "r", "x")
    n = V.Verdict("not judged", "r", "y")
    assert V.combine([a, n], "r").verdict == "agrees"
    assert V.combine([n], "r").verdict == "not judged"
    with pytest.raises(ValueError, match="verdict must be one of"):
        V.Verdict("maybe", "r")
