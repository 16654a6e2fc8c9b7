"""Distillation datasets: record the teachers, pool and split the pairs, store them in HDF5.

Collection follows the authors' dataset script (docs/paper-facts.md, section 8.1): every teacher
is replayed `episodes` times with observation and action noise on, each decision gives one
(noisy global observation (201,), noisy 25-slot action) pair, the pairs of all teachers are
pooled, shuffled with a seeded Generator and split 80/20 at the pair level.

File layout (`dataset.h5`, float64 unless noted)::

    obs_train (N, 201)   act_train (N, 25)   teacher_train (N,) int32   step_train (N,) int32
    obs_val   (V, 201)   act_val   (V, 25)   teacher_val   (V,) int32   step_val   (V,) int32
    teachers/bodies (T, 5, 5) int8    teachers/params (T, P)    teachers/fitness (T,) map fitness
    teachers/cells (T, 2) int64 (voxels, active)    teachers/returns (T, episodes) recorded returns
    attrs: format, config (JSON), versions (JSON), map, task, spec, seed, n_pairs

`teacher_*` indexes `teachers/*`; `step_*` is the decision within its episode. The file is
written to a temporary name in the same folder and renamed, so it is complete or absent.

Students see the global pairs through `StudentData`, which builds the transformer tokens
(N, 25, 9) and the modular rows (M, 73) -> (M, 1) per batch (docs/paper-facts.md, sections 3.7-3.8).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill.distill.teachers import Teachers
from morphdistill.errors import MorphdistillError
from morphdistill.names import DEFAULT_BACKEND

log = logging.getLogger("morphdistill.distill")

FORMAT = "morphdistill.distill.dataset/1"
COLLECT_KEY, SHUFFLE_KEY = 1, 2  # SeedSequence spawn keys under the run seed
GRID, CELL = 5, 8
OBS_SIZE, ACT_SIZE = GRID * GRID * CELL + 1, GRID * GRID
ACTIVE_THRESHOLD = 0.8  # one-hot index 3 or 4 above this marks an actuator (the authors' rule)
_WRITE_ROWS = 1 << 16  # rows per slice written to HDF5
PAIR_BYTES = (OBS_SIZE + ACT_SIZE) * 8  # one pair's observation and action, float64
_EMPTY = np.array([1, 0, 0, 0, 0, 0, 0, 0], dtype=np.float64)


class DatasetError(MorphdistillError, RuntimeError):
    """A dataset that cannot be collected or read; the message names the file or teacher."""


@dataclass
class Recorded:
    """The pooled pairs of all teachers, in recording order (teacher, episode, decision)."""

    obs: np.ndarray  # (N, 201) float64
    act: np.ndarray  # (N, 25) float64
    teacher: np.ndarray  # (N,) int32
    step: np.ndarray  # (N,) int32
    returns: np.ndarray  # (T, episodes) float64


def collect(
    task: str,
    teachers: Teachers,
    *,
    episodes: int,
    seed: int,
    max_decisions: int | None = None,
    backend: str = DEFAULT_BACKEND,
    executor: Any = None,
    block: int = 32,
) -> Recorded:
    """Replay every teacher `episodes` times with noise and pool the (obs, act) pairs in memory
    (`build_dataset` writes them without pooling: `recorded_teachers`).

    Raises:
        DatasetError: a teacher's episodes failed (the reason is given); no pair is invented.
    """
    obs, act, who, step = [], [], [], []
    returns = np.full((len(teachers), episodes), np.nan)
    for t, ret, o, a, st in recorded_teachers(
        task,
        teachers,
        episodes=episodes,
        seed=seed,
        max_decisions=max_decisions,
        backend=backend,
        executor=executor,
        block=block,
    ):
        returns[t] = ret
        obs.append(o)
        act.append(a)
        who.append(np.full(len(o), t, np.int32))
        step.append(st)
    if not obs:
        raise DatasetError("no teacher was recorded")
    return Recorded(
        np.concatenate(obs), np.concatenate(act), np.concatenate(who), np.concatenate(step), returns
    )


def recorded_teachers(
    task: str,
    teachers: Teachers,
    *,
    episodes: int,
    seed: int,
    max_decisions: int | None = None,
    backend: str = DEFAULT_BACKEND,
    executor: Any = None,
    block: int = 32,
) -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Replay the teachers with noise, a block at a time; yield each teacher's recording in
    teacher order: (t, returns (episodes,), obs (n, 201), act (n, 25), step (n,) int32), its
    episodes one after another. Memory: one block's episodes.

    Block k of `block` teachers is evaluated with noise seed SeedSequence(seed, (1, k)), so the
    pairs do not depend on the executor or its worker count.

    Raises:
        DatasetError: a teacher's episodes failed (the reason is given); no pair is invented.
    """
    from morphdistill.evaluation import evaluate

    for k, start in enumerate(range(0, len(teachers), block)):
        stop = min(len(teachers), start + block)
        res = evaluate(
            task,
            teachers.bodies[start:stop],
            teachers.params[start:stop],
            kind="global_fc",
            repeats=episodes,
            seed=np.random.SeedSequence(int(seed), spawn_key=(COLLECT_KEY, k)),
            executor=executor,
            record=True,
            backend=backend,
            max_decisions=max_decisions,
        )
        for j, err in enumerate(res.errors):
            if err is not None:
                raise DatasetError(f"recording teacher {start + j} failed: {err}")
        for j in range(stop - start):
            trs = res.transitions[j]
            yield (
                start + j,
                np.asarray(res.returns[j], np.float64),
                np.concatenate([np.asarray(o, np.float64) for o, _ in trs]),
                np.concatenate([np.asarray(a, np.float64) for _, a in trs]),
                np.concatenate([np.arange(len(o), dtype=np.int32) for o, _ in trs]),
            )
            res.transitions[j] = None  # a teacher's episodes are written: let them go
        log.info("recorded teachers %d-%d of %d", start, stop - 1, len(teachers))


