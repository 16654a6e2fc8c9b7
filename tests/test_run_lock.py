"""The run-folder lock: one writer at a time, released however the holder dies (issue 11)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from morphdistill.cli import main
from morphdistill.validation import LOCK_FILE, RunLockedError, run_lock


def _fake_eval(task, bodies, params, *, kind, repeats, seed, executor=None, **kw):
    from types import SimpleNamespace

    rng = np.random.default_rng(seed)
    returns = np.asarray(params)[:, :1] + rng.normal(0, 0.01, size=(len(bodies), repeats))
    return SimpleNamespace(
        returns=returns, fitness=returns.mean(axis=1), errors=[None] * len(bodies), env_steps=1
    )


@pytest.fixture
def explore_run(tmp_path, monkeypatch):
    import morphdistill.search.map_elites as me
    from morphdistill.search.config import ExploreConfig
    from morphdistill.search.runner import run_search

    monkeypatch.setattr(me, "default_init_params", lambda kind: lambda rng: rng.normal(size=12))
    run = tmp_path / "run"
    cfg = ExploreConfig(generations=2, repeats=1, max_decisions=5, checkpoint_every=1)
    run_search("explore", run, cfg, evaluate_fn=_fake_eval, progress=False, plots=False)
    return run


def _snapshot(run: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(run)): p.read_bytes()
        for p in sorted(run.rglob("*"))
        if p.is_file() and p.name != LOCK_FILE
    }


def test_second_writer_in_this_process_exits_2_naming_the_pid(explore_run, capsys):
    before = _snapshot(explore_run)
    with run_lock(explore_run):
        assert (explore_run / LOCK_FILE).read_text().strip() == str(os.getpid())
        code = main(["explore", "--resume", str(explore_run), "--generations", "3"])
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1, err
        assert f"is in use by process {os.getpid()}" in err
        with pytest.raises(RunLockedError, match=str(os.getpid())):
            with run_lock(explore_run):
                pass
    assert _snapshot(explore_run) == before  # the refused resume wrote nothing
    with run_lock(explore_run):  # released on exit from the block
        pass


def test_lock_held_by_another_process_is_released_when_it_is_killed(explore_run, capsys):
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time\n"
            "from morphdistill.validation import run_lock\n"
            "with run_lock(sys.argv[1]):\n"
            "    print('held', flush=True)\n"
            "    time.sleep(120)\n",
            str(explore_run),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        code = main(["explore", "--resume", str(explore_run)])
        err = capsys.readouterr().err.strip()
        assert code == 2 and f"in use by process {holder.pid}" in err, err
        holder.send_signal(signal.SIGKILL)  # no cleanup runs: the kernel drops the lock
        holder.wait(timeout=30)
        with run_lock(explore_run):
            assert (explore_run / LOCK_FILE).read_text().strip() == str(os.getpid())
    finally:
        holder.kill()
        holder.wait()


def test_distill_resume_and_assess_take_the_lock(tmp_path, capsys):
    from morphdistill.distill.config import DistillConfig, config_to_dict

    run = tmp_path / "d"
    run.mkdir()
    doc = {"kind": "distill", "map": str(tmp_path), "task": "Walker-v0", "n_teachers": 1}
    doc.update(config=config_to_dict(DistillConfig()), versions={})
    (run / "config.json").write_text(json.dumps(doc))
    with run_lock(run):
        for argv in (["distill", "--resume", str(run)], ["assess", str(run)]):
            code = main(argv)
            err = capsys.readouterr().err.strip()
            assert code == 2 and f"in use by process {os.getpid()}" in err, err
    assert sorted(p.name for p in run.iterdir()) == [LOCK_FILE, "config.json"]
