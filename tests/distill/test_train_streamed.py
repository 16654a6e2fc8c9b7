"""Students trained by streaming batches from `dataset.h5` equal the in-memory ones bit for bit,
and the streaming process's memory stays bounded by a batch, not by the dataset."""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from distill_synthetic import synthetic_dataset

from morphdistill.distill import train as T
from morphdistill.distill.config import DistillConfig, DistillConfigError
from morphdistill.distill.dataset import (
    PAIR_BYTES,
    StreamedData,
    StudentData,
    load_dataset,
)
from morphdistill.fileio import read_jsonl

CFG = DistillConfig(steps=40, val_every=20, checkpoint_every=20, batch_size=32, seed=3)
STREAM = {"stream_above_mb": 0}  # every dataset streams


def _no_whole_load(*args, **kwargs):
    raise AssertionError("the streamed path loaded the whole dataset")


def _metrics(run) -> list[dict]:
    """metrics.jsonl without the wall time."""
    rows = read_jsonl(run / "metrics.jsonl")
    return [{k: v for k, v in r.items() if k != "wall_time"} for r in rows]


@pytest.mark.parametrize(
    "cfg",
    [
        CFG,
        dataclasses.replace(CFG, model="modular_fc"),
        dataclasses.replace(CFG, model="modular_fc", dtype="float32"),
        dataclasses.replace(
            CFG, dtype="float32", loss="actuators", sampling="per_teacher", val_samples=0
        ),
        dataclasses.replace(CFG, loss="actuators", val_samples=100),
        dataclasses.replace(CFG, model="global_tx", steps=6, val_every=3, checkpoint_every=3),
        dataclasses.replace(
            CFG, model="global_tx", dtype="float32", steps=6, val_every=3, checkpoint_every=3
        ),
    ],
    ids=[
        "global_fc-float64",
        "modular_fc-float64",
        "modular_fc-float32",
        "global_fc-float32-actuators-per_teacher-all_val",
        "global_fc-float64-actuators",
        "global_tx-float64",
        "global_tx-float32",
    ],
)
def test_streamed_equals_in_memory(tmp_path, monkeypatch, cfg):
    mem_run, disk_run = tmp_path / "memory", tmp_path / "streamed"
    mem_run.mkdir()
    synthetic_dataset(mem_run / T.DATASET_FILE)
    shutil.copytree(mem_run, disk_run)
    in_memory = T.train(mem_run, cfg)
    monkeypatch.setattr(T, "load_dataset", _no_whole_load)
    streamed = T.train(disk_run, dataclasses.replace(cfg, **STREAM))
    np.testing.assert_array_equal(streamed.params, in_memory.params)
    assert streamed.val_loss == in_memory.val_loss
    assert _metrics(disk_run) == _metrics(mem_run)  # every train and validation loss


def test_streamed_resume_equals_uninterrupted_in_memory(tmp_path, monkeypatch):
    mem_run, disk_run = tmp_path / "memory", tmp_path / "streamed"
    mem_run.mkdir()
    synthetic_dataset(mem_run / T.DATASET_FILE)
    shutil.copytree(mem_run, disk_run)
    cfg = dataclasses.replace(CFG, model="modular_fc")
    whole = T.train(mem_run, cfg)
    monkeypatch.setattr(T, "load_dataset", _no_whole_load)
    half = dataclasses.replace(cfg, steps=20, **STREAM)
    T.train(disk_run, half)
    resumed = T.train(disk_run, dataclasses.replace(cfg, **STREAM), resume=True)
    np.testing.assert_array_equal(resumed.params, whole.params)


@pytest.mark.parametrize("kind", ["global_fc", "global_tx", "modular_fc"])
def test_streamed_batches_equal_student_data(tmp_path, kind):
    """Any batch (repeats, any order, a contiguous run, DAgger pairs after the file's) gives the
    arrays `StudentData` gives on the concatenated pairs."""
    synthetic_dataset(tmp_path / "d.h5")
    data = load_dataset(tmp_path / "d.h5")
    rng = np.random.default_rng(5)
    tail = (data.obs_val[:50], data.act_val[:50])
    memory = StudentData(
        kind, np.concatenate([data.obs_train, tail[0]]), np.concatenate([data.act_train, tail[1]])
    )
    streamed = StreamedData(kind, tmp_path / "d.h5", "train", tail)
    try:
        assert len(streamed) == len(memory)
        n = len(memory)
        for idx in (
            rng.integers(0, n, 64),
            np.array([n - 1, 0, n - 1, 3, 3]),
            np.arange(10, 90),
            rng.integers(n - 60, n, 16),  # the tail's samples
        ):
            for got, want in zip(streamed.batch(idx), memory.batch(idx), strict=True):
                np.testing.assert_array_equal(got, want)
    finally:
        streamed.close()


