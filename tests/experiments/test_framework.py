"""The study framework on made-up studies (no simulation): stages run once and are recorded, a
shared stage runs once for two studies, a failed stage stops the run with a one-line error and
`resume` continues after the finished stages, study.json is written last."""

from __future__ import annotations

import json
import sys
import types

import pytest

from morphdistill.distill.teachers import TeacherError
from morphdistill.experiments import framework as F
from morphdistill.experiments import registry


def _study(name: str, calls: list[str], fail: dict[str, bool]) -> types.ModuleType:
    mod = types.ModuleType(f"fake_{name}")
    mod.NAME = name
    mod.FIGURES = (5,)

    def shared(ctx):
        calls.append("shared")
        return {"value": 41}

    def own(ctx):
        calls.append(f"{name}/own")
        if fail.get(name):
            raise TeacherError("spread:35 asks for 35 teachers but the map has only 20 elites")
        return {"value": ctx.result("shared")["value"] + 1}

    def summarize(ctx):
        from morphdistill.experiments.paper import figure_entry
        from morphdistill.experiments.shared import write_csv

        out = ctx.study_dir(name)
        write_csv(out / "tables" / "t.csv", ["x"], [[ctx.result(f"{name}/own")["value"]]])
        return {"figures": [figure_entry(5, stats=[{"name": "s", "test": "t", "n": 1}])]}

    mod.stages = lambda ctx: [
        F.Stage("shared", shared, cost=3.0, commands=("morphdistill explore --out RUN/map",)),
        F.Stage(f"{name}/own", own, cost=1.0),
    ]
    mod.summarize = summarize
    sys.modules[mod.__name__] = mod
    return mod


@pytest.fixture
def fake(monkeypatch):
    calls: list[str] = []
    fail: dict[str, bool] = {}
    for n in ("alpha", "beta"):
        _study(n, calls, fail)
    monkeypatch.setattr(registry, "STUDIES", {"alpha": "fake_alpha", "beta": "fake_beta"})
    return calls, fail


def test_stages_once_shared_once_failure_then_resume(tmp_path, fake):
    calls, fail = fake
    fail["beta"] = True
    lines: list[str] = []
    root = tmp_path / "R"
    with pytest.raises(F.StudyError, match=r"stage beta/own: spread:35 .*--resume"):
        F.run_studies(root, ["alpha", "beta"], kind="reproduce", echo=lines.append)
    assert calls == ["shared", "alpha/own", "beta/own"]
    done = [json.loads(x)["stage"] for x in (root / "stages.jsonl").read_text().splitlines()]
    assert done == ["shared", "alpha/own", "alpha/study"]
    assert (root / "alpha" / "study.json").is_file() and not (root / "beta").exists()
    assert any("left)" in x for x in lines)
    fail["beta"] = False
    F.run_studies(root, resume=True, echo=lines.append)
    assert calls == ["shared", "alpha/own", "beta/own", "beta/own"]  # nothing finished reruns
    doc = json.loads((root / "beta" / "study.json").read_text())
    assert doc["study"] == "beta" and doc["stages"] == ["shared", "beta/own"]
    assert (root / "beta" / "tables" / "t.csv").read_text() == "x\n42\n"
    assert (root / "beta" / "commands.txt").read_text() == "morphdistill explore --out RUN/map\n"
    assert json.loads((root / "beta" / "stats.json").read_text())[0]["name"] == "s"
    cfg = json.loads((root / "config.json").read_text())
    assert cfg["kind"] == "reproduce" and cfg["studies"] == ["alpha", "beta"]
    # everything done: a resume runs nothing
    F.run_studies(root, resume=True, echo=lines.append)
    assert len(calls) == 4


def test_single_study_writes_into_its_folder_and_refuses_a_used_one(tmp_path, fake):
    root = tmp_path / "S"
    F.run_studies(root, ["alpha"], echo=lambda m: None)
    assert (root / "study.json").is_file() and (root / "tables" / "t.csv").is_file()
    with pytest.raises(F.StudyError, match="already holds a run"):
        F.run_studies(root, ["alpha"], echo=lambda m: None)
    with pytest.raises(F.StudyError, match="unknown study 'gamma'"):
        F.run_studies(tmp_path / "T", ["gamma"], echo=lambda m: None)
    assert not (tmp_path / "T").exists()
    with pytest.raises(F.StudyError, match="--preset must be one of"):
        F.run_studies(tmp_path / "U", ["alpha"], preset="huge", echo=lambda m: None)


def test_student_names():
    assert F.student_name("top:10%", "global_fc") == "top10_global_fc"
    assert F.student_name("top:100%", "global_tx") == "full_global_tx"
    assert F.student_name("all", "modular_fc") == "full_modular_fc"
    assert F.student_name("spread:35", "global_fc") == "spread35_global_fc"
    assert F.student_name("top:12.5%", "global_fc") == "top12p5_global_fc"