def split(n: int, train_fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A seeded shuffle of range(n), cut into floor(train_fraction * n) train and the rest val."""
    perm = rng.permutation(n)
    n_train = int(np.floor(train_fraction * n))
    return perm[:n_train], perm[n_train:]


def write_dataset(
    path: str | Path,
    rec: Recorded,
    teachers: Teachers,
    train_idx: np.ndarray,
    val_idx: np.ndarray,
    attrs: dict[str, Any],
) -> Path:
    """Write the split pairs and the teachers to `path` atomically (temp file + rename)."""
    src = {"obs": rec.obs, "act": rec.act, "teacher": rec.teacher, "step": rec.step}
    idx = {"train": train_idx, "val": val_idx}

    def slices(name: str, field: str) -> Iterator[np.ndarray]:
        for s in range(0, len(idx[name]), _WRITE_ROWS):  # no full shuffled copy in memory
            yield src[field][idx[name][s : s + _WRITE_ROWS]]

    columns = {k: (v.shape[1:], v.dtype) for k, v in src.items()}
    lengths = {k: len(v) for k, v in idx.items()}
    return _write_file(path, columns, lengths, slices, teachers, rec.returns, len(rec.obs), attrs)


def _write_file(
    path: str | Path,
    columns: dict[str, tuple[tuple[int, ...], Any]],
    lengths: dict[str, int],
    slices: Any,
    teachers: Teachers,
    returns: np.ndarray,
    n_pairs: int,
    attrs: dict[str, Any],
) -> Path:
    """Write the dataset file atomically (temp file, fsync, rename): for each split (train, val)
    and field (obs, act, teacher, step; `columns`: row shape and dtype) a dataset of
    `lengths[split]` rows filled from `slices(split, field)` (consecutive row blocks, in file
    order), then the teachers."""
    import h5py

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with h5py.File(tmp, "w") as f:
            for name in ("train", "val"):
                for field in ("obs", "act", "teacher", "step"):
                    shape, dtype = columns[field]
                    out = f.create_dataset(f"{field}_{name}", (lengths[name], *shape), dtype)
                    at = 0
                    for rows in slices(name, field):
                        out[at : at + len(rows)] = rows
                        at += len(rows)
            g = f.create_group("teachers")
            g.create_dataset("bodies", data=np.asarray(teachers.bodies, np.int8))
            g.create_dataset("params", data=np.asarray(teachers.params, np.float64))
            g.create_dataset("fitness", data=np.asarray(teachers.fitness, np.float64))
            g.create_dataset("cells", data=np.asarray(teachers.cells, np.int64))
            g.create_dataset("returns", data=returns)
            f.attrs["format"] = FORMAT
            f.attrs["n_pairs"] = n_pairs
            for k, v in attrs.items():
                f.attrs[k] = v if isinstance(v, str | int | float) else json.dumps(v)
            f.flush()
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()
    return path


SHUFFLE_ROWS = 1 << 13  # rows of a PairWriter's bucket (13 MB of observations)


class PairWriter:
    """A dataset file written from its pairs in recording order without holding them: the file
    `write_dataset` writes from the same pairs in memory, byte for byte.

    `append` adds a teacher's pairs to a scratch HDF5 file beside `path` (resizable datasets).
    `finish` shuffles and splits them as `build_dataset` always has (`_split_indices`), then
    shuffles on disk in two passes of sequential reads: it reads the scratch `rows` pairs at a
    time and puts each pair in the bucket of the `rows` output rows it goes to (a second scratch
    file), then writes the dataset file bucket by bucket, each read whole and put in its order.
    Scratch files are removed at the end of the block (`with PairWriter(path) as w`).

    Memory: the pairs of one `append`; in `finish`, about 5 KB for each of `rows` pairs (a block
    or a bucket read and its copies: 41 MiB measured at the default 8,192) and 24 bytes a pair
    of the dataset (each pair's teacher, step and bucket, and the shuffle). Disk: twice the
    dataset beside it, until `finish` ends.
    """

    _CHUNK_ROWS = 256  # rows per HDF5 chunk of the scratch file (0.4 MB of observations)

    def __init__(self, path: str | Path, rows: int | None = None) -> None:
        import h5py

        self.path = Path(path)
        self.rows = int(rows or SHUFFLE_ROWS)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.scratch = self.path.with_name(f".{self.path.name}.pairs-{os.getpid()}")
        self.buckets = self.path.with_name(f".{self.path.name}.buckets-{os.getpid()}")
        self._f = h5py.File(self.scratch, "w")
        self._obs, self._act = (
            self._f.create_dataset(
                name, (0, size), np.float64, maxshape=(None, size), chunks=(self._CHUNK_ROWS, size)
            )
            for name, size in (("obs", OBS_SIZE), ("act", ACT_SIZE))
        )
        self._teacher: list[np.ndarray] = []
        self._step: list[np.ndarray] = []
        self.n = 0

    def __enter__(self) -> PairWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def append(self, obs: np.ndarray, act: np.ndarray, teacher: int, step: np.ndarray) -> None:
        """Add the pairs obs (n, 201), act (n, 25), step (n,) of teacher `teacher`."""
        n = len(obs)
        for ds, rows in ((self._obs, obs), (self._act, act)):
            ds.resize(self.n + n, axis=0)
            ds[self.n :] = np.asarray(rows, np.float64)
        self._teacher.append(np.full(n, teacher, np.int32))
        self._step.append(np.asarray(step, np.int32))
        self.n += n

    def finish(
        self,
        teachers: Teachers,
        returns: np.ndarray,
        *,
        seed: int,
        train_fraction: float,
        attrs: dict[str, Any],
    ) -> Path:
        """Shuffle (SeedSequence(seed, (2,))), split and write the dataset file; returns its path.

        Raises:
            DatasetError: too few pairs to split.
        """
        import h5py

        train_idx, val_idx = _split_indices(self.n, seed, train_fraction)
        idx = {"train": train_idx, "val": val_idx}
        # bucket k holds the pairs of output rows [k * rows, (k + 1) * rows) of its split
        first = {"train": 0, "val": -(-len(train_idx) // self.rows)}
        where = np.empty(self.n, np.int64)  # pair i's bucket
        for name, ids in idx.items():
            where[ids] = first[name] + np.arange(len(ids)) // self.rows
        teacher, step = np.concatenate(self._teacher), np.concatenate(self._step)
        self._teacher, self._step = [], []
        with h5py.File(self.buckets, "w") as bf:
            sizes = np.bincount(where, minlength=first["val"] + 1)
            for k, size in enumerate(sizes):
                for field, width in (("obs", OBS_SIZE), ("act", ACT_SIZE)):
                    bf.create_dataset(f"{field}{k}", (size, width), np.float64)
            filled = np.zeros(len(sizes), np.int64)
            for s in range(0, self.n, self.rows):  # pass 1: recording order, sequential
                e = min(self.n, s + self.rows)
                obs, act, b = self._obs[s:e], self._act[s:e], where[s:e]
                order = np.argsort(b, kind="stable")  # by bucket, recording order within
                ks, starts = np.unique(b[order], return_index=True)
                for k, lo, hi in zip(ks, starts, [*starts[1:], len(order)], strict=True):
                    rows = order[lo:hi]
                    at = filled[k]
                    bf[f"obs{k}"][at : at + len(rows)] = obs[rows]
                    bf[f"act{k}"][at : at + len(rows)] = act[rows]
                    filled[k] += len(rows)
            del obs, act, where
            self._f.close()
            self._f = None
            self.scratch.unlink()

            def slices(name: str, field: str) -> Iterator[np.ndarray]:
                ids = idx[name]
                for j, s in enumerate(range(0, len(ids), self.rows)):  # pass 2: a bucket a time
                    want = ids[s : s + self.rows]
                    if field == "teacher":
                        yield teacher[want]
                    elif field == "step":
                        yield step[want]
                    else:  # the bucket holds its pairs in recording order: sorted `want`
                        rows = bf[f"{field}{first[name] + j}"][()]
                        yield rows[np.searchsorted(np.sort(want), want)]

            columns = {
                "obs": ((OBS_SIZE,), np.dtype(np.float64)),
                "act": ((ACT_SIZE,), np.dtype(np.float64)),
                "teacher": ((), np.dtype(np.int32)),
                "step": ((), np.dtype(np.int32)),
            }
            lengths = {k: len(v) for k, v in idx.items()}
            return _write_file(
                self.path, columns, lengths, slices, teachers, returns, self.n, attrs
            )

    def close(self) -> None:
        """Close and remove the scratch files."""
        f, self._f = self._f, None
        if f is not None:
            f.close()
        self.scratch.unlink(missing_ok=True)
        self.buckets.unlink(missing_ok=True)


def build_dataset(
    path: str | Path,
    task: str,
    teachers: Teachers,
    *,
    episodes: int,
    seed: int,
    train_fraction: float = 0.8,
    max_decisions: int | None = None,
    backend: str = DEFAULT_BACKEND,
    executor: Any = None,
    block: int = 32,
    attrs: dict[str, Any] | None = None,
) -> Path:
    """Record, shuffle (SeedSequence(seed, (2,))), split and write a dataset; returns its path.

    The file is `write_dataset` of `collect`'s pairs, array for array, but no more than a block
    of teachers' episodes is held at once (`PairWriter`).
    """
    meta = {"task": task, "spec": teachers.spec, "seed": int(seed), "episodes": int(episodes)}
    meta.update(attrs or {})
    returns = np.full((len(teachers), episodes), np.nan)
    with PairWriter(path) as w:
        for t, ret, obs, act, step in recorded_teachers(
            task,
            teachers,
            episodes=episodes,
            seed=seed,
            max_decisions=max_decisions,
            backend=backend,
            executor=executor,
            block=block,
        ):
            returns[t] = ret
            w.append(obs, act, t, step)
        if not len(teachers):
            raise DatasetError("no teacher was recorded")
        return w.finish(teachers, returns, seed=seed, train_fraction=train_fraction, attrs=meta)


def _split_indices(n: int, seed: int, train_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """The dataset's train / validation rows: a shuffle seeded by SeedSequence(seed, (2,))."""
    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(SHUFFLE_KEY,)))
    train_idx, val_idx = split(n, train_fraction, rng)
    if len(train_idx) == 0 or len(val_idx) == 0:
        raise DatasetError(
            f"{n} recorded pairs are too few to split {train_fraction:g} / "
            f"{1 - train_fraction:g}; record more episodes or decisions"
        )
    return train_idx, val_idx


