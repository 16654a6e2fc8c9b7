"""DAgger (Ross et al. 2011) for policy distillation: train on the student's own states.

Behaviour cloning trains the student on the states its teachers visit; a student that errs a little
drifts to states no teacher showed it, where it errs more (compounding error). DAgger rounds fix
that: after the first training (`cfg.steps`, the paper's recipe), each round r = 1..`dagger_iters`

1. rolls the current student out on the round's bodies, `dagger_episodes` noisy episodes each
   (noise stream SeedSequence(seed, (7, r))): every teacher's body (`dagger_bodies` =
   "teachers"), the bodies between teacher pairs (`"between"`, `distill.augment.between_bodies`)
   or both,
2. labels every observation the student saw with the noise-free action of that body's teacher
   (the closest teacher for a body between teachers; `label`: the teacher's Global FC on the
   recorded noisy observation),
3. adds these pairs to the training pairs (all rounds so far, aggregated) and
4. trains on for `dagger_steps` Adam steps (same optimizer, same batch generator).

Round r's pairs are written to `RUN/dagger/round-RRR.npz` (atomically) before its training, and
training checkpoints as usual, so an interrupted run resumes where it stopped and ends on the same
student as an uninterrupted one (tested). Validation stays the teachers' held-out pairs.
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill.distill.config import DistillConfig

log = logging.getLogger("morphdistill.distill")

DAGGER_KEY = 7
ROUND_DIR = "dagger"


def round_path(run: str | Path, r: int) -> Path:
    """`RUN/dagger/round-RRR.npz`."""
    return Path(run) / ROUND_DIR / f"round-{r:03d}.npz"


def label(teacher_params: np.ndarray, teacher: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """The noise-free action (n, 25) of teacher `teacher[i]` (rows of `teacher_params`) on
    observation `obs[i]`."""
    from morphdistill.controllers import global_fc_forward

    teacher = np.asarray(teacher, np.int64)
    return global_fc_forward(np.asarray(teacher_params, np.float64)[teacher], obs)


def round_bodies(teachers: Any, cfg: DistillConfig) -> tuple[np.ndarray, np.ndarray]:
    """The bodies every DAgger round rolls the student out on and the teacher that labels each:
    (bodies (M, 5, 5), labeller (M,) index into the teachers), after `cfg.dagger_bodies`."""
    from morphdistill.distill.augment import between_bodies

    own = (np.asarray(teachers.bodies, np.int8), np.arange(len(teachers), dtype=np.int64))
    if cfg.dagger_bodies == "teachers":
        return own
    far = between_bodies(teachers, cfg.dagger_pairs, cfg.seed)
    if cfg.dagger_bodies == "between":
        return far
    return np.concatenate([own[0], far[0]]), np.concatenate([own[1], far[1]])


def collect_round(
    task: str,
    teachers: Any,
    kind: str,
    student: np.ndarray,
    cfg: DistillConfig,
    r: int,
    executor: Any = None,
) -> dict[str, np.ndarray]:
    """Roll the student out on the round's bodies (`round_bodies`) and label its observations."""
    from morphdistill.evaluation import evaluate

    bodies, labeller = round_bodies(teachers, cfg)
    n = len(bodies)
    res = evaluate(
        task,
        list(bodies),
        np.tile(np.asarray(student, np.float64), (n, 1)),
        kind=kind,
        repeats=cfg.dagger_episodes,
        seed=np.random.SeedSequence(cfg.seed, spawn_key=(DAGGER_KEY, r)),
        executor=executor,
        record=True,
        backend=cfg.backend,
        max_decisions=cfg.max_decisions or None,
    )
    for t, err in enumerate(res.errors):
        if err is not None:
            raise RuntimeError(
                f"DAgger round {r}: the student's episodes on body {t} failed: {err}"
            )
    obs, body, step = [], [], []
    for t in range(n):
        for o, _ in res.transitions[t]:
            obs.append(o)
            body.append(np.full(len(o), t, np.int32))
            step.append(np.arange(len(o), dtype=np.int32))
    obs_a = np.concatenate(obs)
    body_a = np.concatenate(body)
    who_a = labeller[body_a].astype(np.int32)
    return {
        "obs": obs_a,
        "act": label(teachers.params, who_a, obs_a),
        "teacher": who_a,
        "step": np.concatenate(step),
        "body": body_a,
        "bodies": np.asarray(bodies, np.int8),
        "returns": res.returns,
    }


def save_round(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    from morphdistill.fileio import atomic_write_bytes

    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write_bytes(path, lambda fh: np.savez(fh, **arrays))


def run_dagger(
    run: str | Path,
    task: str,
    cfg: DistillConfig,
    *,
    resume: bool,
    executor: Any = None,
    extra: list | None = None,
):
    """Train (the paper's phase, `cfg.steps`), then `cfg.dagger_iters` DAgger rounds; resumable.
    `extra`: files of pairs trained on from the start (the augmentation's), before the rounds'.

    Returns the final `TrainResult`.
    """
    from morphdistill.controllers import ControllerFileError, load_controller
    from morphdistill.distill.dataset import load_teachers
    from morphdistill.distill.train import (
        DATASET_FILE,
        STUDENT_FILE,
        checkpoint_steps,
        train,
    )

    run = Path(run)
    base = list(extra or [])
    teachers = load_teachers(run / DATASET_FILE)
    done = max(checkpoint_steps(run), default=0) if resume else 0
    result = None
    if done < cfg.steps or cfg.dagger_iters == 0:
        result = train(run, cfg, resume=resume, extra=base or None)
    for r in range(1, cfg.dagger_iters + 1):
        target = cfg.steps + r * cfg.dagger_steps
        path = round_path(run, r)
        last = r == cfg.dagger_iters
        if done >= target and path.is_file() and not last:
            continue  # this round was trained before the interruption
        if not path.is_file():
            before = target - cfg.dagger_steps
            try:
                kind, params, meta = load_controller(run / STUDENT_FILE)
            except ControllerFileError:  # lost: rebuild it from the checkpoint
                meta = {}
            if meta.get("steps") != before:  # the student of step `before`, from its checkpoint
                prev = base + [round_path(run, k) for k in range(1, r)]
                train(run, dataclasses.replace(cfg, steps=before), resume=True, extra=prev)
                kind, params, meta = load_controller(run / STUDENT_FILE)
            arrays = collect_round(task, teachers, kind, params, cfg, r, executor)
            log.info(
                "DAgger round %d: %d student pairs labelled, student mean return %.4f",
                r,
                len(arrays["obs"]),
                float(np.nanmean(arrays["returns"])),
            )
            save_round(path, arrays)
        rounds = base + [round_path(run, k) for k in range(1, r + 1)]
        result = train(run, dataclasses.replace(cfg, steps=target), resume=True, extra=rounds)
    return result
