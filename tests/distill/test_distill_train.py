"""Student training on synthetic datasets: the loss falls for every model; resume is bit-exact."""

from __future__ import annotations

import dataclasses
import json
import logging

import numpy as np
import pytest
import torch
from distill_synthetic import synthetic_dataset

from morphdistill.controllers import load_controller, make_model
from morphdistill.distill.config import DistillConfig
from morphdistill.distill.dataset import StudentData, load_dataset
from morphdistill.distill.train import (
    TrainError,
    checkpoint_path,
    mse_over,
    train,
    validation_subset,
)


def _run(tmp_path, name="run"):
    run = tmp_path / name
    run.mkdir()
    synthetic_dataset(run / "dataset.h5", seed=0)
    return run


def _metrics(run):
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    for r in rows:
        r.pop("wall_time")
    return rows


@pytest.mark.parametrize(
    ("model", "steps", "batch"),
    [("global_fc", 400, 128), ("modular_fc", 160, 128), ("global_tx", 40, 32)],
)
def test_training_reduces_validation_loss(tmp_path, model, steps, batch):
    run = _run(tmp_path)
    cfg = DistillConfig(
        model=model, steps=steps, batch_size=batch, val_every=steps // 4, val_samples=0, seed=1
    )
    data = load_dataset(run / "dataset.h5")
    val = StudentData(model, data.obs_val, data.act_val)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(1)
        initial = mse_over(make_model(model), val)  # the student before its first step

    res = train(run, cfg)

    assert res.step == steps
    assert res.val_loss < 0.5 * initial, (initial, res.val_loss)
    rows = _metrics(run)
    assert [r["step"] for r in rows] == [steps // 4 * k for k in range(1, 5)]
    assert rows[-1]["val_loss"] == res.val_loss
    kind, params, meta = load_controller(run / "student.npz")
    assert kind == model and np.array_equal(params, res.params)
    assert mse_over(make_model(model, params), val) == pytest.approx(res.val_loss, rel=1e-12)
    assert meta["steps"] == steps and (run / "loss.png").stat().st_size > 0


def test_validation_subset_is_fixed_and_seeded():
    a = validation_subset(1000, 100, seed=3)
    assert len(np.unique(a)) == 100 and np.array_equal(a, validation_subset(1000, 100, seed=3))
    assert not np.array_equal(a, validation_subset(1000, 100, seed=4))
    assert np.array_equal(validation_subset(50, 100, seed=3), np.arange(50))
    assert np.array_equal(validation_subset(50, 0, seed=3), np.arange(50))


def _cfg(**kw):
    base = dict(
        model="global_fc",
        steps=30,
        batch_size=64,
        val_every=4,  # not a divisor of checkpoint_every: the loss accumulator is checkpointed
        checkpoint_every=10,
        keep_checkpoints=5,
        val_samples=64,
        seed=2,
    )
    return DistillConfig(**{**base, **kw})


def _assert_same_training(a, b):
    sa = torch.load(checkpoint_path(a, 30), weights_only=True)
    sb = torch.load(checkpoint_path(b, 30), weights_only=True)
    for k, v in sa["model"].items():
        assert torch.equal(v, sb["model"][k]), k  # bit for bit
    for i, st in sa["optimizer"]["state"].items():
        for k, v in st.items():
            assert torch.equal(v, sb["optimizer"]["state"][i][k]), (i, k)
    assert sa["rng"] == sb["rng"]
    assert _metrics(a) == _metrics(b)
    assert np.array_equal(
        load_controller(a / "student.npz")[1], load_controller(b / "student.npz")[1]
    )


def test_resume_after_a_crash_is_bit_exact(tmp_path):
    full = _run(tmp_path, "full")
    ref = train(full, _cfg())

    part = _run(tmp_path, "part")
    train(part, _cfg(steps=17))  # checkpoints at 10 and 17 (the last step)
    checkpoint_path(part, 17).unlink()  # as if killed after step 17, before that checkpoint
    assert _metrics(part)[-1]["step"] == 17  # metrics past the checkpoint exist ...
    res = train(part, _cfg(), resume=True)  # ... and are dropped and recomputed from step 10

    assert res.step == 30 and np.array_equal(res.params, ref.params)
    _assert_same_training(full, part)
    with pytest.raises(TrainError, match="cannot shrink"):
        train(part, _cfg(steps=20), resume=True)


def test_corrupt_checkpoint_falls_back_to_the_previous_one(tmp_path, caplog):
    a = _run(tmp_path, "a")
    train(a, _cfg())
    b = _run(tmp_path, "b")
    train(b, _cfg())
    newest = checkpoint_path(b, 30)
    newest.write_bytes(newest.read_bytes()[:100])  # truncated
    with caplog.at_level(logging.WARNING, logger="morphdistill.distill"):
        res = train(b, _cfg(), resume=True)
    assert "ckpt-000000030.pt is truncated or corrupt" in caplog.text
    assert newest.with_name(newest.name + ".corrupt").exists()  # kept for inspection
    assert res.step == 30
    _assert_same_training(a, b)  # recomputed from step 20 to the same end


def test_resume_a_finished_run_changes_nothing(tmp_path):
    run = _run(tmp_path)
    first = train(run, _cfg(steps=10))
    again = train(run, dataclasses.replace(_cfg(steps=10)), resume=True)
    assert again.step == 10 and np.array_equal(first.params, again.params)
    assert again.val_loss == first.val_loss


@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_cosine_learning_rate_decays_and_resumes_exactly(tmp_path, dtype):
    from morphdistill.distill.train import learning_rate

    kw = dict(lr_decay_steps=20, lr_final=0.1, dtype=dtype)
    cfg = _cfg(**kw)
    assert learning_rate(cfg, 0) == cfg.lr and learning_rate(cfg, 10) == pytest.approx(0.55e-3)
    assert learning_rate(cfg, 20) == learning_rate(cfg, 29) == pytest.approx(1e-4)
    full = _run(tmp_path, "full")
    ref = train(full, cfg)
    last = torch.load(checkpoint_path(full, 30), weights_only=True)
    assert last["optimizer"]["param_groups"][0]["lr"] == pytest.approx(1e-4)
    constant = train(_run(tmp_path, "constant"), _cfg(dtype=dtype))
    assert not np.array_equal(constant.params, ref.params)  # the schedule changes the student
    part = _run(tmp_path, "part")
    train(part, _cfg(**kw, steps=17))
    checkpoint_path(part, 17).unlink()
    res = train(part, cfg, resume=True)  # from step 10, mid-decay
    assert np.array_equal(res.params, ref.params)
    _assert_same_training(full, part)
