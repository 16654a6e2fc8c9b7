"""Datasets written without pooling the pairs (`dataset.PairWriter`): the file is the in-memory
writer's, byte for byte, and the writer's peak memory stays under a limit the dataset exceeds."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import morphdistill.distill.dataset as D
from morphdistill.bodies import random_body
from morphdistill.distill.recordings import (
    RecordingStore,
    TeacherRecording,
    dataset_from_store,
    pool,
    record_teachers,
)
from morphdistill.distill.teachers import Teachers, select_teachers


def _teachers(n: int, seed: int = 3) -> Teachers:
    rng = np.random.default_rng(seed)
    bodies = np.stack([random_body(rng) for _ in range(n)]).astype(np.int8)
    cells = np.array([[(b > 0).sum(), ((b == 3) | (b == 4)).sum()] for b in bodies], np.int64)
    return Teachers(bodies, rng.normal(scale=0.3, size=(n, 7289)), rng.normal(size=n), cells)


def _reference(path, rec: D.Recorded, teachers: Teachers, seed: int, attrs: dict) -> None:
    """The file as the writer wrote it before PairWriter: the pooled pairs, shuffled in memory."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(D.SHUFFLE_KEY,)))
    tr, va = D.split(len(rec.obs), 0.8, rng)
    D.write_dataset(path, rec, teachers, tr, va, attrs)


def _same_file(a, b, rec: D.Recorded, seed: int) -> None:
    assert a.read_bytes() == b.read_bytes()
    got = D.load_dataset(a)
    perm = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2,))).permutation(
        len(rec.obs)
    )
    tr, va = perm[: int(0.8 * len(perm))], perm[int(0.8 * len(perm)) :]
    for field in ("obs", "act", "teacher"):
        np.testing.assert_array_equal(getattr(got, f"{field}_train"), getattr(rec, field)[tr])
        np.testing.assert_array_equal(getattr(got, f"{field}_val"), getattr(rec, field)[va])
    np.testing.assert_array_equal(got.teacher_returns, rec.returns)


@pytest.mark.evogym
@pytest.mark.parametrize("rows", [7, None])  # many buckets (and a short last one); the default
def test_build_dataset_writes_the_pooled_file(tiny_map, tmp_path, monkeypatch, rows):
    if rows:
        monkeypatch.setattr(D, "SHUFFLE_ROWS", rows)
    teachers = select_teachers(tiny_map, "best:5")
    kw = dict(episodes=3, seed=4, max_decisions=6, block=2)
    rec = D.collect("walker", teachers, **kw)
    meta = {"task": "walker", "spec": teachers.spec, "seed": 4, "episodes": 3, "map": "M"}
    _reference(tmp_path / "ref.h5", rec, teachers, 4, meta)
    D.build_dataset(tmp_path / "new.h5", "walker", teachers, attrs={"map": "M"}, **kw)
    _same_file(tmp_path / "new.h5", tmp_path / "ref.h5", rec, 4)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["new.h5", "ref.h5"]  # no scratch


@pytest.mark.evogym
def test_dataset_from_store_writes_the_pooled_file(tmp_path, monkeypatch):
    monkeypatch.setattr(D, "SHUFFLE_ROWS", 5)
    teachers = _teachers(4)
    store = RecordingStore(tmp_path / "store")
    keys = record_teachers(store, "walker", teachers, episodes=2, seed=5, max_decisions=7)
    rec = pool(store, keys)
    meta = {"spec": "all", "seed": 5, "episodes": 2, "recordings": str(store.folder.resolve())}
    _reference(tmp_path / "ref.h5", rec, teachers, 5, {"task": "walker", **meta})
    dataset_from_store(tmp_path / "new.h5", store, keys, teachers, seed=5, attrs={"task": "walker"})
    _same_file(tmp_path / "new.h5", tmp_path / "ref.h5", rec, 5)


def test_a_failed_recording_leaves_no_file(tmp_path):
    teachers = _teachers(2)
    store = RecordingStore(tmp_path / "store")
    n = 30
    store.save(
        "k0", TeacherRecording(np.zeros((n, 201)), np.zeros((n, 25)), np.arange(n), np.zeros(2))
    )
    with pytest.raises(D.DatasetError, match="cannot read recording"):
        dataset_from_store(tmp_path / "d.h5", store, ["k0", "missing"], teachers, seed=0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["store"]


_MEASURE = textwrap.dedent(
    """
    import json, sys, tracemalloc
    from pathlib import Path
    import numpy as np
    from morphdistill.distill import dataset as D
    from morphdistill.distill.recordings import RecordingStore, dataset_from_store, pool
    from morphdistill.distill.teachers import Teachers

    folder, mode, n = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3])
    store = RecordingStore(folder / "store")
    keys = sorted(p.stem for p in store.folder.glob("*.npz"))
    t = Teachers(np.zeros((n, 5, 5), np.int8), np.zeros((n, 7289)), np.zeros(n),
                 np.zeros((n, 2), np.int64))
    tracemalloc.start()
    if mode == "streamed":
        dataset_from_store(folder / "d.h5", store, keys, t, seed=1)
    else:  # the pairs pooled in memory, as the writer did before
        rec = pool(store, keys)
        rng = np.random.default_rng(np.random.SeedSequence(1, spawn_key=(D.SHUFFLE_KEY,)))
        D.write_dataset(folder / "d.h5", rec, t, *D.split(len(rec.obs), 0.8, rng), {})
    print(json.dumps({"peak": tracemalloc.get_traced_memory()[1]}))
    """
)


def _measure(folder, mode: str, n: int) -> int:
    out = subprocess.run(
        [sys.executable, "-c", _MEASURE, str(folder), mode, str(n)],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    return json.loads(out.stdout.strip().splitlines()[-1])["peak"]


def test_writing_a_dataset_bigger_than_the_limit_stays_under_it(tmp_path):
    """24 recordings of 2,400 pairs (99 MiB of pairs) written with a 48 MiB limit: the writer's
    peak allocation (numpy arrays, Python objects: tracemalloc) stays under it, where pooling the
    pairs first peaks above the dataset; both files are the same."""
    n, each = 24, 2_400
    size = n * each * D.PAIR_BYTES
    assert size > 96 * 2**20
    rng = np.random.default_rng(0)
    for folder in (tmp_path / "s", tmp_path / "m"):
        store = RecordingStore(folder / "store")
        for t in range(n):
            store.save(
                f"{t:03d}",
                TeacherRecording(
                    rng.normal(size=(each, 201)), rng.normal(size=(each, 25)),
                    np.arange(each, dtype=np.int32), np.zeros(2),
                ),
            )  # fmt: skip
        rng = np.random.default_rng(0)  # the same recordings in both folders
    streamed = _measure(tmp_path / "s", "streamed", n)
    pooled = _measure(tmp_path / "m", "pooled", n)
    # what stays: a recording (8.3 MiB), then a block or bucket of 8,192 pairs and its copies
    # (41 MiB measured), 24 bytes a pair
    assert streamed < 48 * 2**20, streamed
    assert pooled > size, pooled  # the test can tell the two apart
    a, b = D.load_dataset(tmp_path / "s" / "d.h5"), D.load_dataset(tmp_path / "m" / "d.h5")
    np.testing.assert_array_equal(a.obs_train, b.obs_train)
    np.testing.assert_array_equal(a.act_val, b.act_val)
