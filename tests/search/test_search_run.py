"""Runs: resume equivalence (real evogym), Ctrl-C, SIGKILL, CLI smoke and CLI errors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from morphdistill.cli import main
from morphdistill.search.checkpoint import list_checkpoints, load_latest
from morphdistill.search.config import EvolveConfig, ExploreConfig
from morphdistill.search.runner import RunError, run_search

TINY = dict(task="walker", repeats=1, max_decisions=5, seed=11)


def _final(run: Path) -> dict:
    state, _, _ = load_latest(run / "checkpoints")
    return state


def _metrics(run: Path) -> list[dict]:
    recs = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    for r in recs:
        r.pop("wall_time")
    return recs


def _assert_same_run(a: Path, b: Path, keys=("index", "fitness", "bodies", "params")) -> None:
    sa, sb = _final(a), _final(b)
    assert sa["generation"] == sb["generation"]
    assert sa["rng"] == sb["rng"]
    for k in keys:
        assert sa[k].dtype == sb[k].dtype
        assert np.array_equal(sa[k], sb[k], equal_nan=True), k  # bit for bit
    assert _metrics(a) == _metrics(b)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """A 4-generation MAP-Elites run with the real simulator (shared by the resume tests)."""
    run = tmp_path_factory.mktemp("me") / "full"
    cfg = ExploreConfig(generations=4, checkpoint_every=2, **TINY)
    run_search("explore", run, cfg, progress=False, plots=False)
    return run, cfg


@pytest.mark.evogym
def test_resume_equivalence_real_evaluate(uninterrupted, tmp_path):
    full, cfg = uninterrupted
    half = tmp_path / "half"
    res = run_search("explore", half, cfg, stop_after=2, progress=False, plots=False)
    assert res.generation == 2 and len(_metrics(half)) == 2
    res = run_search("explore", half, resume=True, progress=False, plots=False)
    assert res.generation == 4
    _assert_same_run(full, half)
    assert len(_final(full)["index"]) > 10  # a map, not an empty archive


@pytest.mark.evogym
def test_lost_generations_are_recomputed_and_metrics_not_duplicated(uninterrupted, tmp_path):
    """As after SIGKILL between checkpoints: generation 3 was logged but not checkpointed."""
    full, cfg = uninterrupted
    run = tmp_path / "killed"
    run_search("explore", run, cfg, stop_after=3, progress=False, plots=False)
    gens = [g for g, _ in list_checkpoints(run / "checkpoints")]
    assert gens == [2, 3]
    (run / "checkpoints" / "ckpt-00000003.npz").unlink()
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"generation": 4, "torn')  # a half-written line
    run_search("explore", run, resume=True, progress=False, plots=False)
    _assert_same_run(full, run)
    assert [r["generation"] for r in _metrics(run)] == [1, 2, 3, 4]


def test_ctrl_c_checkpoints_and_resume_continues(tmp_path, fake_eval, monkeypatch):
    import morphdistill.search.map_elites as me

    monkeypatch.setattr(me, "default_init_params", lambda kind: lambda rng: rng.normal(size=12))
    cfg = ExploreConfig(generations=6, checkpoint_every=4, **TINY)
    run_search("explore", tmp_path / "a", cfg, evaluate_fn=fake_eval, progress=False, plots=False)

    calls = {"n": 0}

    def interrupting(*args, **kw):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return fake_eval(*args, **kw)

    with pytest.raises(KeyboardInterrupt):
        run_search(
            "explore", tmp_path / "b", cfg, evaluate_fn=interrupting, progress=False, plots=False
        )
    # generation 2 completed (not a checkpoint multiple): Ctrl-C wrote it before exiting
    assert [g for g, _ in list_checkpoints(tmp_path / "b" / "checkpoints")] == [2]
    run_search(
        "explore", tmp_path / "b", resume=True, evaluate_fn=fake_eval, progress=False, plots=False
    )
    _assert_same_run(tmp_path / "a", tmp_path / "b")


def test_a_signal_while_recording_a_generation_waits_for_it(tmp_path, fake_eval, monkeypatch):
    """SIGINT between tell and the metrics line: the generation is still recorded whole."""
    import morphdistill.search.map_elites as me

    monkeypatch.setattr(me, "default_init_params", lambda kind: lambda rng: rng.normal(size=12))
    real_stats = me.MapElites.stats

    def stats_then_signal(self):
        if self.generation == 2:
            os.kill(os.getpid(), signal.SIGINT)  # arrives inside the critical section
        return real_stats(self)

    monkeypatch.setattr(me.MapElites, "stats", stats_then_signal)
    cfg = ExploreConfig(generations=6, checkpoint_every=4, **TINY)
    before = signal.getsignal(signal.SIGINT)  # SIG_IGN where the suite runs under nohup
    with pytest.raises(KeyboardInterrupt):
        run_search("explore", tmp_path / "r", cfg, evaluate_fn=fake_eval, progress=False)
    assert [r["generation"] for r in _metrics(tmp_path / "r")] == [1, 2]
    assert [g for g, _ in list_checkpoints(tmp_path / "r" / "checkpoints")] == [2]
    assert signal.getsignal(signal.SIGINT) is before  # handlers restored


def test_afpo_resume_equivalence(tmp_path, fake_eval, monkeypatch):
    import morphdistill.search.afpo as afpo

    monkeypatch.setattr(afpo, "default_init_params", lambda kind: lambda rng: rng.normal(size=12))
    cfg = EvolveConfig(
        generations=6, bodies=("biped", "worm"), population=5, checkpoint_every=1, **TINY
    )
    run_search("evolve", tmp_path / "a", cfg, evaluate_fn=fake_eval, progress=False, plots=False)
    run_search(
        "evolve",
        tmp_path / "b",
        cfg,
        evaluate_fn=fake_eval,
        progress=False,
        plots=False,
        stop_after=3,
    )
    run_search(
        "evolve", tmp_path / "b", resume=True, evaluate_fn=fake_eval, progress=False, plots=False
    )
    _assert_same_run(tmp_path / "a", tmp_path / "b", keys=("params", "fitness", "age", "ids"))


def test_resume_cannot_shrink_below_done(tmp_path, fake_eval, monkeypatch):
    import morphdistill.search.map_elites as me

    monkeypatch.setattr(me, "default_init_params", lambda kind: lambda rng: rng.normal(size=12))
    cfg = ExploreConfig(generations=3, checkpoint_every=1, **TINY)
    run = tmp_path / "r"
    run_search("explore", run, cfg, evaluate_fn=fake_eval, progress=False, plots=False)
    before = (run / "config.json").read_text()
    with pytest.raises(RunError, match="already run 3 generations; --generations 2"):
        run_search("explore", run, resume=True, generations=2, evaluate_fn=fake_eval)
    assert (run / "config.json").read_text() == before  # untouched
    res = run_search(
        "explore",
        run,
        resume=True,
        generations=5,
        evaluate_fn=fake_eval,
        progress=False,
        plots=False,
    )
    assert res.generation == 5
    assert json.loads((run / "config.json").read_text())["config"]["generations"] == 5


def test_new_run_refuses_an_existing_run(tmp_path, fake_eval, monkeypatch):
    import morphdistill.search.map_elites as me

    monkeypatch.setattr(me, "default_init_params", lambda kind: lambda rng: rng.normal(size=12))
    cfg = ExploreConfig(generations=1, **TINY)
    run_search("explore", tmp_path / "r", cfg, evaluate_fn=fake_eval, progress=False, plots=False)
    with pytest.raises(RunError, match="already holds a run; continue it with --resume"):
        run_search("explore", tmp_path / "r", cfg, evaluate_fn=fake_eval, progress=False)
    with pytest.raises(RunError, match="is a `explore` run"):
        run_search("evolve", tmp_path / "r", resume=True, evaluate_fn=fake_eval)


def test_corrupt_checkpoint_on_resume_falls_back_and_loses_nothing(
    tmp_path, fake_eval, monkeypatch, capsys
):
    import morphdistill.search.map_elites as me

    monkeypatch.setattr(me, "default_init_params", lambda kind: lambda rng: rng.normal(size=12))
    cfg = ExploreConfig(generations=6, checkpoint_every=2, **TINY)
    run_search("explore", tmp_path / "a", cfg, evaluate_fn=fake_eval, progress=False, plots=False)
    b = tmp_path / "b"
    run_search("explore", b, cfg, evaluate_fn=fake_eval, progress=False, plots=False, stop_after=4)
    newest = b / "checkpoints" / "ckpt-00000004.npz"
    newest.write_bytes(newest.read_bytes()[:1000])  # truncated, as by a full disk
    before = (b / "metrics.jsonl").read_text()
    run_search("explore", b, resume=True, evaluate_fn=fake_eval, progress=False, plots=False)
    text = (b / "log.txt").read_text()
    assert "checkpoint " + str(newest) + " is truncated or corrupt" in text
    assert "resumed from " + str(b / "checkpoints" / "ckpt-00000002.npz") in text
    assert (b / "checkpoints" / "ckpt-00000004.npz.corrupt").exists()  # kept, not deleted
    assert (b / "metrics.jsonl").read_text().startswith(before.split("\n")[0])
    _assert_same_run(tmp_path / "a", b)


# -- the command line, with the real simulator ----------------------------------------------

SMOKE = "--task walker --preset smoke --max-decisions 5 --no-progress".split()


@pytest.mark.evogym
def test_cli_explore_resume_show_export_plot(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["explore", *SMOKE, "--generations", "2", "--seed", "3", "--out", str(run)]) == 0
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["kind"] == "explore" and cfg["config"]["generations"] == 2
    assert cfg["seed"] == 3 and "numpy" in cfg["versions"]
    assert (run / "map.png").stat().st_size > 0 and (run / "fitness.png").stat().st_size > 0
    assert (run / "log.txt").read_text().count("checkpoint") >= 1
    # --resume with a larger --generations extends a finished run
    assert main(["explore", "--resume", str(run), "--generations", "3", "--no-progress"]) == 0
    assert [r["generation"] for r in _metrics(run)] == [1, 2, 3]
    rec = _metrics(run)[-1]
    want = {"coverage", "filled", "qd_score", "max_fitness", "mean_fitness", "evaluations"}
    assert want <= set(rec)
    capsys.readouterr()

    assert main(["archive", "show", str(run)]) == 0
    out = capsys.readouterr().out.splitlines()
    state = _final(run)
    assert len(out) == 2 + len(state["index"])  # summary, header, one line per elite
    assert "generation 3" in out[0] and "cell" in out[1] and "/" in out[2]

    assert main(["archive", "export", str(run), "--format", "csv"]) == 0
    lines = (run / "archive.csv").read_text().splitlines()
    assert lines[0] == "voxels,active,fitness,body" and len(lines) == 1 + len(state["index"])
    npz = tmp_path / "m.npz"
    assert main(["archive", "export", str(run), "--format", "npz", "-o", str(npz)]) == 0
    with np.load(npz) as z:
        assert z["params"].shape == (len(state["index"]), 7289)
        assert sorted(z["fitness"].tolist(), reverse=True) == z["fitness"].tolist()
    (run / "map.png").unlink()
    assert main(["archive", "plot", str(run)]) == 0
    assert (run / "map.png").exists()


@pytest.mark.evogym
def test_cli_evolve_joint_then_finetune(tmp_path, capsys):
    run = tmp_path / "ev"
    argv = ["evolve", *SMOKE, "--body", "biped", "--body", "worm", "--joint", "mean"]
    assert main([*argv, "--generations", "2", "--out", str(run)]) == 0
    recs = _metrics(run)
    assert [r["generation"] for r in recs] == [1, 2]
    # 16 initial, then 16 children + 1 newcomer, each on 2 bodies
    assert (recs[0]["evaluations"], recs[1]["evaluations"]) == (32, 32 + 34)
    capsys.readouterr()
    assert main(["archive", "show", str(run)]) == 0
    out = capsys.readouterr().out
    assert "biped, worm (joint mean)" in out and "population 16" in out
    best = run / "best_controller.npz"
    assert best.exists()

    tuned = tmp_path / "tuned"
    argv = ["evolve", *SMOKE, "--body", "triped", "--init-params", str(best), "--generations", "1"]
    assert main([*argv, "--out", str(tuned)]) == 0
    with np.load(best) as z:
        start = z["params"]
    assert np.all(_final(tuned)["params"] == start)  # every initial individual starts from it


@pytest.mark.full
@pytest.mark.evogym
@pytest.mark.slow
def test_sigkill_half_way_then_resume_matches_uninterrupted(tmp_path):
    # evogym: a generation takes about a second, so the kill lands mid-run
    # (the engine would finish the 8 generations between two polls).
    args = [
        "explore",
        *SMOKE,
        "--backend",
        "evogym",
        "--generations",
        "8",
        "--checkpoint-every",
        "2",
        "--seed",
        "5",
    ]
    assert main([*args, "--out", str(tmp_path / "full")]) == 0

    killed = tmp_path / "killed"
    entry = "import sys; from morphdistill.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.Popen(
        [sys.executable, "-c", entry, *args, "--out", str(killed)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    metrics = killed / "metrics.jsonl"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if metrics.exists() and len(metrics.read_text().splitlines()) >= 3:
            break
        time.sleep(0.05)
    assert proc.poll() is None, proc.stderr.read().decode()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = len(metrics.read_text().splitlines())
    assert 3 <= done < 8  # really killed before the end
    assert main(["explore", "--resume", str(killed), "--no-progress"]) == 0
    _assert_same_run(tmp_path / "full", killed)


# -- bad input: exit 2, one clear line -------------------------------------------------------

OUT = "--preset smoke --out {d}/x".split()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["explore", "--task", "swimmer", *OUT], "unknown task 'swimmer'"),
        (["evolve", "--body", "33/33", *OUT], "invalid body '33/33'"),
        (["evolve", "--body", "dragon", *OUT], "unknown body name 'dragon'"),
        (["evolve", "--body", "worm", "--init-params", "{d}/none.npz", *OUT], "not found"),
        (["explore", "--resume", "{d}/nothing"], "run folder .*nothing does not exist"),
        (["explore", "--resume", "{d}"], "is not a run folder"),
        (["explore", "--config", "{d}/bad.toml", *OUT], "bad TOML in"),
        (["explore", "--preset", "smoke"], "exactly one of --out RUN"),
        (["explore", "--resume", "{d}", "--task", "walker"], "drop --task"),
        (["archive", "show", "{d}/nothing"], "does not exist"),
    ],
)
def test_cli_errors_exit_2_with_one_line(tmp_path, capsys, argv, message):
    import re

    (tmp_path / "bad.toml").write_text("[[[")
    code = main([a.replace("{d}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err.strip()
    assert code == 2
    assert len(err.splitlines()) == 1 and re.search(message, err), err
    assert not (tmp_path / "x").exists()  # nothing written for a bad request


def test_cli_module_imports_nothing_heavy():
    code = (
        "import sys, morphdistill.search.cli; "
        "print([m for m in ('numpy', 'ribs', 'matplotlib', 'torch', 'evogym') if m in sys.modules])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
