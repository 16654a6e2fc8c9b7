"""Issue 12 remedies and issue 10 speed options of `distill`, end to end on real tiny runs:
teachers from evolve runs and the recordings store, every remedy option through `distill` and
`assess`, DAgger labels and resume, float32 against float64."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest

from morphdistill.cli import main
from morphdistill.controllers import load_controller, make_model
from morphdistill.distill.dataset import load_dataset

TINY = ["--preset", "smoke", "--episodes", "2", "--max-decisions", "5", "--steps", "30"]
EVOLVE = ["--preset", "smoke", "--generations", "2", "--max-decisions", "5", "--no-progress"]


@pytest.fixture(scope="module")
def evolve_runs(tmp_path_factory):
    """Two real AFPO runs: biped and worm."""
    root = tmp_path_factory.mktemp("evolve")
    runs = {}
    for body, seed in (("biped", 1), ("worm", 1)):
        out = root / f"{body}{seed}"
        assert (
            main(["evolve", *EVOLVE, "--body", body, "--seed", str(seed), "--out", str(out)]) == 0
        )
        runs[body, seed] = out
    return runs


@pytest.mark.evogym
def test_evolve_champions_teach_and_recordings_are_reused(evolve_runs, tmp_path):
    from morphdistill.bodies import resolve_body
    from morphdistill.search.archive_view import elites_table, load_run_state

    store = tmp_path / "rec"
    a, b = tmp_path / "a", tmp_path / "b"
    maps_a = ["--map", str(evolve_runs["biped", 1]), "--map", str(evolve_runs["worm", 1])]
    maps_b = ["--map", str(evolve_runs["worm", 1])]
    common = [*TINY, "--recordings", str(store), "--sampling", "per_teacher"]
    assert main(["distill", *maps_a, *common, "--out", str(a)]) == 0
    assert len(list(store.glob("*.npz"))) == 2
    assert main(["distill", *maps_b, *common, "--out", str(b)]) == 0
    assert len(list(store.glob("*.npz"))) == 2  # the worm champion was recorded once
    da, db = load_dataset(a / "dataset.h5"), load_dataset(b / "dataset.h5")
    doc = json.loads((a / "config.json").read_text())
    assert doc["map"] == [str(evolve_runs["biped", 1]), str(evolve_runs["worm", 1])]
    # each teacher is its run's champion (fittest of the newest checkpoint) on the run's body
    for run, body in ((evolve_runs["biped", 1], "biped"), (evolve_runs["worm", 1], "worm")):
        kind, cfg, state, _ = load_run_state(run)
        champ = elites_table(kind, cfg, state)["params"][0]
        t = [i for i in range(2) if np.array_equal(da.teachers.bodies[i], resolve_body(body))]
        assert len(t) == 1 and np.array_equal(da.teachers.params[t[0]], champ)

    def pairs_of(data, body):
        t = [i for i in range(len(data.teachers)) if np.array_equal(data.teachers.bodies[i], body)]
        obs = np.concatenate([data.obs_train, data.obs_val])
        who = np.concatenate([data.teacher_train, data.teacher_val])
        return np.sort(obs[who == t[0]], axis=0)

    worm = resolve_body("worm")
    assert np.array_equal(pairs_of(da, worm), pairs_of(db, worm))  # same champion, same pairs
    assert len(db.teachers) == 1
    assert main(["assess", str(a), "--runs", "2"]) == 0


REMEDY_OPTIONS = {
    "actuator-slot loss": ["--loss", "actuators"],
    "wider and deeper": ["--model", "global_fc_w64_d3"],
    "balanced teachers, float32": ["--sampling", "per_teacher", "--dtype", "float32"],
    "more episodes, longer": ["--episodes", "3", "--steps", "60"],
    "dagger": ["--dagger-iters", "1", "--loss", "actuators"],
    "transformer, batch split over 2 threads": [
        "--model", "global_tx", "--dtype", "float32", "--torch-threads", "2",
    ],
}  # fmt: skip


@pytest.mark.evogym
@pytest.mark.parametrize("name", list(REMEDY_OPTIONS))
def test_each_remedy_end_to_end(tiny_map, tmp_path, name):
    run = tmp_path / "r"
    argv = ["distill", "--map", str(tiny_map), "--teachers", "best:4", *TINY]
    argv += [*REMEDY_OPTIONS[name], "--config", str(_small_dagger(tmp_path)), "--out", str(run)]
    assert main(argv) == 0
    kind, params, meta = load_controller(run / "student.npz")
    doc = json.loads((run / "config.json").read_text())
    steps = doc["config"]["steps"] + doc["config"]["dagger_iters"] * doc["config"]["dagger_steps"]
    assert meta["steps"] == steps and np.isfinite(params).all()
    assert main(["assess", str(run), "--runs", "1"]) == 0  # usable by assess (and so evaluate)
    a = json.loads((run / "assessment.json").read_text())
    assert a["student"] == kind and len(a["bodies"]) == 4
    if name == "wider and deeper":
        assert kind == "global_fc_w64_d3"
    if name == "dagger":
        assert (run / "dagger" / "round-001.npz").is_file()
    if "--torch-threads" in REMEDY_OPTIONS[name]:
        assert kind == "global_tx" and doc["config"]["torch_threads"] == 2


def _small_dagger(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text("dagger_steps = 20\ndagger_episodes = 2\n")
    return path


@pytest.mark.evogym
def test_dagger_labels_are_the_teachers_outputs(tiny_map, tmp_path):
    import torch

    run = tmp_path / "dg"
    argv = ["distill", "--map", str(tiny_map), "--teachers", "best:3", *TINY, "--dagger-iters", "1"]
    assert main([*argv, "--config", str(_small_dagger(tmp_path)), "--out", str(run)]) == 0
    with np.load(run / "dagger" / "round-001.npz") as f:
        obs, act, who = f["obs"], f["act"], f["teacher"]
    data = load_dataset(run / "dataset.h5")
    assert len(obs) == 3 * 2 * 5 and set(who.tolist()) == {0, 1, 2}
    for t in range(3):  # the teacher's own torch network, noise-free, on the recorded states
        teacher = make_model("global_fc", data.teachers.params[t])
        with torch.no_grad():
            expect = teacher(torch.from_numpy(obs[who == t])).numpy()
        np.testing.assert_allclose(act[who == t], expect, rtol=0, atol=1e-12)
    # the states are the student's, not the recorded teacher episodes
    assert not any(np.isclose(obs[:1], data.obs_train).all(axis=1))


@pytest.mark.evogym
def test_dagger_resume_equals_uninterrupted(tiny_map, tmp_path):
    from morphdistill.distill.run import resume_distill

    cfg_file = tmp_path / "c.toml"
    cfg_file.write_text(
        "dagger_steps = 20\ndagger_episodes = 2\ncheckpoint_every = 10\nkeep_checkpoints = 20\n"
    )
    full = tmp_path / "full"
    argv = ["distill", "--map", str(tiny_map), "--teachers", "best:3", *TINY, "--dagger-iters", "2"]
    assert main([*argv, "--config", str(cfg_file), "--out", str(full)]) == 0
    final = load_controller(full / "student.npz")[1]
    metrics = [json.loads(x) for x in (full / "metrics.jsonl").read_text().splitlines()]

    # crash in round 2's training (after step 60), and crash before round 2's rollouts
    for keep_round, last in ((True, 60), (False, 50)):
        run = tmp_path / f"crash{last}"
        shutil.copytree(full, run)
        for p in (run / "checkpoints").iterdir():
            if int(p.stem.split("-")[1]) > last:
                p.unlink()
        if not keep_round:
            (run / "dagger" / "round-002.npz").unlink()
        (run / "student.npz").unlink()
        resume_distill(run)
        assert np.array_equal(load_controller(run / "student.npz")[1], final)
        again = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
        strip = [{k: v for k, v in m.items() if k != "wall_time"} for m in metrics]
        assert [{k: v for k, v in m.items() if k != "wall_time"} for m in again] == strip
        with (
            np.load(full / "dagger" / "round-002.npz") as f,
            np.load(run / "dagger" / "round-002.npz") as g,
        ):
            assert np.array_equal(f["obs"], g["obs"]) and np.array_equal(f["act"], g["act"])


@pytest.mark.evogym
def test_float32_student_is_no_worse_than_float64(tiny_map, tmp_path):
    """Non-inferiority on the same data and the same noise. Each (body, run) episode of the
    float32 student is paired with the float64 student's episode on the same body and noise
    stream (assess seeds both alike). float32 is no worse when a one-sided paired t-test rejects
    "float32 is worse by at least delta" (p < .05), delta being a tenth of the run-to-run
    standard deviation of the float64 student's returns (a difference far below what assess's
    rank-sum over 10 runs can see). A plain paired test would flag differences of 1e-6 in
    return, which these identical-noise pairs resolve. The same test must not clear an untrained
    student (so it can fail)."""
    from scipy import stats

    from morphdistill.distill.assess import assess
    from morphdistill.distill.run import fork_run, read_run, resume_distill

    f64 = tmp_path / "f64"
    argv = ["distill", "--map", str(tiny_map), "--preset", "smoke", "--max-decisions", "10"]
    argv += ["--teachers", "best:6"]
    assert main([*argv, "--episodes", "3", "--steps", "300", "--out", str(f64)]) == 0
    _, cfg = read_run(f64)
    fork_run(f64, tmp_path / "f32", dataclasses.replace(cfg, dtype="float32"))
    resume_distill(tmp_path / "f32")
    fork_run(f64, tmp_path / "raw", dataclasses.replace(cfg, steps=1))
    resume_distill(tmp_path / "raw")
    p64 = load_controller(f64 / "student.npz")[1]
    p32 = load_controller(tmp_path / "f32" / "student.npz")[1]
    assert not np.array_equal(p32, p64)  # float32 really trained in float32

    ret = {}
    for n in ("f64", "f32", "raw"):
        a = assess(tmp_path / n, runs=4)
        ret[n] = np.array([b["student_returns"] for b in a["bodies"]])
    delta = 0.1 * float(np.sqrt(np.mean(ret["f64"].var(axis=1, ddof=1))))
    assert delta > 0

    def non_inferior(name):
        diff = (ret[name] - ret["f64"]).ravel()
        return stats.ttest_1samp(diff + delta, 0.0, alternative="greater").pvalue

    assert non_inferior("f32") < 0.05
    assert non_inferior("raw") >= 0.05


def test_recipes_resolve_over_the_preset(tmp_path):
    from morphdistill.distill.config import DistillConfig, DistillConfigError, load_config, recipes

    assert recipes()["paper"] == {}
    assert load_config(DistillConfig, "paper", None, {"recipe": "paper"}) == dataclasses.replace(
        load_config(DistillConfig, "paper"), recipe="paper"
    )
    cfg = load_config(DistillConfig, "smoke", None, {"recipe": "dagger", "dagger_iters": 1})
    assert cfg.recipe == "dagger" and cfg.dagger_iters == 1 and cfg.steps == 200
    assert cfg.model == recipes()["dagger"]["model"]
    with pytest.raises(DistillConfigError, match="unknown recipe 'nope'"):
        load_config(DistillConfig, "paper", None, {"recipe": "nope"})
    argv = ["distill", "--map", str(tmp_path), "--recipe", "nope", "--out", str(tmp_path / "x")]
    assert main(argv) == 2
    assert not (tmp_path / "x").exists()


def test_students_trained_together_equal_students_trained_alone(tmp_path):
    """Two float32 students (one with the actuator-slot loss, one balanced) on one synthetic
    dataset, trained together, end where each trained alone ends (up to float rounding of the
    batched products), and each run folder is complete."""
    from distill_synthetic import synthetic_dataset

    from morphdistill.distill.config import DistillConfig, load_config
    from morphdistill.distill.run import CONFIG_FILE, KIND, fork_run
    from morphdistill.distill.together import train_together
    from morphdistill.distill.train import TrainError, train

    base = tmp_path / "base"
    base.mkdir()
    synthetic_dataset(base / "dataset.h5", n_teachers=4, pairs_each=200)
    cfg = load_config(
        DistillConfig, "smoke", overrides={"dtype": "float32", "steps": 60, "batch_size": 32}
    )
    doc = {
        "kind": KIND,
        "map": "synthetic",
        "task": "walker",
        "n_teachers": 4,
        "config": dataclasses.asdict(cfg),
        "versions": {},
    }
    (base / CONFIG_FILE).write_text(json.dumps(doc))
    cfgs = [
        dataclasses.replace(cfg, loss="actuators"),
        dataclasses.replace(cfg, sampling="per_teacher"),
    ]
    runs = [fork_run(base, tmp_path / f"t{i}", c) for i, c in enumerate(cfgs)]
    together = train_together(runs, cfgs)
    for i, c in enumerate(cfgs):
        alone = train(fork_run(base, tmp_path / f"a{i}", c), c)
        np.testing.assert_allclose(together[i].params, alone.params, rtol=0, atol=1e-5)
        assert load_controller(runs[i] / "student.npz")[2]["trained_together"] == 2
        assert (runs[i] / "metrics.jsonl").read_text().count("\n") == 3  # val_every 20
    assert not np.allclose(together[0].params, together[1].params)
    with pytest.raises(TrainError, match="share steps"):
        train_together(runs[:2], [cfg, dataclasses.replace(cfg, steps=61)])