def split_pairs(
    rec: Recorded, teachers: Teachers, *, seed: int, train_fraction: float = 0.8
) -> Dataset:
    """The dataset `build_dataset` would write from `rec`, in memory (the same shuffle and split):
    what `train.train_student` trains on without a run folder."""
    train_idx, val_idx = _split_indices(len(rec.obs), seed, train_fraction)
    return Dataset(
        obs_train=rec.obs[train_idx],
        act_train=rec.act[train_idx],
        teacher_train=rec.teacher[train_idx],
        obs_val=rec.obs[val_idx],
        act_val=rec.act[val_idx],
        teacher_val=rec.teacher[val_idx],
        teachers=teachers,
        teacher_returns=rec.returns,
        attrs={"seed": int(seed), "spec": teachers.spec, "n_pairs": len(rec.obs)},
    )


@dataclass
class Dataset:
    """A dataset file in memory (see the module docstring for the fields)."""

    obs_train: np.ndarray
    act_train: np.ndarray
    teacher_train: np.ndarray
    obs_val: np.ndarray
    act_val: np.ndarray
    teacher_val: np.ndarray
    teachers: Teachers
    teacher_returns: np.ndarray
    attrs: dict[str, Any]


def _read_teachers(f: Any) -> Teachers:
    """The teachers group of an open dataset file."""
    g = f["teachers"]
    return Teachers(
        bodies=g["bodies"][()],
        params=g["params"][()],
        fitness=g["fitness"][()],
        cells=g["cells"][()],
        spec=str(f.attrs.get("spec", "all")),
    )


