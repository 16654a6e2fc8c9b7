"""A distillation checkpoint that reads but does not fit the run is treated like a corrupt one."""

from __future__ import annotations

import logging

import numpy as np
from distill_synthetic import synthetic_dataset

from morphdistill.controllers import load_controller
from morphdistill.distill.config import DistillConfig
from morphdistill.distill.train import checkpoint_path, train


def _cfg(**kw) -> DistillConfig:
    base = dict(steps=20, batch_size=32, val_every=10, val_samples=0, checkpoint_every=10, seed=2)
    return DistillConfig(**{**base, **kw})


def test_wrong_shape_checkpoint_is_quarantined_and_the_previous_one_used(tmp_path, caplog):
    import torch

    runs = {}
    for name in ("a", "b"):
        runs[name] = tmp_path / name
        runs[name].mkdir()
        synthetic_dataset(runs[name] / "dataset.h5", seed=0)
        train(runs[name], _cfg())
    newest = checkpoint_path(runs["b"], 20)
    state = torch.load(newest, weights_only=True)
    first = next(iter(state["model"]))
    state["model"][first] = state["model"][first][:-1]  # one row short: readable, does not fit
    torch.save(state, newest)
    with caplog.at_level(logging.WARNING, logger="morphdistill.distill"):
        res = train(runs["b"], _cfg(), resume=True)
    assert "ckpt-000000020.pt" in caplog.text and "size mismatch" in caplog.text
    assert newest.with_name(newest.name + ".corrupt").exists()
    assert res.step == 20  # recomputed from the step-10 checkpoint ...
    a = load_controller(runs["a"] / "student.npz")[1]
    b = load_controller(runs["b"] / "student.npz")[1]
    assert np.array_equal(a, b)  # ... to the same student, bit for bit
