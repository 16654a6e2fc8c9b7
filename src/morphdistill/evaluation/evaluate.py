"""Fitness of a batch of (body, controller) pairs: the one call every stage uses."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from morphdistill.bodies import validate
from morphdistill.sim import DEFAULT_BACKEND, TaskSpec, get_task, rollout


@dataclass
class EvalResult:
    """Per (body, repeat) outcomes of `evaluate`.

    Attributes:
        returns: (B, R) float64 episode returns; NaN where the item failed.
        decisions: (B, R) int64 decisions used (-1 where failed).
        reached_goal: (B, R) bool.
        unstable: (B, R) bool.
        errors: B entries, None or the reason the body's evaluation failed.
        env_steps: simulation steps used in total.
        transitions: with `record`, [b][r] -> (obs (T, 201), act (T, 25)).
    """

    returns: np.ndarray
    decisions: np.ndarray
    reached_goal: np.ndarray
    unstable: np.ndarray
    errors: list[str | None]
    env_steps: int
    transitions: list[list[tuple[np.ndarray, np.ndarray]]] | None = None

    @property
    def fitness(self) -> np.ndarray:
        """(B,) mean return over repeats (the paper's fitness); NaN for failed bodies."""
        return self.returns.mean(axis=1)


def joint_fitness(fitness: np.ndarray, how: str = "min") -> np.ndarray:
    """Combine an (N, K) matrix (controller x body) into (N,): min (the paper), mean or max."""
    fitness = np.asarray(fitness, dtype=np.float64)
    if fitness.ndim != 2:
        raise ValueError(f"joint fitness takes an (N, K) matrix; got shape {fitness.shape}")
    funcs = {"min": np.min, "mean": np.mean, "max": np.max}
    if how not in funcs:
        raise ValueError(f"joint fitness must be one of min, mean, max; got {how!r}")
    return funcs[how](fitness, axis=1)


def _seed_root(seed: int | np.random.SeedSequence) -> np.random.SeedSequence:
    if isinstance(seed, np.random.SeedSequence):
        return seed
    return np.random.SeedSequence(int(seed))


def item_seed(root: np.random.SeedSequence, body: int, repeat: int) -> np.random.SeedSequence:
    """The noise stream of (body, repeat): a child of `root`, whatever the batching."""
    return np.random.SeedSequence(root.entropy, spawn_key=(*root.spawn_key, body, repeat))


@dataclass(frozen=True)
class _Chunk:
    task: TaskSpec
    kind: str
    bodies: np.ndarray  # (n, 5, 5) one row per (body, repeat) item
    params: np.ndarray  # (U, P) the distinct controllers of the chunk's items
    which: np.ndarray  # (n,) row of `params` of each item
    seeds: tuple[tuple[int, tuple[int, ...]], ...]  # (entropy, spawn_key) per item
    backend: str
    max_decisions: int | None
    record: bool


def _run_chunk(chunk: _Chunk):
    from morphdistill.evaluation.policies import make_policy

    rngs = [np.random.default_rng(np.random.SeedSequence(e, spawn_key=k)) for e, k in chunk.seeds]
    policy = make_policy(chunk.kind, chunk.params, list(chunk.bodies), which=chunk.which)
    return rollout(
        chunk.task,
        list(chunk.bodies),
        policy,
        rngs,
        backend=chunk.backend,
        max_decisions=chunk.max_decisions,
        record=chunk.record,
    )


def _groups(bodies: list[np.ndarray], size: int, workers: int) -> list[list[int]]:
    """The bodies of each work item. With a pool, bodies go largest first (voxels as the cost
    proxy), so the pool's last items are its smallest and no worker waits long for the last one
    at the end of a batch; results do not depend on the grouping (per-item seeds)."""
    order = list(range(len(bodies)))
    if workers > 1:
        order.sort(key=lambda b: -int(np.count_nonzero(bodies[b])))  # stable
    return [order[s : s + size] for s in range(0, len(order), size)]


def evaluate(
    task: str | TaskSpec,
    bodies: Sequence[np.ndarray] | np.ndarray,
    params: np.ndarray,
    *,
    kind: str = "global_fc",
    repeats: int = 5,
    seed: int | np.random.SeedSequence = 0,
    executor=None,
    record: bool = False,
    backend: str = DEFAULT_BACKEND,
    max_decisions: int | None = None,
    chunk_size: int | None = None,
    body_ids: Sequence[int] | None = None,
) -> EvalResult:
    """Evaluate B (body, controller) pairs, each `repeats` times with fresh noise.

    Args:
        task: task id or spec (`walker`, `bridgewalker`).
        bodies: B bodies, (5, 5) each; invalid bodies raise InvalidBodyError.
        params: (B, P) float64 flat controller parameters of `kind`.
        kind: global_fc, modular_fc or global_tx.
        repeats: episodes per pair.
        seed: int or SeedSequence; item (b, r) uses `item_seed(seed, b, r)`, so results are
            identical on every executor and worker count.
        executor: a `make_executor(...)` executor; None runs serially in this process.
        record: also return the (observation, action) pairs.
        backend: physics backend name.
        max_decisions: override the episode length (decisions) for quick runs.
        chunk_size: bodies per work item (default: spread over ~4 items per worker).
        body_ids: (B,) the body numbers of the noise streams (default 0 .. B-1): a subset of a
            larger set evaluated with `body_ids` = its indices there gets the very episodes the
            whole set would.
    """
    from morphdistill.evaluation.executors import SerialExecutor

    spec = get_task(task)
    bodies = [validate(b) for b in bodies]
    n = len(bodies)
    params = np.asarray(params, dtype=np.float64)
    if params.ndim != 2 or params.shape[0] != n:
        raise ValueError(f"params must have shape ({n}, P) for {n} bodies; got {params.shape}")
    from morphdistill.controllers import n_params, unique_rows

    if params.shape[1] != n_params(kind):
        raise ValueError(
            f"{kind} parameters must have shape (B, {n_params(kind)}); got {params.shape}"
        )
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1; got {repeats}")
    ids = list(range(n)) if body_ids is None else [int(i) for i in body_ids]
    if len(ids) != n:
        raise ValueError(f"body_ids must have {n} entries, one per body; got {len(ids)}")
    if n == 0:  # nothing to run (e.g. a subset that came out empty): an empty result
        z = np.zeros((0, repeats))
        tr = [] if record else None
        return EvalResult(z, z.astype(np.int64), z.astype(bool), z.astype(bool), [], 0, tr)
    executor = executor or SerialExecutor()
    root = _seed_root(seed)
    if chunk_size is None:
        chunk_size = n if executor.workers == 1 else max(1, math.ceil(n / (4 * executor.workers)))
    groups = _groups(bodies, chunk_size, executor.workers)
    # Items share controllers (the repeats; one student on many bodies): a chunk carries each
    # distinct parameter vector once, not one copy per item (a 378k-parameter student on 292
    # bodies x 10 runs was 9 GB of copies).
    table, inverse = unique_rows(params)
    chunks = []
    for group in groups:
        idx = [(b, r) for b in group for r in range(repeats)]
        used, which = np.unique(inverse[[b for b, _ in idx]], return_inverse=True)
        chunks.append(
            _Chunk(
                task=spec,
                kind=kind,
                bodies=np.stack([bodies[b] for b, _ in idx]),
                params=table[used],
                which=np.asarray(which, np.int64).reshape(-1),
                seeds=tuple(
                    (ss.entropy, ss.spawn_key)
                    for ss in (item_seed(root, ids[b], r) for b, r in idx)
                ),
                backend=backend,
                max_decisions=max_decisions,
                record=record,
            )
        )
    outcomes = executor.run(_run_chunk, chunks) if chunks else []
    returns = np.full((n, repeats), np.nan)
    decisions = np.full((n, repeats), -1, np.int64)
    goal = np.zeros((n, repeats), bool)
    unstable = np.zeros((n, repeats), bool)
    errors: list[str | None] = [None] * n
    transitions = [[None] * repeats for _ in range(n)] if record else None
    env_steps = 0
    for group, out in zip(groups, outcomes, strict=True):
        rows = np.asarray(group)
        if not out.ok:
            for b in group:
                errors[b] = out.error
            continue
        res = out.value
        env_steps += int(res.sim_steps.sum())
        shape = (len(group), repeats)
        returns[rows] = res.returns.reshape(shape)
        decisions[rows] = res.decisions.reshape(shape)
        goal[rows] = res.reached_goal.reshape(shape)
        unstable[rows] = res.unstable.reshape(shape)
        if record:
            for j, tr in enumerate(res.transitions):
                transitions[group[j // repeats]][j % repeats] = tr
    return EvalResult(returns, decisions, goal, unstable, errors, env_steps, transitions)
