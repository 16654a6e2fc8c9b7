"""The distillation run folder: select teachers, record the dataset, train; resume.

A run folder holds::

    RUN/config.json      kind "distill", the map run, its task, the resolved config, versions
    RUN/log.txt          the run's log, appended across resumes
    RUN/dataset.h5       the recorded pairs and the teachers (see `dataset`)
    RUN/metrics.jsonl    one line per validation: step, train_loss, val_loss, wall_time
    RUN/checkpoints/     ckpt-SSSSSSSSS.pt, the newest `keep_checkpoints`
    RUN/student.npz      the student, a `morphdistill.controllers` file
    RUN/loss.png         the loss curves
    RUN/assessment.json, RUN/assessment.png   written by `morphdistill assess`
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from morphdistill.distill.config import (
    DistillConfig,
    DistillConfigError,
    config_from_dict,
    config_to_dict,
)
from morphdistill.distill.dataset import PAIR_BYTES
from morphdistill.distill.train import DATASET_FILE, TrainResult, checkpoint_steps, train
from morphdistill.errors import MorphdistillError
from morphdistill.runs import CONFIG_FILE, run_log, versions, write_config

log = logging.getLogger("morphdistill.distill")

KIND = "distill"


class DistillRunError(MorphdistillError, ValueError):
    """A run folder that cannot be created, read or resumed; the message says what to do."""


def read_run(run: str | Path) -> tuple[dict[str, Any], DistillConfig]:
    """(config.json document, config) of a distillation run folder.

    Raises:
        DistillRunError: not a distillation run folder, or its config is unreadable.
    """
    from morphdistill.runs import read_run_doc

    doc, path = read_run_doc(
        run, KIND, "a distillation run", "morphdistill distill --out", DistillRunError
    )
    try:
        return doc, config_from_dict(DistillConfig, doc["config"], str(path))
    except (KeyError, TypeError, DistillConfigError) as exc:
        raise DistillRunError(f"cannot read {path}: {exc}") from None


def _record(run: Path, doc: dict, cfg: DistillConfig, teachers, executor: Any) -> None:
    from morphdistill.distill.dataset import build_dataset

    log.info("recording %d teachers x %d episodes", len(teachers), cfg.episodes)
    if doc.get("recordings"):
        from morphdistill.distill.recordings import dataset_from_store, record_teachers

        keys = record_teachers(
            doc["recordings"],
            doc["task"],
            teachers,
            episodes=cfg.episodes,
            seed=cfg.seed,
            max_decisions=cfg.max_decisions or None,
            backend=cfg.backend,
            executor=executor,
        )
        dataset_from_store(
            run / DATASET_FILE,
            doc["recordings"],
            keys,
            teachers,
            seed=cfg.seed,
            train_fraction=cfg.train_fraction,
            attrs={
                "task": doc["task"],
                "map": doc["map"],
                "config": config_to_dict(cfg),
                "versions": doc["versions"],
            },
        )
        return
    build_dataset(
        run / DATASET_FILE,
        doc["task"],
        teachers,
        episodes=cfg.episodes,
        seed=cfg.seed,
        train_fraction=cfg.train_fraction,
        max_decisions=cfg.max_decisions or None,
        backend=cfg.backend,
        executor=executor,
        block=cfg.collect_block,
        attrs={"map": doc["map"], "config": config_to_dict(cfg), "versions": doc["versions"]},
    )


def _train_run(run: Path, doc: dict, cfg: DistillConfig, *, resume: bool, executor: Any):
    """Train the student; with `cfg.augment`, on the teachers' neighbours too (recorded once,
    `distill.augment`); with `cfg.dagger_iters`, then the DAgger rounds (`distill.dagger`)."""
    extra = None
    if cfg.augment:
        from morphdistill.distill.augment import record_augment
        from morphdistill.distill.dataset import load_teachers

        teachers = load_teachers(run / DATASET_FILE)
        extra = [record_augment(run, doc["task"], teachers, cfg, executor)]
    if cfg.dagger_iters:
        from morphdistill.distill.dagger import run_dagger

        return run_dagger(run, doc["task"], cfg, resume=resume, executor=executor, extra=extra)
    return train(run, cfg, resume=resume, extra=extra)


def _executor(spec: Any, workers: int | None, address: str | None) -> tuple[Any, bool]:
    from morphdistill.evaluation.executors import open_executor

    return open_executor(spec, workers, address)


def check_before_writing(cfg: DistillConfig, n_teachers: int, recordings: Any = None) -> None:
    """What a new run (or a resume) can check before its first write: the device, the dataset's
    memory, the recordings folder.

    Raises:
        DistillRunError: `device = cuda` without a GPU, a dataset larger than this machine's
            memory, DAgger between teachers with fewer than two, or a recordings path that is a
            file.
    """
    from morphdistill import validation as V
    from morphdistill.distill.train import TrainError, resolve_device

    if cfg.dagger_iters and cfg.dagger_bodies != "teachers" and n_teachers < 2:
        # found out only after the first training otherwise: the bodies come from teacher pairs
        raise DistillRunError(
            f"dagger_bodies = {cfg.dagger_bodies!r} needs at least 2 teachers (the bodies lie "
            f"between teacher pairs); this run has {n_teachers}"
        )

    try:
        resolve_device(cfg.device)
    except TrainError as exc:
        raise DistillRunError(str(exc)) from None
    decisions = cfg.max_decisions or V.TASK_DECISIONS
    V.check_memory(
        DistillRunError,
        f"the dataset ({n_teachers:,} teachers x {cfg.episodes:,} episodes x {decisions} "
        "decisions)",
        n_teachers * cfg.episodes * decisions * PAIR_BYTES,
        "record fewer episodes (--episodes) or select fewer teachers (--teachers)",
    )
    if recordings is not None:
        # not check_new_folder: a study keeps its shared store inside its own run folder (the CLI
        # refuses a --recordings inside another run's folder)
        if Path(recordings).exists() and not Path(recordings).is_dir():
            raise DistillRunError(f"--recordings {recordings}: expected a folder; it is a file")
        try:
            V.check_writable(recordings, "--recordings", folder=True)
        except V.UsageError as exc:
            raise DistillRunError(str(exc)) from None


def run_distill(
    out: str | Path,
    map_run: str | Path | Sequence[str | Path],
    cfg: DistillConfig,
    *,
    recordings: str | Path | None = None,
    executor: Any = "serial",
    workers: int | None = None,
    address: str | None = None,
) -> TrainResult:
    """Create run folder `out`: select the teachers of `map_run`, record the dataset, train.

    `map_run` is one run folder or several: explore maps (their elites) and evolve runs (each
    run's champion on its body), pooled before `cfg.teachers` selects. With `recordings` (a
    folder, see `distill.recordings`), each teacher's episodes are recorded once into that store
    and reused by every later run that names the same store: the 81 fixed-body combinations of
    the paper's Fig. 4 then replay each of the 12 champions once. `executor` is a name
    (`make_executor`, with `workers`, `address`) or an open executor, used and left open.

    Everything is checked (map, teacher spec, selection) before anything is written.

    Raises:
        DistillRunError: `out` already holds a run.
        TeacherError: a missing map run, a bad spec or an empty selection.
    """
    from morphdistill.distill.teachers import map_task, select_teachers

    out = Path(out)
    if (out / CONFIG_FILE).exists():
        raise DistillRunError(f"{out} already holds a run; continue it with --resume {out}")
    runs = [map_run] if isinstance(map_run, str | Path) else list(map_run)
    runs = [Path(r).resolve() for r in runs]
    task = map_task(runs)
    teachers = select_teachers(runs, cfg.teachers)
    check_before_writing(cfg, len(teachers), recordings)
    out.mkdir(parents=True, exist_ok=True)
    doc = {
        "kind": KIND,
        "map": str(runs[0]) if len(runs) == 1 else [str(r) for r in runs],
        "task": task,
        "n_teachers": len(teachers),
        "config": config_to_dict(cfg),
        "versions": versions("distill"),
    }
    if recordings is not None:
        doc["recordings"] = str(Path(recordings).resolve())
    write_config(out, doc)
    with run_log(out, log):
        log.info("new run: %d teachers (%s) from %s", len(teachers), cfg.teachers, doc["map"])
        from morphdistill.distill.dataset import DatasetError

        ex, owned = _executor(executor, workers, address)
        try:
            try:
                _record(out, doc, cfg, teachers, ex)
            except DatasetError as exc:
                raise DatasetError(
                    f"{exc}; {out} is kept: continue it with --resume {out}"
                ) from None
            return _train_run(out, doc, cfg, resume=False, executor=ex)
        finally:
            if owned:
                ex.close()


def resume_distill(
    run: str | Path,
    *,
    steps: int | None = None,
    executor: Any = "serial",
    workers: int | None = None,
    address: str | None = None,
    device: str | None = None,
    torch_threads: int | None = None,
) -> TrainResult:
    """Continue a run: record the dataset if it is missing (same seed, same pairs), then train from
    the newest readable checkpoint. `steps` extends (never shrinks below the checkpoint) the run.

    `device` and `torch_threads` only say where and how the training runs; given, they replace the
    run's (recorded in its config.json). The last bits of a float reduction can differ across
    devices and thread counts, so the result is then that of a run trained that way."""
    from morphdistill.distill.teachers import select_teachers

    run = Path(run)
    doc, cfg = read_run(run)
    changes: dict[str, Any] = {}
    if steps is not None and steps != cfg.steps:
        done = max(checkpoint_steps(run), default=0)
        if steps < done:
            raise DistillRunError(
                f"--steps {steps} is below the run's newest checkpoint (step {done}); a run cannot "
                "shrink"
            )
        changes["steps"] = steps
    if device is not None and device != cfg.device:
        changes["device"] = device
    if torch_threads is not None and torch_threads != cfg.torch_threads:
        changes["torch_threads"] = torch_threads
    if changes:
        try:
            cfg = dataclasses.replace(cfg, **changes)
        except DistillConfigError as exc:
            raise DistillRunError(str(exc)) from None
    check_before_writing(cfg, int(doc.get("n_teachers") or 0), doc.get("recordings"))
    if changes:
        doc["config"] = config_to_dict(cfg)
        write_config(run, doc)
    with run_log(run, log):
        ex, owned = _executor(executor, workers, address)
        try:
            if not (run / DATASET_FILE).is_file():
                log.info("dataset missing: recording it again")
                teachers = select_teachers(doc["map"], cfg.teachers)
                _record(run, doc, cfg, teachers, ex)
            return _train_run(run, doc, cfg, resume=True, executor=ex)
        finally:
            if owned:
                ex.close()


# Config fields that decide the recorded dataset: a forked run must share them with its source.
RECORDING_FIELDS = (
    "teachers",
    "episodes",
    "max_decisions",
    "train_fraction",
    "collect_block",
    "seed",
    "backend",
)


def fork_run(src: str | Path, out: str | Path, cfg: DistillConfig) -> Path:
    """A new run folder `out` that trains with `cfg` on the dataset of run `src` (hard-linked,
    or copied across file systems): training-only remedies compared on the very same pairs.
    Train it with `resume_distill(out)`.

    Raises:
        DistillRunError: `out` holds a run, `src` has no dataset, or `cfg` differs from the
            source's config in a field that decides the recording (`RECORDING_FIELDS`).
    """
    import os
    import shutil

    src, out = Path(src), Path(out)
    doc, src_cfg = read_run(src)
    if (out / CONFIG_FILE).exists():
        raise DistillRunError(f"{out} already holds a run; continue it with --resume {out}")
    differ = [f for f in RECORDING_FIELDS if getattr(cfg, f) != getattr(src_cfg, f)]
    if differ:
        raise DistillRunError(
            f"cannot reuse the dataset of {src}: {', '.join(differ)} differ from its config"
        )
    if not (src / DATASET_FILE).is_file():
        raise DistillRunError(f"{src} has no {DATASET_FILE} to reuse")
    out.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src / DATASET_FILE, out / DATASET_FILE)
    except OSError:
        shutil.copyfile(src / DATASET_FILE, out / DATASET_FILE)
    new = dict(doc, config=config_to_dict(cfg), versions=versions("distill"), dataset_from=str(src))
    write_config(out, new)
    return out


def trained_bodies(run: str | Path) -> set[bytes]:
    """The translation-free keys of every body whose pairs the student of `run` trained on: its
    teachers' bodies, its augmentation's neighbours and its DAgger rounds' bodies."""
    import numpy as np

    from morphdistill.distill.augment import augment_path, body_keys
    from morphdistill.distill.dagger import ROUND_DIR
    from morphdistill.distill.dataset import load_teachers

    run = Path(run)
    keys = body_keys(load_teachers(run / DATASET_FILE).bodies)
    for path in [augment_path(run), *sorted((run / ROUND_DIR).glob("round-*.npz"))]:
        if path.is_file():
            with np.load(path, allow_pickle=False) as f:
                if "bodies" in f.files:
                    keys |= body_keys(f["bodies"])
    return keys
