"""`reproduce --plan`: stage costs from the unit costs, adding up, before anything is written; the
plan on N workers (list scheduling of the stage graph) on hand-made graphs and the paper preset."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from morphdistill.experiments import plan as P
from morphdistill.experiments.framework import available_studies


@pytest.mark.parametrize("preset", ["smoke", "demo", "laptop", "paper"])
def test_stage_costs_add_up_to_the_total(preset, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    studies = available_studies()
    rows = P.make_plan(studies, preset=preset)
    assert {r["study"] for r in rows} == set(studies)
    assert len({r["stage"] for r in rows}) == len(rows)  # a shared stage counts once
    assert all(r["seconds"] >= P.stage_overhead_s() for r in rows)
    text = P.format_plan(rows, preset, "walker")
    per_study = {
        m.group(1): float(m.group(2))
        for m in re.finditer(r"^  (\S+): .*\(([\d.]+) CPU h\)$", text, re.M)
        if m.group(1) != "total"
    }
    total = float(re.search(r"^  total: .*\(([\d.]+) CPU h\)$", text, re.M).group(1))
    assert set(per_study) == set(studies)
    assert sum(per_study.values()) == pytest.approx(total, rel=0.005)
    cores = P.unit_costs()["machine"]["cores"]
    assert total == pytest.approx(sum(r["seconds"] for r in rows) * cores / 3600, rel=0.001)
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_the_laptop_preset_fits_its_budget():
    # the preset is sized with the packaged unit costs to 2.5 hours on the measuring machine
    rows = P.make_plan(available_studies(), preset="laptop")
    assert sum(r["seconds"] for r in rows) <= 2.5 * 3600


def test_costs_follow_the_settings():
    smoke = sum(r["seconds"] for r in P.make_plan(["map"], preset="smoke"))
    paper = sum(r["seconds"] for r in P.make_plan(["map"], preset="paper"))
    # paper: 20,000 generations x 5 episodes x 100 decisions; smoke: 4 x 1 x 10
    assert paper > 1000 * smoke
    assert P.expected_cells(20_000) == 296 and P.expected_cells(0) < 30
    assert P.episode_s("bridgewalker") > P.episode_s("walker")
    assert P.episode_s("walker", "global_fc", 50) == pytest.approx(P.episode_s("walker") / 2)


def test_cli_plan_prints_and_writes_nothing(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "morphdistill", "reproduce", "--plan", "--preset", "laptop"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert "total:" in r.stdout and "finetune/bridgewalker" in r.stdout
    assert list(tmp_path.iterdir()) == []
    r = subprocess.run(
        [sys.executable, "-m", "morphdistill", "reproduce", "--plan", "--out", str(tmp_path / "R")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "runs nothing" in r.stderr and not (tmp_path / "R").exists()


def test_plan_checks_its_map(tmp_path):
    from morphdistill.experiments.framework import StudyError

    with pytest.raises(StudyError, match="--map"):
        P.make_plan(["teachers"], preset="laptop", map_run=str(tmp_path / "missing"))


# ---- the plan on N workers ----------------------------------------------------------------------


def _ends(times):
    return {n: f for n, (_, f) in times.items()}


def test_independent_stages_share_the_workers():
    costs = {"a": 1.0, "b": 1.0, "c": 1.0}
    needs = {"a": [], "b": [], "c": []}
    assert max(_ends(P.schedule(costs, needs, 2)).values()) == 2.0
    assert max(_ends(P.schedule(costs, needs, 3)).values()) == 1.0
    assert max(_ends(P.schedule(costs, needs, 1)).values()) == 3.0


def test_a_chain_takes_its_sum_on_any_number_of_workers():
    costs = {"a": 1.0, "b": 2.5, "c": 0.5}
    needs = {"a": [], "b": ["a"], "c": ["b"]}
    for w in (1, 2, 64):
        times = P.schedule(costs, needs, w)
        assert times == {"a": (0.0, 1.0), "b": (1.0, 3.5), "c": (3.5, 4.0)}
    assert P.critical_path(costs, needs) == (4.0, ["a", "b", "c"])


def test_the_longest_remaining_path_goes_first():
    # x and y are ready at once; y leads to the long z, so on one free worker y starts first
    costs = {"root": 1.0, "x": 2.0, "y": 1.0, "z": 5.0, "end": 0.0}
    needs = {"root": [], "x": ["root"], "y": ["root"], "z": ["y"], "end": ["x", "z"]}
    times = P.schedule(costs, needs, 1)
    assert [n for n, _ in sorted(times.items(), key=lambda kv: kv[1])] == [
        "root",
        "y",
        "z",
        "x",
        "end",
    ]
    assert max(_ends(times).values()) == 9.0  # one worker: the sum
    two = P.schedule(costs, needs, 2)
    assert two["end"][1] == 7.0  # root, then y | x, then z: the critical path root -> y -> z
    assert P.critical_path(costs, needs) == (7.0, ["root", "y", "z", "end"])


def test_schedule_checks_its_input():
    from morphdistill.experiments.framework import StudyError

    with pytest.raises(StudyError, match="workers must be an integer >= 1; got 0"):
        P.schedule({"a": 1.0}, {"a": []}, 0)
    with pytest.raises(StudyError, match="cycle: a -> b -> a"):
        P.schedule({"a": 1.0, "b": 1.0}, {"a": ["b"], "b": ["a"]}, 2)
    with pytest.raises(StudyError, match="same stages"):
        P.schedule({"a": 1.0}, {"a": [], "b": []}, 2)
    assert P.schedule({}, {}, 4) == {} and P.critical_path({}, {}) == (0.0, [])


def test_projection_of_the_paper_plan():
    rows = P.make_plan(available_studies(), preset="paper")
    cores = P.unit_costs()["machine"]["cores"]
    cpu_s = sum(r["seconds"] for r in rows) * cores
    one = P.projection(rows, 1)
    assert one["wall_s"] == pytest.approx(cpu_s)  # one worker: every CPU second in a row
    many = P.projection(rows, 10_000)
    assert many["wall_s"] == pytest.approx(many["critical_s"])
    for w in (16, 64, 256):
        pr = P.projection(rows, w)
        assert max(pr["critical_s"], pr["bound_s"]) <= pr["wall_s"] + 1e-6
        assert pr["wall_s"] <= pr["critical_s"] + pr["bound_s"] + 1e-6  # list scheduling's bound
    assert many["critical"][0] == "map" and many["critical"][-1].endswith("/study")
    # finetuning is one stage per body and task: the workers share it, no stage of it is long
    assert not any(n.startswith("finetune/") for n in many["critical"])
    ft = [r for r in rows if r["part_of"].startswith("finetune/")]
    assert len(ft) == 2 * 357 and max(r["seconds"] for r in ft) * cores < 5 * 3600
    # and the schedule is close to the better of the two lower bounds at every size
    for w in (16, 64, 256):
        pr = P.projection(rows, w)
        assert pr["wall_s"] < 1.25 * max(pr["critical_s"], pr["bound_s"])


def test_the_shards_of_a_stage_are_one_line_of_the_plan():
    rows = P.make_plan(["finetune"], preset="paper")
    text = P.format_plan(rows, "paper", "walker")
    line = re.search(r"^    finetune/bridgewalker/shard-0\.\.shard-356 +(.+)$", text, re.M)
    assert line and line.group(1).endswith("(357 stages)")
    assert re.search(r"^    finetune/bridgewalker +0\.0 min$", text, re.M)  # the light gathering
    assert "shard-1 " not in text


def test_cli_plan_on_workers(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "morphdistill", "study", "map", "--plan", "--workers", "4"],
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert r.returncode == 0, r.stderr
    assert re.search(r"^on 4 workers .*:$", r.stdout, re.M)
    assert re.search(r"^  map: done after .+$", r.stdout, re.M)
    assert re.search(r"^  total: .+ \(critical path .+: map -> map/study; CPU time", r.stdout, re.M)
    assert list(tmp_path.iterdir()) == []
