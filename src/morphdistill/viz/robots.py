"""One simulated episode of a (body, controller) as a GIF: what the report pages and the studies
show as "the robot". Rendering is `viz.gif` (from point trajectories, no OpenGL)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def episode_gif(
    path: str | Path,
    task,
    body: np.ndarray,
    kind: str,
    params: np.ndarray,
    seed: int,
    backend: str,
    max_decisions: int | None = None,
) -> float:
    """Simulate one noisy episode and write its GIF to `path`; returns the episode's return.

    The noise stream is `evaluate --seed SEED`'s first repeat of the first body, as `render` uses.

    Args:
        task: a task name or `TaskSpec`.
        body: (5, 5) int8 body.
        kind: controller kind of `params` ((P,) float64).
    """
    from morphdistill.evaluation.evaluate import item_seed
    from morphdistill.evaluation.policies import make_policy
    from morphdistill.sim import get_task, rollout
    from morphdistill.viz.gif import save_gif

    task = get_task(task)
    rng = np.random.default_rng(item_seed(np.random.SeedSequence(seed), 0, 0))
    res = rollout(
        task,
        [body],
        make_policy(kind, np.asarray(params, np.float64)[None], [body]),
        [rng],
        backend=backend,
        max_decisions=max_decisions,
        record_points=True,
    )
    save_gif(path, body, res.points[0], ground_y=0.1 if task.env_id == "Walker-v0" else None)
    return float(res.returns[0])
