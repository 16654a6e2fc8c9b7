"""`reproduce --plan`: stage costs from the unit costs, adding up, before anything is written."""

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
