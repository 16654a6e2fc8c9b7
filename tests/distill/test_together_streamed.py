"""Students trained together by streaming their batches from their `dataset.h5` end where the
group trained with every dataset loaded ends, bit for bit: parameters, Adam state, batch
generators and every metric but the wall time."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from distill_synthetic import synthetic_dataset

from morphdistill.distill import together as G
from morphdistill.distill import train as T
from morphdistill.distill.config import DistillConfig
from morphdistill.fileio import read_jsonl

CFG = DistillConfig(steps=40, val_every=20, checkpoint_every=40, batch_size=32, seed=3)
# each student its own loss, sampling and validation: the three ways a batch is built
VARIANTS = [
    {},
    {"loss": "actuators", "seed": 4},
    {"sampling": "per_teacher", "val_samples": 0, "seed": 5},  # validation streamed too
]


def _runs(root, name: str) -> list:
    """One run folder per variant, each with a synthetic dataset of its own (4 teachers)."""
    runs = []
    for i in range(len(VARIANTS)):
        run = root / name / f"s{i}"
        run.mkdir(parents=True)
        synthetic_dataset(run / T.DATASET_FILE, n_teachers=4, pairs_each=150, seed=10 + i)
        runs.append(run)
    return runs


def _no_whole_load(*args, **kwargs):
    raise AssertionError("the streamed path loaded the whole dataset")


def _metrics(run) -> list[dict]:
    return [
        {k: v for k, v in r.items() if k != "wall_time"} for r in read_jsonl(run / "metrics.jsonl")
    ]


def _same_state(a, b) -> None:
    """Two checkpoints' model, Adam state and batch generator, bit for bit."""
    assert a["rng"] == b["rng"] and a["step"] == b["step"]
    for k, v in a["model"].items():
        assert torch.equal(v, b["model"][k]), k
    sa, sb = a["optimizer"]["state"], b["optimizer"]["state"]
    assert sa.keys() == sb.keys()
    for p in sa:
        for k in ("step", "exp_avg", "exp_avg_sq"):
            assert torch.equal(sa[p][k], sb[p][k]), (p, k)


@pytest.mark.parametrize("streamed", ["all", "first"])
@pytest.mark.parametrize("dtype", ["float64", "float32"])
def test_streamed_together_equals_loaded_together(tmp_path, monkeypatch, dtype, streamed):
    base = dataclasses.replace(CFG, dtype=dtype)
    cfgs = [dataclasses.replace(base, **v) for v in VARIANTS]
    loaded_runs, stream_runs = _runs(tmp_path, "loaded"), _runs(tmp_path, "streamed")
    loaded = G.train_together(loaded_runs, cfgs)

    # "first": only the first student streams, the others gather from their loaded tensors
    which = range(len(cfgs)) if streamed == "all" else [0]
    scfgs = [
        dataclasses.replace(c, stream_above_mb=0) if i in which else c for i, c in enumerate(cfgs)
    ]
    if streamed == "all":
        monkeypatch.setattr(T, "load_dataset", _no_whole_load)
    # a read-ahead of 3 batches: the 40 steps refill it 14 times, the last with one batch
    monkeypatch.setattr(G, "READ_AHEAD_ROWS", 3 * CFG.batch_size)
    got = G.train_together(stream_runs, scfgs)

    for a, b, ra, rb in zip(got, loaded, stream_runs, loaded_runs, strict=True):
        np.testing.assert_array_equal(a.params, b.params)
        assert a.val_loss == b.val_loss
        assert _metrics(ra) == _metrics(rb) and len(_metrics(ra)) == 2
        _same_state(T.load_latest_checkpoint(ra), T.load_latest_checkpoint(rb))
    assert not np.array_equal(got[0].params, got[1].params)  # the students differ


def test_streamed_students_must_draw_batches_of_one_size(tmp_path):
    """Balanced sampling over 3 teachers draws 30 pairs a step where the others draw 32."""
    runs = _runs(tmp_path, "r")[:2]
    synthetic_dataset(runs[1] / T.DATASET_FILE, n_teachers=3, pairs_each=150, seed=1)
    cfgs = [
        dataclasses.replace(CFG, stream_above_mb=0),
        dataclasses.replace(CFG, stream_above_mb=0, sampling="per_teacher"),
    ]
    with pytest.raises(T.TrainError, match="must draw batches of one size"):
        G.train_together(runs, cfgs)
