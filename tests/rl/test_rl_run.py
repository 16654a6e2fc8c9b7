"""TD3 runs end to end: per-body curves, the actor file, checkpoints, resume, bad input."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stdout
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from morphdistill.bodies import parse_body
from morphdistill.cli import main
from morphdistill.controllers import load_controller
from morphdistill.evaluation import evaluate
from morphdistill.fileio import read_jsonl
from morphdistill.rl import list_checkpoints, read_curves, resume_td3


def _rows(run: Path) -> list[dict]:
    return [
        {k: v for k, v in r.items() if k != "wall_time"} for r in read_jsonl(run / "metrics.jsonl")
    ]


def test_smoke_run_writes_curves_for_both_bodies_and_a_checkpoint(joint_run):
    doc = json.loads((joint_run / "config.json").read_text())
    assert doc["kind"] == "td3" and doc["bodies"] == ["biped", "worm"]
    assert doc["config"]["steps"] == 200 and doc["versions"]["stable-baselines3"] != "not installed"
    rows = _rows(joint_run)
    assert [(r["step"], r["body"]) for r in rows] == [
        (s, b) for s in (0, 100, 200) for b in ("biped", "worm")
    ]
    for r in rows:
        assert len(r["returns"]) == 2 and r["error"] is None
        assert r["fitness"] == pytest.approx(np.mean(r["returns"]), abs=1e-12)
        assert r["body_steps"] == r["step"] // 2
    # Learning started after 60 transitions: one gradient step per transition from then on.
    assert [r["gradient_steps"] for r in rows[::2]] == [0, 40, 140]
    assert all(r["train_episodes"] > 0 for r in rows[2:])  # 5-decision episodes finished
    curves = read_curves(joint_run)
    assert set(curves) == {"biped", "worm"}
    assert curves["worm"][0].tolist() == [0, 100, 200]
    assert [s for s, _ in list_checkpoints(joint_run)] == [100, 200]
    assert (joint_run / "curves.png").stat().st_size > 0
    kind, _, meta = load_controller(joint_run / "actor.npz")
    assert kind == "global_fc" and meta["step"] == 200 and meta["source"] == "td3"


def test_a_per_body_budget_is_the_total_budget_times_the_bodies(joint_run, td3_args, tmp_path):
    # per body: 100 transitions, evaluations every 50, learning from 30 on, on 2 bodies = the
    # joint run's 200 / 100 / 60 over both bodies together, transition for transition
    args = td3_args(100, tmp_path)
    (tmp_path / "tiny.toml").write_text('[td3]\neval_episodes = 2\nbudget = "per_body"\n')
    args[args.index("--eval-every") + 1] = "50"
    args[args.index("--learning-starts") + 1] = "30"
    run = tmp_path / "per_body"
    assert main(["train-td3", *args, "--out", str(run)]) == 0
    assert _rows(run) == _rows(joint_run)
    doc = json.loads((run / "config.json").read_text())
    assert doc["config"]["budget"] == "per_body" and doc["config"]["steps"] == 100


def test_saved_actor_gives_the_in_training_evaluation(joint_run):
    # Through the standard path (evaluate --controller), with the row's seed: the same returns.
    last = [r for r in _rows(joint_run) if r["step"] == 200]
    _, params, _ = load_controller(joint_run / "actor.npz")
    for r in last:
        res = evaluate(
            "walker",
            [parse_body(r["body_text"])],
            params[None],
            repeats=2,
            seed=r["eval_seed"],
            max_decisions=5,
        )
        assert res.returns[0].tolist() == r["returns"]
    r = last[1]
    buf = io.StringIO()
    with redirect_stdout(buf):
        code = main(
            [
                "evaluate",
                "--body",
                r["body"],
                "--controller",
                str(joint_run / "actor.npz"),
                "--repeats",
                "2",
                "--seed",
                str(r["eval_seed"]),
                "--max-decisions",
                "5",
                "--json",
            ]
        )
    assert code == 0
    assert json.loads(buf.getvalue())["results"][0]["returns"] == r["returns"]


def test_resume_continues_the_run_bit_for_bit(joint_run, tmp_path, td3_args):
    # Stopped at 100 and resumed to 200 in a fresh SB3 model (model, replay buffer, random
    # generators and the episodes in progress come from the checkpoint) = the uninterrupted run.
    run = tmp_path / "part"
    assert main(["train-td3", *td3_args(100, tmp_path), "--out", str(run)]) == 0
    assert [r["step"] for r in _rows(run)] == [0, 0, 100, 100]
    assert [s for s, _ in list_checkpoints(run)] == [100]
    # What a crash leaves behind: rows appended past the newest checkpoint, a half-written
    # checkpoint folder. Resume must drop the rows (no duplicates) and ignore the folder.
    stale = {**_rows(run)[-1], "step": 200, "fitness": 999.0}
    with open(run / "metrics.jsonl", "a") as f:
        f.write(json.dumps(stale) + "\n")
    (run / "checkpoints" / ".tmp-ckpt-0000000200-1").mkdir()
    res = resume_td3(run, steps=200)
    assert res.step == 200
    assert _rows(run) == _rows(joint_run)
    a = load_controller(run / "actor.npz")[1]
    np.testing.assert_array_equal(a, load_controller(joint_run / "actor.npz")[1])
    assert "resumed from ckpt-0000000100" in (run / "log.txt").read_text()
    assert [s for s, _ in list_checkpoints(run)] == [100, 200]
    # A finished run resumed again: nothing to do, nothing changes.
    assert main(["train-td3", "--resume", str(run), "--no-progress"]) == 0
    assert _rows(run) == _rows(joint_run)


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--body", "nosuchbody"], "invalid body"),
        (["--body", "biped", "--body", "biped"], "given twice"),
        (["--body", "biped", "--steps", "0"], "--steps"),
        (["--body", "biped", "--task", "swim"], "unknown task"),
        (["--body", "biped", "--preset", "huge"], "--preset"),
        (["--body", "biped", "--backend", "bullet"], "--backend"),
        (["--body", "biped", "--seed", "-1"], "--seed"),
        ([], "--body"),
    ],
)
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, extra, message):
    out = tmp_path / "run"
    assert main(["train-td3", *extra, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
    assert not out.exists()


def test_bad_resume_exits_2(joint_run, tmp_path, capsys):
    assert main(["train-td3", "--resume", str(tmp_path / "none")]) == 2
    assert main(["train-td3", "--resume", str(joint_run), "--body", "worm"]) == 2
    assert "--resume continues from the run's own config" in capsys.readouterr().err
    assert main(["train-td3", "--resume", str(joint_run), "--steps", "50"]) == 2
    assert "cannot shrink" in capsys.readouterr().err
    assert main(["train-td3", "--body", "worm", "--out", str(joint_run)]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main(["train-td3", "--body", "worm", "--out", "a", "--resume", "b"]) == 2
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    assert main(["train-td3", "--body", "worm", "--out", str(tmp_path / "busy")]) == 2
    assert "holds other files" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "busy").iterdir()) == ["notes.txt"]


@pytest.mark.evogym
def test_resume_on_evogym_continues_the_curve(tmp_path):
    # evogym's C++ episodes in progress cannot be checkpointed: the resumed run starts new
    # episodes, and the curve continues (no duplicated or missing rows, the step counter right).
    run = tmp_path / "evo"
    args = ["--body", "worm", "--preset", "smoke", "--max-decisions", "3", "--eval-every", "20"]
    args += ["--learning-starts", "10", "--backend", "evogym", "--no-progress"]
    assert main(["train-td3", *args, "--steps", "20", "--out", str(run)]) == 0
    res = resume_td3(run, steps=40)
    assert res.step == 40
    assert [r["step"] for r in _rows(run)] == [0, 20, 40]
    assert "episodes in progress restarted" in (run / "log.txt").read_text()
