"""A student trained from arrays in memory (`train_student`) equals the run-folder one."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from distill_synthetic import synthetic_dataset

from morphdistill.distill.config import DistillConfig
from morphdistill.distill.dataset import (
    _split_indices,
    load_dataset,
    split_pairs,
    write_dataset,
)
from morphdistill.distill.train import train, train_student

CFG = DistillConfig(steps=40, val_every=20, checkpoint_every=20, batch_size=32, seed=3)


@pytest.mark.parametrize(
    "cfg",
    [CFG, dataclasses.replace(CFG, model="modular_fc", dtype="float32")],
    ids=["global_fc-float64", "modular_fc-float32"],
)
def test_in_memory_equals_the_run_folder(tmp_path, cfg):
    synthetic_dataset(tmp_path / "dataset.h5")
    on_disk = train(tmp_path, cfg)
    in_memory = train_student(cfg, load_dataset(tmp_path / "dataset.h5"))
    assert in_memory.student is None and on_disk.student.is_file()
    assert in_memory.step == on_disk.step == cfg.steps
    np.testing.assert_array_equal(in_memory.params, on_disk.params)
    assert in_memory.val_loss == on_disk.val_loss


def test_train_student_writes_nothing(tmp_path, monkeypatch):
    synthetic_dataset(tmp_path / "dataset.h5")
    data = load_dataset(tmp_path / "dataset.h5")
    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    train_student(CFG, data)
    assert list(work.iterdir()) == []


def test_split_pairs_is_the_split_build_dataset_writes(tmp_path):
    rec, teachers, _, _ = synthetic_dataset(tmp_path / "unused.h5")
    train_idx, val_idx = _split_indices(len(rec.obs), 7, 0.8)
    write_dataset(tmp_path / "d.h5", rec, teachers, train_idx, val_idx, {"seed": 7})
    disk = load_dataset(tmp_path / "d.h5")
    mem = split_pairs(rec, teachers, seed=7)
    for name in ("obs_train", "act_train", "teacher_train", "obs_val", "act_val", "teacher_val"):
        np.testing.assert_array_equal(getattr(mem, name), getattr(disk, name), err_msg=name)
    np.testing.assert_array_equal(mem.teacher_returns, disk.teacher_returns)
    # and a student trained on either is the same student
    a = train_student(CFG, mem)
    b = train_student(CFG, disk)
    np.testing.assert_array_equal(a.params, b.params)


def test_too_few_pairs_to_split_is_one_clear_error(tmp_path):
    from morphdistill.distill.dataset import DatasetError

    rec, teachers, _, _ = synthetic_dataset(tmp_path / "x.h5", n_teachers=1, pairs_each=1)
    with pytest.raises(DatasetError, match="too few to split"):
        split_pairs(rec, teachers, seed=0)
