"""Issue 21: a student checkpoint that does not load, or loads with tensors of the wrong shape or
NaN / infinite values, is named and renamed *.corrupt; the resume continues from the previous
checkpoint and ends bit for bit where an uninterrupted run ends."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import torch
from distill_synthetic import synthetic_dataset

from morphdistill.controllers import load_controller
from morphdistill.distill.config import DistillConfig
from morphdistill.distill.train import TrainError, checkpoint_path, train


def _cfg() -> DistillConfig:
    return DistillConfig(
        steps=20, batch_size=32, val_every=10, val_samples=0, checkpoint_every=10, seed=2
    )


def _run(tmp_path, name):
    run = tmp_path / name
    run.mkdir()
    synthetic_dataset(run / "dataset.h5", seed=0)
    train(run, _cfg())
    return run


def _damage(path, how: str) -> None:
    if how == "does not load":
        path.write_bytes(b"PK\x03\x04" + bytes(range(256)) * 4)
        return
    state = torch.load(path, weights_only=True)
    first = next(iter(state["model"]))
    if how == "wrong shape":
        state["model"][first] = state["model"][first][:-1]
    elif how == "nan weight":
        state["model"][first].view(-1)[3] = float("nan")
    else:  # an infinite Adam moment
        moments = next(iter(state["optimizer"]["state"].values()))
        moments["exp_avg_sq"].view(-1)[0] = float("inf")
    torch.save(state, path)


@pytest.mark.parametrize("how", ["does not load", "wrong shape", "nan weight", "inf moment"])
def test_a_bad_student_checkpoint_resumes_from_the_previous_one(tmp_path, caplog, how):
    ref = _run(tmp_path, "ref")
    run = _run(tmp_path, "run")
    newest = checkpoint_path(run, 20)
    _damage(newest, how)
    with caplog.at_level(logging.WARNING, logger="morphdistill.distill"):
        res = train(run, _cfg(), resume=True)
    said = "is truncated or corrupt" if how == "does not load" else "does not fit this run"
    assert f"checkpoint {newest} {said}" in caplog.text
    assert "falling back to the previous checkpoint" in caplog.text
    assert newest.with_name(newest.name + ".corrupt").exists()  # kept for inspection
    assert res.step == 20 and newest.exists()  # recomputed from step 10 ...
    a, b = (torch.load(checkpoint_path(r, 20), weights_only=True) for r in (ref, run))
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k  # ... bit for bit
    assert a["rng"] == b["rng"]
    np.testing.assert_array_equal(
        load_controller(ref / "student.npz")[1], load_controller(run / "student.npz")[1]
    )


def test_no_good_checkpoint_is_one_error_naming_each(tmp_path):
    run = _run(tmp_path, "run")
    for step in (10, 20):
        _damage(checkpoint_path(run, step), "nan weight")
    with pytest.raises(
        TrainError,
        match=r"no readable checkpoint: .*ckpt-000000020\.pt.*"
        r"ckpt-000000010\.pt.*start over from step 0",
    ):
        train(run, _cfg(), resume=True)
    res = train(run, _cfg(), resume=True)  # both were renamed: it starts over
    assert res.step == 20
