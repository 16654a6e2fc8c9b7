"""Remedies aimed at zero-shot control (`distill.augment`): morphological augmentation and DAgger
on the bodies between teachers, on real tiny runs; the unseen study's `--remedies` and its
held-out comparison."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest

from morphdistill import bodies as B
from morphdistill.cli import main
from morphdistill.controllers import load_controller
from morphdistill.distill.augment import (
    augment_path,
    body_keys,
    edits,
    neighbours,
)
from morphdistill.distill.run import trained_bodies

TINY = ["--preset", "smoke", "--episodes", "2", "--max-decisions", "5", "--steps", "30"]


def _one_edit_apart(body: np.ndarray, other: np.ndarray) -> bool:
    """Whether `other` is, up to translation, `body` with one voxel removed or added."""
    key = B.body_key(B.shift_bottom_left(other))
    return any(B.body_key(B.shift_bottom_left(e)) == key for e in edits(body))


def test_neighbours_are_valid_distinct_one_voxel_edits_of_their_source():
    src = np.array([B.named_body(n) for n in ("biped", "worm", "triped")])
    got, source = neighbours(src, 6, np.random.default_rng(0))
    again, source2 = neighbours(src, 6, np.random.default_rng(0))
    assert np.array_equal(got, again) and np.array_equal(source, source2)  # seeded
    assert len(got) == 18 and np.bincount(source).tolist() == [6, 6, 6]
    keys = [B.body_key(b) for b in got]
    assert len(set(keys)) == len(keys)  # distinct
    assert not set(keys) & body_keys(src)  # no teacher's body
    for b, s in zip(got, source, strict=True):
        assert B.is_valid(b, B.MIN_ACTUATORS)
        assert np.array_equal(b, B.shift_bottom_left(b))
        assert _one_edit_apart(src[s], b)
    # an excluded body is never drawn, and asking for more than exist gives them all once
    every, _ = neighbours(src[:1], 1000, np.random.default_rng(1))
    assert 0 < len(every) < 100
    ex = {B.body_key(every[0])}
    fewer, _ = neighbours(src[:1], 1000, np.random.default_rng(1), exclude=ex)
    assert len(fewer) == len(every) - 1 and B.body_key(every[0]) not in body_keys(fewer)


def _config(tmp_path, text: str):
    path = tmp_path / "c.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.evogym
def test_augmented_student_trains_on_the_neighbours_and_resumes_to_the_same(tiny_map, tmp_path):
    from morphdistill.distill.dataset import load_dataset, load_teachers
    from morphdistill.distill.run import resume_distill
    from morphdistill.distill.train import training_pairs

    cfg = "augment = 3\naugment_episodes = 2\ncheckpoint_every = 10\nkeep_checkpoints = 20\n"
    full = tmp_path / "full"
    argv = ["distill", "--map", str(tiny_map), "--teachers", "best:3", *TINY]
    assert main([*argv, "--config", _config(tmp_path, cfg), "--out", str(full)]) == 0
    teachers = load_teachers(full / "dataset.h5")
    with np.load(augment_path(full)) as f:
        aug = {k: f[k] for k in f.files}
    # each neighbour is a one-voxel edit of the teacher whose controller drove it
    body_source = {}
    for m, t in zip(aug["body"], aug["teacher"], strict=True):
        assert body_source.setdefault(int(m), int(t)) == int(t)
    assert len(body_source) == len(aug["bodies"]) <= 9
    for m, t in body_source.items():
        assert _one_edit_apart(teachers.bodies[t], aug["bodies"][m])
    assert aug["returns"].shape == (len(aug["bodies"]), 2)
    # two episodes of five decisions per neighbour, numbered per episode
    assert len(aug["obs"]) == 10 * len(aug["bodies"]) and aug["step"].max() == 4
    # the student trained on the teachers' pairs and then the neighbours'
    data = load_dataset(full / "dataset.h5")
    _, obs, act, who = training_pairs(full, [augment_path(full)])
    assert len(obs) == len(data.obs_train) + len(aug["obs"])
    assert np.array_equal(obs[len(data.obs_train) :], aug["obs"])
    assert np.array_equal(act[len(data.obs_train) :], aug["act"])
    assert np.array_equal(who[len(data.obs_train) :], aug["teacher"])
    assert trained_bodies(full) == body_keys(teachers.bodies) | body_keys(aug["bodies"])

    # a crash before the neighbours were recorded, and one in training: the same student
    final = load_controller(full / "student.npz")[1]
    for lose_augment, last in ((True, 0), (False, 20)):
        run = tmp_path / f"crash{last}"
        shutil.copytree(full, run)
        for p in (run / "checkpoints").iterdir():
            if int(p.stem.split("-")[1]) > last:
                p.unlink()
        if lose_augment:
            augment_path(run).unlink()
        (run / "student.npz").unlink()
        resume_distill(run)
        assert np.array_equal(load_controller(run / "student.npz")[1], final)
        with np.load(augment_path(run)) as g:
            assert all(np.array_equal(aug[k], g[k]) for k in aug)


@pytest.mark.evogym
def test_dagger_between_teachers_labels_with_the_closest_teacher(tiny_map, tmp_path):
    from morphdistill.controllers import global_fc_forward
    from morphdistill.distill.dataset import load_teachers

    cfg = (
        "dagger_iters = 1\ndagger_steps = 10\ndagger_episodes = 1\n"
        'dagger_bodies = "between"\ndagger_pairs = 3\n'
    )
    run = tmp_path / "run"
    argv = ["distill", "--map", str(tiny_map), "--teachers", "best:4", *TINY]
    assert main([*argv, "--config", _config(tmp_path, cfg), "--out", str(run)]) == 0
    teachers = load_teachers(run / "dataset.h5")
    with np.load(run / "dagger" / "round-001.npz") as f:
        r = {k: f[k] for k in f.files}
    assert len(r["bodies"]) > 0
    assert not body_keys(r["bodies"]) & body_keys(teachers.bodies)  # no teacher's body
    flat = np.array([B.shift_bottom_left(b) for b in teachers.bodies]).reshape(len(teachers), -1)
    for m, body in enumerate(r["bodies"]):
        rows = r["body"] == m
        labeller = set(r["teacher"][rows].tolist())
        assert len(labeller) == 1
        t = labeller.pop()
        dist = (flat != body.reshape(1, -1)).sum(axis=1)
        assert dist[t] == dist.min()  # the closest teacher (ties: the fitter)
        assert teachers.fitness[t] == teachers.fitness[dist == dist.min()].max()
    want = global_fc_forward(teachers.params[r["teacher"]], r["obs"])
    assert np.array_equal(r["act"], want)  # the closest teacher's noise-free action


def test_remedies_option_adds_known_recipes_and_rejects_unknown_ones(tmp_path, capsys):
    from morphdistill.experiments.framework import StudyError, load_settings, with_remedies

    base = load_settings("laptop")
    got = with_remedies(base, ["augment", "wider"])
    for section in ("unseen", "scaling"):
        assert got[section]["remedies"]["augment"] == {"recipe": "augment"}
        assert got[section]["remedies"]["wider"] == base[section]["remedies"]["wider"]
    assert with_remedies(base, []) == base
    with pytest.raises(StudyError, match="unknown recipe"):
        with_remedies(base, ["nonesuch"])
    with pytest.raises(StudyError, match="paper is the recipe"):
        with_remedies(base, ["paper"])
    rc = main(["study", "unseen", "--remedies", "nonesuch", "--out", str(tmp_path / "u")])
    assert rc == 2 and "unknown recipe" in capsys.readouterr().err
    assert not (tmp_path / "u").exists()


@pytest.mark.evogym
def test_unseen_study_compares_a_remedy_on_the_bodies_it_never_trained_on(tmp_path):
    run = tmp_path / "u"
    assert (
        main(["study", "unseen", "--preset", "smoke", "--remedies", "augment", "--out", str(run)])
        == 0
    )
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["settings"]["unseen"]["remedies"]["augment"] == {"recipe": "augment"}
    with open(run / "tables" / "unseen_summary.csv") as fh:
        rows = {r["model"]: r for r in csv.DictReader(fh)}
    assert "global_fc+augment" in rows
    test = [B.body_key(B.parse_body(b["body"])) for b in _bodies(run)]
    seen = trained_bodies(run / "students" / "full_global_fc_augment")
    held = [k not in seen for k in test]
    tagged = [m for m in rows if "held out of augment" in m]
    if all(held):
        assert tagged == []
    else:  # both students on the same held-out bodies
        assert len(tagged) == 2
        assert all(int(rows[m]["n"]) == sum(held) for m in tagged)


def _bodies(run):
    return json.loads((run / "data" / "bodies.json").read_text())["bodies"]
