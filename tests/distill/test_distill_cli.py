"""`morphdistill distill` and `assess` end to end on a real tiny map (evogym), and CLI errors."""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest

from morphdistill.cli import main
from morphdistill.controllers import load_controller
from morphdistill.distill.dataset import DatasetError, load_dataset

TINY = ["--preset", "smoke", "--episodes", "2", "--max-decisions", "5", "--steps", "30"]


@pytest.mark.evogym
def test_distill_assess_resume(tiny_map, tmp_path, capsys):
    run = tmp_path / "d"
    argv = ["distill", "--map", str(tiny_map), "--teachers", "top:50%", "--model", "modular_fc"]
    assert main([*argv, *TINY, "--out", str(run)]) == 0
    assert "step 30" in capsys.readouterr().out
    doc = json.loads((run / "config.json").read_text())
    assert doc["kind"] == "distill" and doc["config"]["model"] == "modular_fc"
    assert doc["versions"]["h5py"] and doc["map"] == str(tiny_map.resolve())
    data = load_dataset(run / "dataset.h5")
    n = doc["n_teachers"]
    assert n >= 2 and len(data.teachers) == n
    assert len(data.obs_train) + len(data.obs_val) == n * 2 * 5  # teachers x episodes x decisions
    kind, params, meta = load_controller(run / "student.npz")
    assert kind == "modular_fc" and meta["steps"] == 30
    for name in ("metrics.jsonl", "loss.png", "log.txt"):
        assert (run / name).stat().st_size > 0

    assert main(["assess", str(run), "--runs", "2"]) == 0
    assert "bodies, mean relative performance" in capsys.readouterr().out
    a = json.loads((run / "assessment.json").read_text())
    assert len(a["bodies"]) == n and a["runs"] == 2
    s = a["summary"]
    assert s["matched"] + s["worse"] + s["better"] + s["failed"] == n
    assert all(len(b["student_returns"]) == 2 for b in a["bodies"])
    assert (run / "assessment.png").stat().st_size > 0
    assert main([*argv, *TINY, "--out", str(run)]) == 2  # never overwrite a run
    assert "already holds a run" in capsys.readouterr().err

    # the dataset and the training are reproducible from the run folder alone: drop them, resume
    (run / "dataset.h5").unlink()
    for p in (run / "checkpoints").iterdir():
        p.unlink()
    assert main(["distill", "--resume", str(run)]) == 0
    again = load_dataset(run / "dataset.h5")
    assert np.array_equal(again.obs_train, data.obs_train)
    assert np.array_equal(load_controller(run / "student.npz")[1], params)
    assert main(["distill", "--resume", str(run), "--steps", "40"]) == 0  # extend the run
    assert load_controller(run / "student.npz")[2]["steps"] == 40
    assert main(["distill", "--resume", str(run), "--steps", "20"]) == 2  # never shrink
    assert "cannot shrink" in capsys.readouterr().err
    assert json.loads((run / "config.json").read_text())["config"]["steps"] == 40  # untouched


ARGS = ["--preset", "smoke", "--out", "{d}/x"]


@pytest.mark.evogym
@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["distill", "--map", "{d}/nothing", *ARGS], "run folder .*nothing does not exist"),
        (["distill", "--map", "{m}", "--teachers", "top10", *ARGS], "bad teacher spec 'top10'"),
        (["distill", "--map", "{m}", "--teachers", "top:1%", *ARGS], "selects no teacher"),
        (["distill", "--map", "{m}", "--teachers", "best:999", *ARGS], "asks for 999 teachers"),
        (["distill", "--map", "{m}", "--model", "rnn", *ARGS], "unknown model 'rnn'"),
        (["distill", "--map", "{m}", "--steps", "0", *ARGS], r"steps must be in \[1, 100000000\]"),
        (["distill", "--map", "{m}", "--backend", "bullet", *ARGS], "unknown backend 'bullet'"),
        (["distill", "--preset", "smoke"], "exactly one of --out RUN"),
        (["distill", "--out", "{d}/x"], "--map RUN .* is required"),
        (["distill", "--resume", "{d}", "--model", "global_tx"], "drop --model"),
        (["distill", "--resume", "{d}/nothing"], "does not exist"),
        (["distill", "--resume", "{m}"], "not a distillation run"),
        (["assess", "{d}"], "is not a run folder"),
        (["assess", "{d}", "--runs", "0"], r"--runs must be in \[1, 1000\]"),
    ],
)
def test_cli_errors_exit_2_with_one_line(tiny_map, tmp_path, capsys, argv, message):
    code = main([a.replace("{d}", str(tmp_path)).replace("{m}", str(tiny_map)) for a in argv])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and re.search(message, err), err
    assert not (tmp_path / "x").exists()  # nothing written for a bad request


def test_distill_cli_module_imports_nothing_heavy():
    heavy = ("numpy", "h5py", "torch", "scipy", "matplotlib", "evogym")
    code = f"import sys, morphdistill.distill.cli; print([m for m in {heavy} if m in sys.modules])"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.evogym
def test_failed_recording_is_reported_and_the_run_can_be_resumed(tiny_map, tmp_path, monkeypatch):
    import morphdistill.evaluation as evaluation

    real = evaluation.evaluate

    def broken(task, bodies, params, **kw):
        res = real(task, bodies, params, **kw)
        res.errors[0] = "RuntimeError: simulated crash"
        return res

    monkeypatch.setattr(evaluation, "evaluate", broken)
    from morphdistill.distill.config import DistillConfig, load_config
    from morphdistill.distill.run import run_distill

    run = tmp_path / "d"
    over = {"teachers": "best:2", "episodes": 1, "max_decisions": 5, "steps": 5}
    with pytest.raises(DatasetError, match=r"teacher 0 failed: RuntimeError: simulated.*--resume"):
        run_distill(run, tiny_map, load_config(DistillConfig, "smoke", None, over))
    assert not (run / "dataset.h5").exists() and (run / "config.json").exists()
    monkeypatch.setattr(evaluation, "evaluate", real)
    assert main(["distill", "--resume", str(run)]) == 0  # the cause is gone: the run completes
    assert (run / "student.npz").exists()


@pytest.mark.evogym
def test_global_tx_student_end_to_end(tiny_map, tmp_path, capsys):
    run = tmp_path / "tx"
    argv = ["distill", "--map", str(tiny_map), "--teachers", "spread:3", "--model", "global_tx"]
    assert main([*argv, *TINY, "--steps", "3", "--val-every", "1", "--out", str(run)]) == 0
    assert [json.loads(x)["step"] for x in (run / "metrics.jsonl").read_text().splitlines()] == [
        1,
        2,
        3,
    ]
    assert load_controller(run / "student.npz")[0] == "global_tx"
    assert main(["assess", str(run), "--runs", "1"]) == 0
    a = json.loads((run / "assessment.json").read_text())
    assert a["student"] == "global_tx" and len(a["bodies"]) == 3
    assert all(b["error"] is None and b["student_fitness"] is not None for b in a["bodies"])