def test_when_it_streams():
    pairs = 10_000  # 17.2 MiB of float64 pairs
    assert T.streams(DistillConfig(stream_above_mb=17), pairs)
    assert not T.streams(DistillConfig(stream_above_mb=18), pairs)
    assert T.streams(DistillConfig(stream_above_mb=0), 1)
    assert DistillConfig().stream_above_mb == 1024
    with pytest.raises(DistillConfigError, match="stream_above_mb must be >= 0; got -1"):
        DistillConfig(stream_above_mb=-1)


_MEASURE = textwrap.dedent(
    """
    import dataclasses, json, sys, tracemalloc
    from pathlib import Path
    from morphdistill.distill.config import DistillConfig
    from morphdistill.distill import train as T

    def resident(key):  # bytes, from the kernel's account of this process
        with open("/proc/self/status") as f:
            return next(int(x.split()[1]) * 1024 for x in f if x.startswith(key))

    run, limit, model = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    cfg = DistillConfig(model=model, steps=30, val_every=10, checkpoint_every=30,
                        val_samples=512, stream_above_mb=limit)
    # a first, short run pays the one-time imports and compilations (about 70 MB of Python
    # objects) before tracing starts (traced, they took ~10 s more); from then on tracemalloc
    # counts what the measured run allocates, and its peak above what is held is the loop's own
    T.train(run, dataclasses.replace(cfg, steps=1, val_every=1, checkpoint_every=1))
    tracemalloc.start()
    held = tracemalloc.get_traced_memory()[0]
    tracemalloc.reset_peak()
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")  # resets the resident high-water mark (VmHWM) to what is resident now
    rss0 = resident("VmRSS")
    T.train(run, cfg)
    peak = tracemalloc.get_traced_memory()[1] - held
    print(json.dumps({"peak": peak, "rss": resident("VmHWM") - rss0}))
    """
)


def _measure(run, limit_mb: int, model: str) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", _MEASURE, str(run), str(limit_mb), model],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(
    not os.access("/proc/self/clear_refs", os.W_OK), reason="needs Linux's /proc/self/clear_refs"
)
@pytest.mark.parametrize(
    "model",
    ["global_fc", pytest.param("modular_fc", marks=pytest.mark.full)],  # ~1 min each
)
def test_streamed_memory_is_bounded(tmp_path, model):
    """A 96 MiB dataset (written by the project's writer) with a 32 MiB limit: the streaming
    loop's peak allocation (numpy arrays and Python objects, tracemalloc) stays under the limit
    and its resident peak grows by well under the dataset (torch's and HDF5's own buffers, which
    tracemalloc does not see, included), where the in-memory one's grow by the dataset."""
    stream_run, mem_run = tmp_path / "streamed", tmp_path / "memory"
    stream_run.mkdir()
    pairs_each = 14_000  # 4 teachers: 56,000 pairs, 96.6 MiB
    synthetic_dataset(stream_run / T.DATASET_FILE, pairs_each=pairs_each)
    shutil.copytree(stream_run, mem_run)
    size = 4 * pairs_each * PAIR_BYTES
    assert size > 96 * 2**20
    streamed = _measure(stream_run, 32, model)
    in_memory = _measure(mem_run, 4096, model)
    # what stays: the pairs read ahead (4,096 samples'), the 512 validation pairs and one
    # validation chunk (2,048 samples: about 15 MB of local views for Modular FC, as loaded)
    assert streamed["peak"] < 32 * 2**20, streamed
    assert in_memory["peak"] > size, in_memory  # the test can tell the two apart
    # resident sizes depend on the machine's other work (pages reclaimed, allocator caches):
    # loose bounds, the allocation bounds above are the exact ones
    assert streamed["rss"] < 0.6 * size, streamed
    assert in_memory["rss"] > 0.8 * size, in_memory