def load_dataset(path: str | Path) -> Dataset:
    """Read a whole dataset file.

    Raises:
        DatasetError: missing, unreadable or not a morphdistill dataset (the message names it).
    """
    with _open(path) as f:
        return Dataset(
            obs_train=f["obs_train"][()],
            act_train=f["act_train"][()],
            teacher_train=f["teacher_train"][()],
            obs_val=f["obs_val"][()],
            act_val=f["act_val"][()],
            teacher_val=f["teacher_val"][()],
            teachers=_read_teachers(f),
            teacher_returns=f["teachers"]["returns"][()],
            attrs={k: (v.item() if hasattr(v, "item") else v) for k, v in f.attrs.items()},
        )


# ---- views of the global pairs for each student -------------------------------------------------


def to_tokens(obs: np.ndarray) -> np.ndarray:
    """Global views (B, 201) -> transformer tokens (B, 25, 9): each cell's 8 features + time."""
    from morphdistill.sim.observation import global_to_tokens

    return global_to_tokens(obs)


def active_mask(obs: np.ndarray) -> np.ndarray:
    """(B, 25) bool: the cells whose noisy one-hot index 3 or 4 exceeds 0.8 (actuators)."""
    cells = np.asarray(obs)[:, :-1].reshape(len(obs), GRID * GRID, CELL)
    return (cells[:, :, 3] > ACTIVE_THRESHOLD) | (cells[:, :, 4] > ACTIVE_THRESHOLD)


