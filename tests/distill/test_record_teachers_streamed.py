"""`record_teachers` writes each work item's teachers to the store as soon as the item ends (not
after every item): the store files are those of teachers recorded one call at a time, and a
crash mid-recording leaves the finished teachers stored, the next call recording the rest."""

from __future__ import annotations

import zipfile

import numpy as np
import pytest

import morphdistill.distill.recordings as R
import morphdistill.sim
from morphdistill.bodies import random_body
from morphdistill.distill.teachers import Teachers

KW = dict(episodes=2, seed=5, max_decisions=7)


def _teachers(n: int, seed: int = 3) -> Teachers:
    rng = np.random.default_rng(seed)
    bodies = np.stack([random_body(rng) for _ in range(n)]).astype(np.int8)
    cells = np.array([[(b > 0).sum(), ((b == 3) | (b == 4)).sum()] for b in bodies], np.int64)
    return Teachers(bodies, rng.normal(scale=0.3, size=(n, 7289)), rng.normal(size=n), cells)


def _one(teachers: Teachers, t: int) -> Teachers:
    return Teachers(
        teachers.bodies[t : t + 1],
        teachers.params[t : t + 1],
        teachers.fitness[t : t + 1],
        teachers.cells[t : t + 1],
    )


def _members(path) -> dict[str, bytes]:
    """Each array's .npy bytes in a store file (the zip's own timestamps left out)."""
    with zipfile.ZipFile(path) as z:
        return {name: z.read(name) for name in sorted(z.namelist())}


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """(teachers, keys, {key: members}): 5 teachers, each recorded by a call of its own."""
    teachers = _teachers(5)
    store = R.RecordingStore(tmp_path_factory.mktemp("reference"))
    keys = [R.record_teachers(store, "walker", _one(teachers, t), **KW)[0] for t in range(5)]
    return teachers, keys, {k: _members(store.path(k)) for k in keys}


class _Crash(BaseException):
    """Stands for a kill: not an Exception, so no executor reports it as an item's failure."""


def _watch(monkeypatch, store, crash_at: int | None = None) -> list[int]:
    """Wrap the engine's rollout: it notes the store files there are when each item starts, and
    raises _Crash when item `crash_at` (0-based) starts."""
    real, seen = morphdistill.sim.rollout, []

    def rollout(*args, **kwargs):
        seen.append(len(list(store.folder.glob("*.npz"))))
        if crash_at is not None and len(seen) == crash_at + 1:
            raise _Crash
        return real(*args, **kwargs)

    monkeypatch.setattr(morphdistill.sim, "rollout", rollout)
    return seen


@pytest.mark.evogym
def test_a_crash_leaves_the_finished_teachers_and_the_next_call_records_the_rest(
    tmp_path, monkeypatch, reference
):
    teachers, ref_keys, ref = reference
    store = R.RecordingStore(tmp_path / "store")
    seen = _watch(monkeypatch, store, crash_at=2)
    with pytest.raises(_Crash):
        R.record_teachers(store, "walker", teachers, block=2, **KW)
    assert seen == [0, 2, 4]  # each item's 2 teachers were written when the next item began
    done = sorted(p.stem for p in store.folder.glob("*.npz"))
    assert done == sorted(ref_keys[:4])
    for k in done:
        assert store.has(k) and _members(store.path(k)) == ref[k]
    assert not [p for p in store.folder.iterdir() if p.suffix != ".npz"]  # no probe, no temp

    seen = _watch(monkeypatch, store)
    assert R.record_teachers(store, "walker", teachers, block=2, **KW) == ref_keys
    assert seen == [4]  # one item: the teacher not yet recorded
    assert {k: _members(store.path(k)) for k in ref_keys} == ref


@pytest.mark.evogym
def test_a_worker_that_does_not_see_the_store_sends_its_teachers_back_a_round_at_a_time(
    tmp_path, monkeypatch, reference
):
    """Where the workers cannot see the store folder this process writes the files, after each
    round of `executor.workers` items (1 here), not after every item."""
    teachers, ref_keys, ref = reference
    store = R.RecordingStore(tmp_path / "store")
    monkeypatch.setattr(R, "_store_visible", lambda item: False)
    seen = _watch(monkeypatch, store)
    assert R.record_teachers(store, "walker", teachers, block=2, **KW) == ref_keys
    assert seen == [0, 2, 4]
    assert {k: _members(store.path(k)) for k in ref_keys} == ref
    assert sorted(p.name for p in store.folder.iterdir()) == sorted(f"{k}.npz" for k in ref_keys)


@pytest.mark.evogym
def test_a_failed_item_raises_after_its_round_and_keeps_the_others(
    tmp_path, monkeypatch, reference
):
    teachers, ref_keys, ref = reference
    store = R.RecordingStore(tmp_path / "store")
    real = morphdistill.sim.rollout
    calls = []

    def rollout(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("engine blew up")
        return real(*args, **kwargs)

    monkeypatch.setattr(morphdistill.sim, "rollout", rollout)
    with pytest.raises(R.DatasetError, match="recording teachers 2-3 failed: RuntimeError: engine"):
        R.record_teachers(store, "walker", teachers, block=2, **KW)
    assert sorted(p.stem for p in store.folder.glob("*.npz")) == sorted(ref_keys[4:] + ref_keys[:2])
    assert {k: _members(store.path(k)) for k in ref_keys[:2] + ref_keys[4:]} == {
        k: ref[k] for k in ref_keys[:2] + ref_keys[4:]
    }


@pytest.mark.evogym
def test_a_recording_removes_the_probes_a_killed_one_left_and_keeps_young_ones(tmp_path, reference):
    """A SIGKILL leaves the killed recording's probe file; the next recording into that store
    removes probes older than a day and leaves a young one (a recording still running) alone."""
    import os
    import time

    teachers, ref_keys, ref = reference
    store = R.RecordingStore(tmp_path / "store")
    store.folder.mkdir(parents=True)
    stale, young = store.folder / ".probe-0000", store.folder / ".probe-1111"
    stale.touch()
    young.touch()
    old = time.time() - R.STALE_PROBE_S - 60
    os.utime(stale, (old, old))
    assert R.record_teachers(store, "walker", teachers, block=2, **KW) == ref_keys
    assert not stale.exists() and young.exists()
    assert sorted(p.name for p in store.folder.glob(".probe-*")) == [young.name]
    assert {k: _members(store.path(k)) for k in ref_keys} == ref
