"""Record each teacher once, build many datasets from the recordings.

The paper's Fig. 4 distills 81 combinations of 12 AFPO champions (3 repetitions x 4 fixed bodies).
Recording a combination's teachers again for each of the 81 datasets would replay every champion
27 times; here each teacher's noisy episodes are recorded once into a `RecordingStore` (a folder of
one file per teacher) and a combination's dataset is the pooled recordings of its teachers.

A teacher's recording is keyed by what decides it: task, body, Global FC weights, episodes, seed,
episode length and backend (`teacher_key`, a SHA-256). Episode e of a teacher uses the noise
stream SeedSequence(seed, (6, k0, k1, k2, k3, e)), k = the first four 32-bit words of the key,
so a teacher's pairs do not depend on which combination, block, executor or worker count
recorded it (tested). These streams differ from those of a dataset recorded without a store
(`dataset.collect`, blocks of teachers), so the two ways give different (equally valid) pairs.

Store files: `STORE/<key>.npz` with obs (n, 201), act (n, 25), step (n,) int32 and returns
(episodes,), written atomically as soon as the teacher's work item ends (by the worker that
recorded it, where it sees the folder), so an interrupted recording keeps its finished teachers;
a file that cannot be read is recorded again.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill.distill.dataset import DatasetError, PairWriter, Recorded
from morphdistill.distill.teachers import Teachers
from morphdistill.names import DEFAULT_BACKEND

log = logging.getLogger("morphdistill.distill")

RECORD_KEY = 6  # SeedSequence spawn key of per-teacher recordings
STORE_FORMAT = "morphdistill.distill.recording/1"


def teacher_key(
    task: str,
    body: np.ndarray,
    params: np.ndarray,
    *,
    episodes: int,
    seed: int,
    max_decisions: int | None,
    backend: str,
) -> str:
    """SHA-256 (hex) of everything that decides a teacher's recorded episodes."""
    h = hashlib.sha256()
    head = {
        "format": STORE_FORMAT,
        "task": str(task),
        "episodes": int(episodes),
        "seed": int(seed),
        "max_decisions": None if not max_decisions else int(max_decisions),
        "backend": str(backend),
    }
    h.update(json.dumps(head, sort_keys=True).encode())
    h.update(np.ascontiguousarray(body, dtype=np.int8).tobytes())
    h.update(np.ascontiguousarray(params, dtype=np.float64).tobytes())
    return h.hexdigest()


def episode_seed(seed: int, key: str, episode: int) -> np.random.SeedSequence:
    """The noise stream of episode `episode` of the teacher with key `key`."""
    words = tuple(int(key[i : i + 8], 16) for i in range(0, 32, 8))
    return np.random.SeedSequence(int(seed), spawn_key=(RECORD_KEY, *words, int(episode)))


@dataclass
class TeacherRecording:
    """One teacher's recorded episodes, in episode then decision order."""

    obs: np.ndarray  # (n, 201) float64
    act: np.ndarray  # (n, 25) float64
    step: np.ndarray  # (n,) int32
    returns: np.ndarray  # (episodes,) float64


@dataclass(frozen=True)
class _Item:
    task: str
    bodies: np.ndarray  # (n, 5, 5): one row per (teacher, episode)
    params: np.ndarray  # (n, P)
    seeds: tuple[tuple[int, tuple[int, ...]], ...]
    backend: str
    max_decisions: int | None
    keys: tuple[str, ...] = ()  # the item's teachers, in order (each has n / len(keys) rows)
    store: str | None = None  # the store folder (absolute), written to where the worker sees it
    probe: str = ""  # a file the driver made in `store`: the worker sees the driver's folder


def _store_visible(item: _Item) -> bool:
    """Whether the worker running `item` sees the driver's store folder (a shared file system,
    or the same machine): the driver's probe file is there."""
    return item.store is not None and (Path(item.store) / item.probe).is_file()


