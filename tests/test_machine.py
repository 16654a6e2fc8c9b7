"""Every run records the CPU it ran on; resuming on another kind of CPU says so."""

from __future__ import annotations

import json

import pytest

from morphdistill.runs import machine, other_machine, versions


def test_versions_record_the_engine_compiler_and_the_cpu():
    v = versions("search")
    assert v["numba"] != "not installed" and v["llvmlite"] != "not installed"
    assert v["cpu"] == machine() and "; numpy " in v["cpu"]


def test_only_another_recorded_cpu_is_warned_about():
    assert other_machine({"versions": {"cpu": machine()}}) is None
    assert other_machine({"versions": {"numpy": "2.0"}}) is None  # made before the CPU was kept
    text = other_machine({"versions": {"cpu": "Some Other CPU; numpy X86_V4"}})
    assert "Some Other CPU" in text and machine() in text and "\n" not in text


@pytest.mark.evogym
def test_resuming_a_run_made_on_another_cpu_warns_and_continues(tmp_path, capsys):
    from morphdistill.cli import main

    run = tmp_path / "map"
    args = ["--preset", "smoke", "--generations", "2", "--max-decisions", "5", "--no-progress"]
    assert main(["explore", *args, "--out", str(run)]) == 0
    assert main(["explore", "--resume", str(run), "--no-progress"]) == 0
    assert "warning" not in capsys.readouterr().err  # the same machine: nothing to say
    doc = json.loads((run / "config.json").read_text())
    doc["versions"]["cpu"] = "Some Other CPU; numpy X86_V4"
    (run / "config.json").write_text(json.dumps(doc))
    argv = ["explore", "--resume", str(run), "--generations", "3", "--no-progress"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "warning" in err and "Some Other CPU" in err
    assert "Some Other CPU" in (run / "log.txt").read_text()