def local_views(obs: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Row i's 3x3 neighbourhood of cell `cells[i]` in global view `obs[i]` -> (M, 73).

    Neighbours in row offset -1..1 (outer), column offset -1..1 (inner) order; out-of-bounds ones
    are a noise-free empty cell, in-bounds ones keep their noise; the time signal comes last.
    """
    obs = np.asarray(obs, dtype=np.float64)
    cells = np.asarray(cells, dtype=np.int64)
    m = len(obs)
    padded = np.tile(_EMPTY, (m, GRID + 2, GRID + 2, 1))
    padded[:, 1:-1, 1:-1] = obs[:, :-1].reshape(m, GRID, GRID, CELL)
    r, c = np.divmod(cells, GRID)
    off = np.arange(3)
    rows = r[:, None, None] + off[None, :, None]
    cols = c[:, None, None] + off[None, None, :]
    win = padded[np.arange(m)[:, None, None], rows, cols]  # (M, 3, 3, 8)
    return np.concatenate([win.reshape(m, 9 * CELL), obs[:, -1:]], axis=1)


def modular_rows(obs: np.ndarray, act: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All modular rows of a batch of global pairs: one per active voxel, pair by pair, each in
    reading order -> (local views (M, 73), targets (M, 1)); the target is the teacher's output
    for that voxel."""
    pair, cell = np.nonzero(active_mask(obs))
    return local_views(np.asarray(obs)[pair], cell), np.asarray(act)[pair, cell][:, None]


class StudentData:
    """The global pairs as a student of `kind` sees them, sample by sample.

    global_fc: sample i is pair i, (201,) -> (25,). global_tx: pair i as tokens, (25, 9) -> (25,).
    modular_fc: sample i is the i-th (pair, active voxel) row, as in the authors' modular dataset
    (so uniform batches over samples weigh pairs by their number of actuators), (73,) -> (1,).
    """

    def __init__(self, kind: str, obs: np.ndarray, act: np.ndarray) -> None:
        from morphdistill.controllers.models import is_global

        if kind not in ("global_tx", "modular_fc") and not is_global(kind):
            raise ValueError(f"unknown student kind {kind!r}")
        self.kind = "global_fc" if is_global(kind) else kind  # wider / deeper: the same view
        self.obs = np.asarray(obs, dtype=np.float64)
        self.act = np.asarray(act, dtype=np.float64)
        if kind == "modular_fc":
            pair, cell = np.nonzero(active_mask(self.obs))
            self.pair, self.cell = pair.astype(np.int32), cell.astype(np.int8)
            self.n = len(pair)
        else:
            self.n = len(self.obs)

    def __len__(self) -> int:
        return self.n

    def batch(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(inputs, targets) float64 numpy arrays of samples `idx`."""
        idx = np.asarray(idx, dtype=np.int64)
        if self.kind == "global_fc":
            return self.obs[idx], self.act[idx]
        if self.kind == "global_tx":
            return to_tokens(self.obs[idx]), self.act[idx]
        pair, cell = self.pair[idx].astype(np.int64), self.cell[idx].astype(np.int64)
        return local_views(self.obs[pair], cell), self.act[pair, cell][:, None]


# ---- streaming: the pairs read from the file batch by batch --------------------------------------

_READ_ROWS = 1 << 10  # rows per slice of a pass over the file (bounds its memory: about 3 MB)


def dataset_sizes(path: str | Path) -> tuple[int, int, int]:
    """(training pairs N, validation pairs V, teachers T) of a dataset file, from its shapes (no
    data read).

    Raises:
        DatasetError: missing, unreadable or not a morphdistill dataset.
    """
    with _open(path) as f:
        shapes = (f["obs_train"].shape, f["obs_val"].shape, f["teachers"]["bodies"].shape)
        return tuple(int(shape[0]) for shape in shapes)


def read_pairs(
    path: str | Path, split: str, idx: np.ndarray | None = None, *, teacher_only: bool = False
) -> Any:
    """(obs (K, 201), act (K, 25)) float64 of the pairs `idx` (sorted, unique; None: all) of
    split `split` ("train" or "val") of a dataset file; with `teacher_only`, their teachers
    (K,) int32 only."""
    with _open(path) as f:
        sel = slice(None) if idx is None else np.asarray(idx, np.int64)
        if teacher_only:
            return f[f"teacher_{split}"][sel]
        return f[f"obs_{split}"][sel], f[f"act_{split}"][sel]


def _open_file(path: str | Path) -> Any:
    """The dataset file `path` open for reading (an h5py.File), checked to be one.

    Raises:
        DatasetError: missing, unreadable or not a morphdistill dataset (the message names it).
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"dataset file not found: {path}")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise DatasetError(f"cannot read dataset {path}: {exc}") from None
    if f.attrs.get("format") != FORMAT:
        f.close()
        raise DatasetError(f"{path} is not a {FORMAT} file")
    return f


@contextmanager
def _open(path: str | Path):
    """`_open_file` as a block; a missing member or a failed read is a DatasetError naming the
    file."""
    with _open_file(path) as f:
        try:
            yield f
        except (OSError, KeyError) as exc:
            raise DatasetError(f"cannot read dataset {path}: {exc}") from None


class StreamedData:
    """`StudentData` of one split of a dataset file, read from the file batch by batch.

    The same samples in the same order as `StudentData(kind, obs, act)` of the split's pairs
    (followed by the pairs `tail`, in memory: DAgger's), so a batch of sample indices gives the
    same arrays bit for bit. Memory: the pairs read ahead (`read_ahead`: the next batches'), and
    for the modular student the first voxel row of each pair (8 bytes a pair, from one pass over
    the file at start), not the pairs. Reads take the distinct pairs in increasing order (what
    HDF5 reads fastest) and put them back in the batch's order.

    Args:
        kind: the student (`StudentData`).
        path: the dataset file.
        split: "train" or "val".
        tail: (obs (K, 201), act (K, 25)) pairs after the file's, or None.
    """

    streamed = True

    def __init__(
        self,
        kind: str,
        path: str | Path,
        split: str = "train",
        tail: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        from morphdistill.controllers.models import is_global

        if kind not in ("global_tx", "modular_fc") and not is_global(kind):
            raise ValueError(f"unknown student kind {kind!r}")
        self.kind = "global_fc" if is_global(kind) else kind
        self.path, self.split = Path(path), split
        self._file = _open_file(self.path)
        try:
            self._obs, self._act = self._file[f"obs_{split}"], self._file[f"act_{split}"]
        except KeyError as exc:
            self.close()
            raise DatasetError(f"cannot read dataset {path}: {exc}") from None
        self.n_file = int(self._obs.shape[0])
        empty = (np.empty((0, OBS_SIZE)), np.empty((0, ACT_SIZE)))
        t_obs, t_act = tail if tail is not None else empty
        self.tail_obs = np.asarray(t_obs, np.float64)
        self.tail_act = np.asarray(t_act, np.float64)
        self.n_pairs = self.n_file + len(self.tail_obs)
        self._last: tuple[bytes, np.ndarray, np.ndarray] | None = None
        self._ahead: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if self.kind == "modular_fc":
            # starts[p]: the first voxel row of pair p (its active cells in reading order)
            self.starts = np.zeros(self.n_pairs + 1, np.int64)
            for s in range(0, self.n_file, _READ_ROWS):
                e = min(self.n_file, s + _READ_ROWS)
                self.starts[s + 1 : e + 1] = active_mask(self._obs[s:e]).sum(1)
            self.starts[self.n_file + 1 :] = active_mask(self.tail_obs).sum(1)
            np.cumsum(self.starts, out=self.starts)
            self.n = int(self.starts[-1])
        else:
            self.n = self.n_pairs

    def __len__(self) -> int:
        return self.n

    def close(self) -> None:
        """Close the file (the object cannot read after)."""
        f, self._file = getattr(self, "_file", None), None
        if f is not None:
            f.close()

    def pair_of(self, idx: np.ndarray) -> np.ndarray:
        """The pair index of each sample `idx`."""
        idx = np.asarray(idx, dtype=np.int64)
        if self.kind != "modular_fc":
            return idx
        return np.searchsorted(self.starts, idx, side="right") - 1

    def read_ahead(self, idx: np.ndarray) -> None:
        """Read the pairs of the samples `idx` (the next batches', any shape) in one pass over
        the file and keep them until the next call: one HDF5 selection for many batches costs
        about what one for a batch costs."""
        self._ahead = None
        uniq = np.unique(self.pair_of(np.ravel(idx)))
        self._ahead = (uniq, *self._read(uniq))

    def pairs(self, pair: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(obs (B, 201), act (B, 25)) float64 of pair indices `pair` (any order, repeats)."""
        pair = np.asarray(pair, dtype=np.int64)
        key = pair.tobytes()
        if self._last is not None and self._last[0] == key:  # the mask of the batch just read
            return self._last[1], self._last[2]
        obs, act = None, None
        if self._ahead is not None:  # served from the pairs read ahead, if it holds them all
            ids, a_obs, a_act = self._ahead
            at = np.minimum(np.searchsorted(ids, pair), len(ids) - 1)
            if len(ids) and np.array_equal(ids[at], pair):
                obs, act = a_obs[at], a_act[at]
        if obs is None:
            obs, act = self._read(pair)
        self._last = (key, obs, act)
        return obs, act

    def _read(self, pair: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`pairs` from the file (and the tail), without the caches."""
        obs = np.empty((len(pair), OBS_SIZE))
        act = np.empty((len(pair), ACT_SIZE))
        disk = pair < self.n_file
        if disk.any():
            uniq, back = np.unique(pair[disk], return_inverse=True)
            if uniq[-1] - uniq[0] + 1 == len(uniq):  # a run of rows: one slice
                sel = slice(int(uniq[0]), int(uniq[-1]) + 1)
                obs[disk], act[disk] = self._obs[sel][back], self._act[sel][back]
            else:
                obs[disk], act[disk] = self._obs[uniq][back], self._act[uniq][back]
        if not disk.all():
            obs[~disk] = self.tail_obs[pair[~disk] - self.n_file]
            act[~disk] = self.tail_act[pair[~disk] - self.n_file]
        return obs, act

    def batch(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(inputs, targets) float64 numpy arrays of samples `idx`, as `StudentData.batch`."""
        idx = np.asarray(idx, dtype=np.int64)
        if self.kind != "modular_fc":
            obs, act = self.pairs(idx)
            return (obs if self.kind == "global_fc" else to_tokens(obs)), act
        pair = self.pair_of(idx)
        obs, act = self.pairs(pair)
        # the k-th active cell of its pair (reading order): where the running count passes k
        k = idx - self.starts[pair]
        cell = np.argmax(np.cumsum(active_mask(obs), axis=1) > k[:, None], axis=1)
        return local_views(obs, cell), act[np.arange(len(idx)), cell][:, None]


def load_teachers(path: str | Path) -> Teachers:
    """Only the teachers of a dataset file (bodies, params, fitness, cells), not its pairs."""
    import h5py

    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"dataset file not found: {path}")
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("format") != FORMAT:
                raise DatasetError(f"{path} is not a {FORMAT} file")
            return _read_teachers(f)
    except (OSError, KeyError) as exc:
        raise DatasetError(f"cannot read dataset {path}: {exc}") from None


def load_round(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(obs, labels, teacher) of a DAgger round file (written by `distill.dagger`).

    Here, not in `dagger`, so that `train` reads the aggregated pairs without importing the loop
    that calls it (no import circle).
    """
    with np.load(path, allow_pickle=False) as f:
        return f["obs"], f["act"], f["teacher"]
