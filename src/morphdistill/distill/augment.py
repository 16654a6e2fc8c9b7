"""Training pairs on bodies that are no teacher's: remedies aimed at zero-shot control.

Behaviour cloning shows the student only its teachers' bodies; an unseen body is, for the student,
an input it never saw. Two ways to show it more bodies, each labelled by a teacher:

* **Morphological augmentation** (`cfg.augment` > 0): before training, each teacher's body gets
  `augment` one-voxel neighbours (`neighbours`: a voxel removed, or one of the four materials
  added next to the body; valid, no teacher's body, distinct), and the teacher's own controller is
  recorded on each for `augment_episodes` noisy episodes, exactly as the teachers' pairs are
  recorded (noisy observation, noisy action). The pairs go to `RUN/augment.npz`.
* **DAgger between teachers** (`cfg.dagger_bodies` = "between" or "both", with `dagger_iters`):
  the DAgger rounds (`distill.dagger`) roll the student out on the bodies on one-voxel paths
  between `dagger_pairs` random teacher pairs (`distill.unseen.unseen_bodies`, the unseen study's
  own construction) and label each observation with the noise-free action of the closest
  teacher (Hamming distance; the fitter on ties), the baseline of the unseen study.

Both files hold the bodies they were recorded on (`bodies` (M, 5, 5) int8, shifted bottom-left,
and `body` (n,) per pair), so `distill.run.trained_bodies` can tell which test bodies a student
has seen: the unseen study reports a remedy on the bodies it never trained on as well.
Streams: SeedSequence(seed, (8, 0)) picks the neighbours, (8, 1) is the recorded episodes'
noise, (8, 2) picks the teacher pairs of the between-teacher bodies.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill import bodies as B
from morphdistill.distill.config import DistillConfig

log = logging.getLogger("morphdistill.distill")

AUGMENT_KEY = 8
AUGMENT_FILE = "augment.npz"


def augment_path(run: str | Path) -> Path:
    """`RUN/augment.npz`."""
    return Path(run) / AUGMENT_FILE


def body_keys(bodies: np.ndarray) -> set[bytes]:
    """The translation-free keys of bodies (N, 5, 5)."""
    return {B.body_key(B.shift_bottom_left(b)) for b in bodies}


def edits(body: np.ndarray) -> list[np.ndarray]:
    """Every body one voxel away: a voxel removed, or a material (1-4) put in an empty cell
    4-adjacent to the body. Not checked for validity."""
    body = np.asarray(body, np.int8)
    out = []
    filled = body > 0
    near = np.zeros_like(filled)
    near[1:] |= filled[:-1]
    near[:-1] |= filled[1:]
    near[:, 1:] |= filled[:, :-1]
    near[:, :-1] |= filled[:, 1:]
    for r, c in zip(*np.nonzero(filled | near), strict=True):
        if filled[r, c]:
            b = body.copy()
            b[r, c] = 0
            out.append(b)
        else:
            for m in range(1, B.N_MATERIALS):
                b = body.copy()
                b[r, c] = m
                out.append(b)
    return out


def neighbours(
    bodies: np.ndarray, per_body: int, rng: np.random.Generator, exclude: set[bytes] = frozenset()
) -> tuple[np.ndarray, np.ndarray]:
    """Up to `per_body` valid one-voxel neighbours of each body (N, 5, 5), none of them in
    `exclude` or among `bodies` (up to translation), all distinct.

    Returns (neighbours (M, 5, 5) int8 shifted bottom-left, source (M,) the body each came from).
    """
    seen = set(exclude) | body_keys(bodies)
    out, source = [], []
    for i, body in enumerate(bodies):
        cands = []
        for b in edits(body):
            if not B.is_valid(b, B.MIN_ACTUATORS):
                continue
            canon = B.shift_bottom_left(b)
            if B.body_key(canon) not in seen:
                cands.append(canon)
        # a body reached from two edits appears twice here: keep its first copy
        uniq = list({B.body_key(c): c for c in reversed(cands)}.values())[::-1]
        for k in rng.permutation(len(uniq))[:per_body]:
            seen.add(B.body_key(uniq[k]))
            out.append(uniq[k])
            source.append(i)
    return np.array(out, np.int8).reshape(-1, 5, 5), np.array(source, np.int64)


def between_bodies(teachers: Any, pairs: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The bodies on one-voxel paths between `pairs` random teacher pairs that are no teacher's
    body, and the closest teacher of each: (bodies (M, 5, 5), closest (M,))."""
    from morphdistill.distill.unseen import unseen_bodies

    rng = np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(AUGMENT_KEY, 2)))
    u = unseen_bodies(teachers.bodies, teachers.fitness, pairs, rng)
    return u.bodies, u.closest


def record_augment(
    run: str | Path, task: str, teachers: Any, cfg: DistillConfig, executor: Any = None
) -> Path:
    """Record (once) the teachers on their neighbours; returns `RUN/augment.npz`.

    A neighbour whose episodes fail (an unstable body) is left out and logged."""
    from morphdistill.evaluation import evaluate
    from morphdistill.fileio import atomic_write_bytes

    path = augment_path(run)
    if path.is_file():
        return path
    rng = np.random.default_rng(np.random.SeedSequence(cfg.seed, spawn_key=(AUGMENT_KEY, 0)))
    bodies, source = neighbours(teachers.bodies, cfg.augment, rng)
    if len(bodies) == 0:  # e.g. one teacher whose every edit breaks the validity rule
        from morphdistill.distill.dataset import DatasetError

        raise DatasetError(
            "augment: no teacher's body has a valid one-voxel neighbour that is no teacher's "
            "body; set augment = 0"
        )
    res = evaluate(
        task,
        list(bodies),
        np.asarray(teachers.params, np.float64)[source],
        kind="global_fc",
        repeats=cfg.augment_episodes,
        seed=np.random.SeedSequence(cfg.seed, spawn_key=(AUGMENT_KEY, 1)),
        executor=executor,
        record=True,
        backend=cfg.backend,
        max_decisions=cfg.max_decisions or None,
    )
    obs, act, who, step, body = [], [], [], [], []
    failed = 0
    for m in range(len(bodies)):
        if res.errors[m] is not None:
            failed += 1
            continue
        for o, a in res.transitions[m]:
            obs.append(np.asarray(o, np.float64))
            act.append(np.asarray(a, np.float64))
            who.append(np.full(len(o), source[m], np.int32))
            step.append(np.arange(len(o), dtype=np.int32))
            body.append(np.full(len(o), m, np.int32))
    log.info(
        "augment: %d neighbours of %d teachers recorded (%d left out: failed), %d pairs",
        len(bodies) - failed,
        len(teachers),
        failed,
        sum(len(o) for o in obs),
    )
    arrays = {
        "obs": np.concatenate(obs),
        "act": np.concatenate(act),
        "teacher": np.concatenate(who),
        "step": np.concatenate(step),
        "body": np.concatenate(body),
        "bodies": bodies,
        "returns": res.returns,
    }
    return atomic_write_bytes(path, lambda fh: np.savez(fh, **arrays))
