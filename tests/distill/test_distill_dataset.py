"""Datasets: recording with the real evogym, split, determinism, HDF5 round trip, student views."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from distill_synthetic import synthetic_dataset, synthetic_obs

from morphdistill.bodies import random_body
from morphdistill.distill.dataset import (
    FORMAT,
    DatasetError,
    StudentData,
    active_mask,
    build_dataset,
    collect,
    load_dataset,
    load_teachers,
    local_views,
    modular_rows,
    split,
    to_tokens,
)
from morphdistill.distill.teachers import select_teachers
from morphdistill.sim.observation import active_cells, global_to_local, global_to_tokens


@pytest.fixture
def bodies_obs():
    rng = np.random.default_rng(5)
    bodies = np.stack([random_body(rng) for _ in range(12)])
    return bodies, synthetic_obs(bodies, rng)


def test_split_is_a_seeded_80_20_partition():
    a_tr, a_va = split(1001, 0.8, np.random.default_rng(1))
    b_tr, b_va = split(1001, 0.8, np.random.default_rng(1))
    c_tr, _ = split(1001, 0.8, np.random.default_rng(2))
    assert len(a_tr) == 800 and len(a_va) == 201  # floor(0.8 * 1001)
    assert np.array_equal(np.sort(np.concatenate([a_tr, a_va])), np.arange(1001))
    assert np.array_equal(a_tr, b_tr) and np.array_equal(a_va, b_va)
    assert not np.array_equal(a_tr, c_tr)
    assert not np.array_equal(a_tr, np.sort(a_tr))  # shuffled, not a prefix


def test_tokens_agree_with_global_to_tokens(bodies_obs):
    _, obs = bodies_obs
    tok = to_tokens(obs)
    assert tok.shape == (12, 25, 9)
    assert np.array_equal(tok, global_to_tokens(obs))


def test_modular_rows_agree_with_global_to_local(bodies_obs):
    bodies, obs = bodies_obs
    act = np.random.default_rng(0).uniform(0.6, 1.6, size=(len(obs), 25))
    x, y = modular_rows(obs, act)
    want_x, want_y = [], []
    for b in range(len(obs)):
        cells = active_cells(bodies[b])  # the noisy one-hot finds exactly the actuators
        assert np.array_equal(np.flatnonzero(active_mask(obs[b : b + 1])[0]), cells)
        want_x.append(global_to_local(obs[b], cells))
        want_y.append(act[b, cells][:, None])
    assert x.shape[1] == 73 and y.shape[1] == 1
    assert np.array_equal(x, np.concatenate(want_x))
    assert np.array_equal(y, np.concatenate(want_y))
    # one neighbourhood by hand: a corner cell sees 5 out-of-bounds (noise-free empty) cells
    one = local_views(obs[:1], np.array([0]))[0]
    grid = one[:72].reshape(9, 8)
    for k in (0, 1, 2, 3, 6):
        assert np.array_equal(grid[k], [1, 0, 0, 0, 0, 0, 0, 0])
    assert np.array_equal(grid[4], obs[0, 0:8]) and one[72] == obs[0, 200]


def test_student_views_shapes_and_row_sampling(bodies_obs):
    bodies, obs = bodies_obs
    act = np.random.default_rng(1).uniform(0.6, 1.6, size=(len(obs), 25))
    n_rows = sum(len(active_cells(b)) for b in bodies)
    fc, tx, mod = (StudentData(k, obs, act) for k in ("global_fc", "global_tx", "modular_fc"))
    assert len(fc) == len(tx) == 12 and len(mod) == n_rows
    idx = np.array([3, 0, 3])
    assert fc.batch(idx)[0].shape == (3, 201) and fc.batch(idx)[1].shape == (3, 25)
    assert np.array_equal(tx.batch(idx)[0], global_to_tokens(obs[idx]))
    all_x, all_y = modular_rows(obs, act)
    x, y = mod.batch(np.array([n_rows - 1, 0, 5]))
    assert np.array_equal(x, all_x[[n_rows - 1, 0, 5]]) and np.array_equal(y, all_y[[-1, 0, 5]])


def test_hdf5_round_trip(tmp_path):
    path = tmp_path / "d.h5"
    rec, teachers, tr, va = synthetic_dataset(path, n_teachers=3, pairs_each=50)
    d = load_dataset(path)
    assert np.array_equal(d.obs_train, rec.obs[tr]) and np.array_equal(d.act_val, rec.act[va])
    assert np.array_equal(d.teacher_train, rec.teacher[tr])
    assert d.obs_train.dtype == np.float64 and d.obs_train.shape == (120, 201)
    assert np.array_equal(d.teachers.bodies, teachers.bodies)
    assert np.array_equal(d.teachers.params, teachers.params)
    assert d.attrs["format"] == FORMAT and d.attrs["task"] == "walker"
    assert np.array_equal(load_teachers(path).cells, teachers.cells)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp file left
    with pytest.raises(DatasetError, match="not found"):
        load_dataset(tmp_path / "missing.h5")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f.attrs["format"] = "something else"
    with pytest.raises(DatasetError, match="is not a"):
        load_dataset(tmp_path / "other.h5")


@pytest.mark.evogym
def test_collect_real_teachers_matches_evaluate_and_is_deterministic(tiny_map, tmp_path):
    from morphdistill.evaluation import evaluate

    teachers = select_teachers(tiny_map, "best:3")
    kw = dict(episodes=2, seed=4, max_decisions=5, block=2)
    rec = collect("walker", teachers, **kw)
    assert rec.obs.shape == (3 * 2 * 5, 201) and rec.act.shape == (30, 25)
    assert rec.teacher.tolist() == [t for t in range(3) for _ in range(10)]
    assert rec.step.tolist() == list(range(5)) * 6
    # block 1 (teacher 2) is evaluate's own recording with that block's seed
    res = evaluate(
        "walker",
        teachers.bodies[2:],
        teachers.params[2:],
        repeats=2,
        seed=np.random.SeedSequence(4, spawn_key=(1, 1)),
        record=True,
        max_decisions=5,
    )
    assert np.array_equal(rec.obs[20:25], res.transitions[0][0][0])
    assert np.array_equal(rec.act[25:30], res.transitions[0][1][1])
    assert np.array_equal(rec.returns[2], res.returns[0])
    again = collect("walker", teachers, **kw)
    assert np.array_equal(rec.obs, again.obs) and np.array_equal(rec.act, again.act)
    # the file: every pair once, 80/20, same seed -> same file contents
    a = load_dataset(build_dataset(tmp_path / "a.h5", "walker", teachers, **kw))
    b = load_dataset(build_dataset(tmp_path / "b.h5", "walker", teachers, **kw))
    assert len(a.obs_train) == 24 and len(a.obs_val) == 6
    both = np.concatenate([a.obs_train, a.obs_val])
    assert np.array_equal(both[np.lexsort(both.T)], rec.obs[np.lexsort(rec.obs.T)])
    assert np.array_equal(a.obs_train, b.obs_train) and np.array_equal(a.act_val, b.act_val)
    assert a.attrs["spec"] == "best:3" and a.teacher_returns.shape == (3, 2)


@pytest.mark.evogym
def test_collect_does_not_depend_on_the_executor(tiny_map):
    from morphdistill.evaluation.executors import make_executor

    teachers = select_teachers(tiny_map, "best:4")
    kw = dict(episodes=2, seed=9, max_decisions=4, block=3)
    serial = collect("walker", teachers, **kw)
    with make_executor("process", workers=2) as ex:
        pooled = collect("walker", teachers, executor=ex, **kw)
    assert np.array_equal(serial.obs, pooled.obs) and np.array_equal(serial.act, pooled.act)
    assert np.array_equal(serial.teacher, pooled.teacher)
