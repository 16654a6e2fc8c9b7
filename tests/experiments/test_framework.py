"""The study framework on made-up studies (no simulation): stages run once and are recorded, a
shared stage runs once for two studies, a failed stage stops the run with a one-line error and
`resume` continues after the finished stages, study.json is written last. The stage graph
(`Stage.needs`, `stage_order`) on hand-made graphs and on every study's stages."""

from __future__ import annotations

import json
import sys
import types
from pathlib import Path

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


# ---- the stage graph --------------------------------------------------------------------------


def test_stage_order_keeps_a_serial_order_that_follows_the_needs():
    needs = {"map": [], "s1": ["map"], "a": [], "s2": ["map"], "x/study": ["s1", "a", "s2"]}
    assert F.stage_order(needs) == list(needs)
    assert F.stage_order({}) == []


def test_stage_order_puts_a_stage_after_its_needs_earliest_first():
    # "b" is listed before the "a" it needs: it moves right after it; "c" keeps its place
    assert F.stage_order({"b": ["a"], "c": [], "a": []}) == ["c", "a", "b"]
    assert F.stage_order({"d": ["a", "a"], "a": []}) == ["a", "d"]  # a need named twice


def test_stage_order_rejects_an_unknown_need_and_names_a_cycle():
    with pytest.raises(F.StudyError, match=r"stage 'b' needs 'nope', which is no stage"):
        F.stage_order({"a": [], "b": ["a", "nope"]})
    with pytest.raises(F.StudyError, match=r"cycle: a -> c -> b -> a"):
        F.stage_order({"x": [], "a": ["c"], "b": ["a"], "c": ["b", "x"], "d": ["a"]})
    with pytest.raises(F.StudyError, match=r"cycle: a -> a"):
        F.stage_order({"a": ["a"]})


def test_order_stages_rejects_two_stages_of_one_name():
    s = F.Stage("a", lambda c: None)
    with pytest.raises(F.StudyError, match="two stages are named 'a'"):
        F.order_stages([s, s])
    t = F.Stage("b", lambda c: None, needs=("a",))
    assert [x.name for x in F.order_stages([t, s])] == ["a", "b"]


def test_a_bad_graph_stops_the_run_before_anything_is_written(tmp_path, fake, monkeypatch):
    mod = sys.modules["fake_alpha"]
    monkeypatch.setattr(mod, "stages", lambda ctx: [F.Stage("a", lambda c: 1, needs=("b",))])
    with pytest.raises(F.StudyError, match="'a' needs 'b', which is no stage"):
        F.run_studies(tmp_path / "R", ["alpha"], echo=lambda m: None)
    assert not (tmp_path / "R").exists()


@pytest.mark.parametrize("preset", ["smoke", "paper"])
def test_every_stage_needs_only_earlier_stages(preset, tmp_path, monkeypatch):
    # the plan is built as `reproduce --plan` builds it: no folder is made, nothing runs; in the
    # studies' own order (plan() without order_stages), which a serial run keeps
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(F, "order_stages", list)
    studies = F.available_studies()
    runs = [("reproduce", tuple(studies))] + [("study", (s,)) for s in studies]
    for kind, names in runs:
        ctx = F.Context(Path("RUN"), kind, names, preset, "walker", 0, F.load_settings(preset))
        stages = F.plan(ctx)
        seen: set[str] = set()
        for s in stages:
            assert isinstance(s.needs, tuple)
            late = [n for n in s.needs if n not in seen]
            assert not late, f"{kind} {names}: {s.name} needs {late}, not an earlier stage"
            seen.add(s.name)
        for name in names:  # a study's summary waits for every stage of its study
            own = [s.name for s in F.study_module(name).stages(ctx)]
            finish = next(s for s in stages if s.name == f"{name}/study")
            assert set(finish.needs) == set(own)
    assert list(tmp_path.iterdir()) == []


def test_the_studies_declare_what_they_read():
    ctx = F.Context(
        Path("RUN"),
        "reproduce",
        tuple(F.available_studies()),
        "smoke",
        "walker",
        0,
        F.load_settings("smoke"),
    )
    needs = {s.name: s.needs for s in F.plan(ctx)}
    assert needs["map"] == ()
    assert needs["students/full_global_fc"] == ("map",)
    assert needs["unseen/bodies"] == ("map",)
    assert set(needs["unseen/full_global_fc"]) == {
        "map",
        "unseen/bodies",
        "students/full_global_fc",
    }
    assert set(needs["unseen/closest"]) == {"map", "unseen/bodies"}
    assert set(needs["finetune/walker"]) >= {
        "unseen/bodies",
        "finetune/inits",
        "students/full_global_fc",
    }
    combo = next(n for n in needs if n.startswith("fixed-bodies/students/"))
    assert len(needs[combo]) == 4 and all("/afpo_" in n for n in needs[combo])
    assert all(needs[n] == () for n in needs if "/td3_" in n or "/afpo_" in n)