def _recordings(returns, transitions, episodes: int):
    """Each teacher's TeacherRecording of a work item's outcome, in the item's teacher order;
    the episodes of a teacher yielded are let go."""
    for j in range(len(transitions) // episodes):
        trs = transitions[j * episodes : (j + 1) * episodes]
        rec = TeacherRecording(
            obs=np.concatenate([o for o, _ in trs]),
            act=np.concatenate([a for _, a in trs]),
            step=np.concatenate([np.arange(len(o), dtype=np.int32) for o, _ in trs]),
            returns=np.asarray(returns[j * episodes : (j + 1) * episodes], np.float64),
        )
        transitions[j * episodes : (j + 1) * episodes] = [None] * episodes
        yield rec


def _record_item(item: _Item):
    """Record the item's teachers. Where the worker sees the store it writes each teacher's file
    itself and returns None (nothing travels back); otherwise it returns (returns (n,),
    transitions: n lists of (obs, act)) for the driver to write."""
    from morphdistill.evaluation.policies import make_policy
    from morphdistill.sim import rollout

    rngs = [np.random.default_rng(np.random.SeedSequence(e, spawn_key=k)) for e, k in item.seeds]
    res = rollout(
        item.task,
        list(item.bodies),
        make_policy("global_fc", item.params, list(item.bodies)),
        rngs,
        backend=item.backend,
        max_decisions=item.max_decisions,
        record=True,
    )
    if not _store_visible(item):
        return res.returns, res.transitions
    store = RecordingStore(item.store)
    episodes = len(item.bodies) // len(item.keys)
    for key, rec in zip(
        item.keys, _recordings(res.returns, res.transitions, episodes), strict=True
    ):
        store.save(key, rec)
    return None


class RecordingStore:
    """A folder of per-teacher recordings (see the module docstring)."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)

    def path(self, key: str) -> Path:
        return self.folder / f"{key}.npz"

    def load(self, key: str) -> TeacherRecording:
        """The recording of `key`; raises DatasetError if it is missing or unreadable."""
        path = self.path(key)
        try:
            with np.load(path, allow_pickle=False) as f:
                if str(f["format"]) != STORE_FORMAT:
                    raise ValueError("not a recording file")
                return TeacherRecording(f["obs"], f["act"], f["step"], f["returns"])
        except Exception as exc:  # missing, truncated, corrupt: all mean "record it again"
            raise DatasetError(f"cannot read recording {path}: {exc}") from None

    def has(self, key: str) -> bool:
        try:
            self.load(key)
            return True
        except DatasetError:
            return False

    def save(self, key: str, rec: TeacherRecording) -> Path:
        from morphdistill.fileio import atomic_write_bytes

        self.folder.mkdir(parents=True, exist_ok=True)
        arrays = {
            "format": np.array(STORE_FORMAT),
            "obs": rec.obs,
            "act": rec.act,
            "step": rec.step,
            "returns": rec.returns,
        }
        return atomic_write_bytes(self.path(key), lambda fh: np.savez(fh, **arrays))


def record_teachers(
    store: RecordingStore | str | Path,
    task: str,
    teachers: Teachers,
    *,
    episodes: int,
    seed: int,
    max_decisions: int | None = None,
    backend: str = DEFAULT_BACKEND,
    executor: Any = None,
    block: int = 8,
) -> list[str]:
    """Record every teacher not yet in `store`; return the teachers' keys (in teacher order).

    `block` teachers (all their episodes) make one work item of `executor`, and each teacher's
    file is written as soon as its item ends: by the worker where it sees the store folder (the
    same machine, a shared file system), otherwise by this process as the items of each round
    of `executor.workers` come back. Memory: a block's episodes per worker (and, where this
    process writes, per item of a round). A teacher whose episodes fail raises DatasetError
    with the reason once its round has ended; every teacher recorded stays stored, and the next
    call records only the others.
    """
    import secrets

    from morphdistill.evaluation.executors import SerialExecutor

    store = store if isinstance(store, RecordingStore) else RecordingStore(store)
    md = max_decisions or None
    keys = [
        teacher_key(
            task,
            teachers.bodies[t],
            teachers.params[t],
            episodes=episodes,
            seed=seed,
            max_decisions=md,
            backend=backend,
        )
        for t in range(len(teachers))
    ]
    missing, seen = [], set()
    for t, k in enumerate(keys):
        if k not in seen and not store.has(k):
            missing.append(t)
        seen.add(k)
    if not missing:
        return keys
    executor = executor or SerialExecutor()
    store.folder.mkdir(parents=True, exist_ok=True)
    _remove_stale_probes(store.folder)
    probe = store.folder / f".probe-{secrets.token_hex(8)}"
    probe.touch()
    groups = [missing[s : s + block] for s in range(0, len(missing), block)]

    def item(g: list[int]) -> _Item:
        rows = [(t, e) for t in g for e in range(episodes)]
        return _Item(
            task=task,
            bodies=np.stack([teachers.bodies[t] for t, _ in rows]),
            params=np.stack([teachers.params[t] for t, _ in rows]),
            seeds=tuple(
                (s.entropy, s.spawn_key) for s in (episode_seed(seed, keys[t], e) for t, e in rows)
            ),
            backend=backend,
            max_decisions=md,
            keys=tuple(keys[t] for t in g),
            store=str(store.folder.resolve()),
            probe=probe.name,
        )

    log.info(
        "recording %d new teachers x %d episodes into %s", len(missing), episodes, store.folder
    )
    try:
        at, size = 0, max(1, int(getattr(executor, "workers", 1)))
        while at < len(groups):
            part = groups[at : at + size]
            outcomes = executor.run(_record_item, [item(g) for g in part])
            failed, written = None, True
            for g, out in zip(part, outcomes, strict=True):
                if not out.ok:
                    failed = failed or f"recording teachers {g[0]}-{g[-1]} failed: {out.error}"
                elif out.value is not None:  # the worker did not see the store: written here
                    written = False
                    recs = _recordings(*out.value, episodes)
                    for t, rec in zip(g, recs, strict=True):
                        store.save(keys[t], rec)
                    out.value = None
            del outcomes
            if failed:
                raise DatasetError(failed)
            at += len(part)
            if written:  # the workers write the files: nothing comes back, send the rest
                size = len(groups)
    finally:
        probe.unlink(missing_ok=True)
    return keys


STALE_PROBE_S = 24 * 3600


def _remove_stale_probes(folder: Path, older_than_s: float = STALE_PROBE_S) -> None:
    """Remove the probe files a killed recording left behind. A live recording's probe is young;
    losing one anyway only makes its workers send their teachers back instead of writing them."""
    now = time.time()
    for old in folder.glob(".probe-*"):
        try:
            if now - old.stat().st_mtime > older_than_s:
                old.unlink()
        except FileNotFoundError:  # another recording removed it first
            pass


def pool(store: RecordingStore | str | Path, keys: Sequence[str]) -> Recorded:
    """The pooled pairs of the teachers `keys` (teacher t = keys[t]), in teacher order."""
    store = store if isinstance(store, RecordingStore) else RecordingStore(store)
    recs = [store.load(k) for k in keys]
    return Recorded(
        obs=np.concatenate([r.obs for r in recs]),
        act=np.concatenate([r.act for r in recs]),
        teacher=np.concatenate([np.full(len(r.obs), t, np.int32) for t, r in enumerate(recs)]),
        step=np.concatenate([r.step for r in recs]),
        returns=np.stack([r.returns for r in recs]),
    )


def dataset_from_store(
    path: str | Path,
    store: RecordingStore | str | Path,
    keys: Sequence[str],
    teachers: Teachers,
    *,
    seed: int,
    train_fraction: float = 0.8,
    attrs: dict[str, Any] | None = None,
) -> Path:
    """Write the dataset file of the teachers `keys` (shuffled with SeedSequence(seed, (2,)),
    split at the pair level as `dataset.build_dataset` does); returns its path. The file is that
    of `pool`'s pairs, array for array; one teacher's recording is held at a time."""
    if len(keys) != len(teachers):
        raise ValueError(f"{len(keys)} keys for {len(teachers)} teachers")
    store = store if isinstance(store, RecordingStore) else RecordingStore(store)
    returns = []
    with PairWriter(path) as w:  # the file `pool` would give, a teacher's recording at a time
        for t, k in enumerate(keys):
            rec = store.load(k)
            w.append(rec.obs, rec.act, t, rec.step)
            returns.append(rec.returns)
        returns = np.stack(returns)
        meta = {
            "task": None,
            "spec": teachers.spec,
            "seed": int(seed),
            "episodes": int(returns.shape[1]),
            "recordings": str(store.folder.resolve()),
        }
        meta.update(attrs or {})
        meta = {k: v for k, v in meta.items() if v is not None}
        return w.finish(teachers, returns, seed=seed, train_fraction=train_fraction, attrs=meta)
