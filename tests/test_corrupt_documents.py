"""Issue 21: a damaged run document (config.json, stages.jsonl, study.json) is a one-line error
naming the file and the fix, never read as empty."""

from __future__ import annotations

import json
import re

import pytest

from morphdistill.cli import main


def _cli(capsys, argv) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err.strip()


@pytest.mark.parametrize("text", ['{"kind": "expl', "", "[1, 2]", "\xff\xfe"])
@pytest.mark.parametrize("command", [["report", "{run}"], ["archive", "show", "{run}"]])
def test_a_damaged_config_json_is_one_line_naming_the_file(capsys, tmp_path, text, command):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_bytes(text.encode("latin-1"))
    code, err = _cli(capsys, [a.replace("{run}", str(run)) for a in command])
    assert code == 2 and len(err.splitlines()) == 1, err
    assert re.search(r"cannot read .*run/config\.json.*(restore the file)", err), err
    assert not (run / "report.html").exists()


def test_a_damaged_study_json_is_one_line_in_report(capsys, tmp_path):
    run = tmp_path / "repro"
    (run / "map").mkdir(parents=True)
    (run / "map" / "study.json").write_text('{"study": "map", "fig')
    code, err = _cli(capsys, ["report", run])
    assert code == 2 and len(err.splitlines()) == 1, err
    assert re.search(r"cannot read .*map/study\.json .*reproduce --resume", err), err


def test_a_damaged_stages_file_is_one_line_naming_the_fix(tmp_path):
    from morphdistill.experiments.framework import StudyError, _read_stages

    (tmp_path / "stages.jsonl").write_text('{"stage": "map", "result": {}}\n{"stage": 3}\n')
    with pytest.raises(StudyError, match=r"stages\.jsonl \(line 2 is not a stage record\); delete"):
        _read_stages(tmp_path)
    (tmp_path / "stages.jsonl").write_text('{"stage": "map", "result": {}}\n')
    assert [r["stage"] for r in _read_stages(tmp_path)] == ["map"]


def test_a_damaged_study_config_is_one_line_naming_the_fix(tmp_path):
    from morphdistill.experiments.framework import StudyError, run_studies

    (tmp_path / "config.json").write_text('{"kind": "reproduce", "stud')
    with pytest.raises(StudyError, match=r"cannot read .*config\.json .*start again with --out"):
        run_studies(tmp_path, resume=True)


def test_a_study_stage_whose_study_json_is_unreadable_counts_as_not_done(tmp_path):
    from morphdistill.experiments.framework import _readable_study

    assert not _readable_study(tmp_path)
    (tmp_path / "study.json").write_text("{")
    assert not _readable_study(tmp_path)
    (tmp_path / "study.json").write_text(json.dumps({"study": "map"}))
    assert _readable_study(tmp_path)
