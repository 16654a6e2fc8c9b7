"""One episode as the page draws it, run inside a worker process.

The episode is the library's `rollout` with the noise stream `evaluate --seed SEED` gives its first
repeat of its first body (as `morphdistill render` does), recording the robot's point positions
at every decision; its return is therefore `morphdistill evaluate --repeats 1 --seed SEED`'s
fitness for the same body and controller, bit for bit.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from morphdistill.serve.catalog import EpisodeJob

FRAME_DIGITS = 5  # point positions sent to the page, in x0.1 units: 1e-5 is far below a pixel
GROUND_Y = {"Walker-v0": 0.1}  # flat ground's top, as the report's GIFs draw it; the bridge moves


def play(job: EpisodeJob) -> dict[str, Any]:
    """Simulate `job`; returns its outcome and the frames (plain lists, ready for JSON)."""
    from morphdistill.evaluation.evaluate import item_seed
    from morphdistill.evaluation.policies import make_policy
    from morphdistill.sim import get_task, rollout
    from morphdistill.sim.observation import corner_table

    task = get_task(job.task)
    rng = np.random.default_rng(item_seed(np.random.SeedSequence(job.seed), 0, 0))
    res = rollout(
        task,
        [job.body],
        make_policy(job.kind, np.asarray(job.params, np.float64)[None], [job.body]),
        [rng],
        backend=job.backend,
        max_decisions=job.decisions,
        record_points=True,
    )
    points = np.round(res.points[0], FRAME_DIGITS)  # (T + 1, 2, N)
    table = corner_table(job.body)
    flat = job.body.ravel()
    voxels = [
        [int(table[c][0]), int(table[c][1]), int(table[c][3]), int(table[c][2]), int(flat[c])]
        for c in np.flatnonzero(flat)
    ]  # corners TL, TR, BR, BL (a polygon's order) and the material
    return {
        "fitness": float(res.returns[0]),
        "decisions": int(res.decisions[0]),
        "sim_steps": int(res.sim_steps[0]),
        "reached_goal": bool(res.reached_goal[0]),
        "unstable": bool(res.unstable[0]),
        "action_repeat": task.action_repeat,
        "ground_y": GROUND_Y.get(task.env_id),
        "voxels": voxels,
        "frames": points.tolist(),
    }


def warm_up(backend: str = "engine") -> None:
    """Load the backend (the engine's compiled kernels) in this process: a worker's first
    episode, so that no request waits for it."""
    from morphdistill.bodies import named_body
    from morphdistill.controllers import init_params

    body = named_body("biped")
    params = init_params("global_fc", np.random.default_rng(0))
    play(EpisodeJob("walker", body, "global_fc", params, 0, 1, backend))
