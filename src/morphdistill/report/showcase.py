"""A shipped controller on a handful of bodies, beside the controller of the closest map elite
(`morphdistill showcase NAME`): what `make demo`'s report opens with.

The bodies come with the controller (`morphdistill/pretrained/NAME-showcase.npz`, chosen when it
was shipped by a rule that does not look at how well it does: docs/pretrained.md): some are
elites of its map (the closest elite is the body's own, distance 0), some are in no map (bodies
between two elites, `unseen`). Each body is run `episodes` times by both controllers with the
noise streams of `unseen` (student SeedSequence(seed, (1,)), elite SeedSequence(seed, (2,))), and
one GIF of each is written.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill.runs import SHOWCASE_FILE


def showcase_path(name: str) -> Path:
    """The showcase file shipped beside `pretrained:NAME`."""
    from morphdistill.controllers import pretrained as P

    return P.path_of(name).with_name(f"{name}-showcase.npz")


def write_showcase_file(
    path: str | Path,
    bodies: np.ndarray,
    closest: np.ndarray,
    closest_params: np.ndarray,
    in_map: np.ndarray,
) -> Path:
    """Write a showcase file: (K, 5, 5) int8 bodies and their closest elites' bodies, (K, P)
    Global FC parameters of those elites (stored float32), (K,) bool: the body is in the map."""
    path = Path(path)
    np.savez_compressed(
        path,
        bodies=np.asarray(bodies, np.int8),
        closest=np.asarray(closest, np.int8),
        closest_params=np.asarray(closest_params, np.float32),
        in_map=np.asarray(in_map, bool),
    )
    return path


def run_showcase(
    name: str,
    out: str | Path,
    *,
    episodes: int = 3,
    seed: int = 0,
    max_decisions: int | None = None,
    executor: Any = None,
    backend: str | None = None,
) -> dict[str, Any]:
    """Evaluate `pretrained:NAME` and each body's closest elite; write `OUT/showcase.json` and
    `OUT/gifs/`. Returns the document."""
    from morphdistill.bodies import format_body
    from morphdistill.controllers import load_controller
    from morphdistill.controllers import pretrained as P
    from morphdistill.evaluation import evaluate
    from morphdistill.fileio import atomic_write_text
    from morphdistill.sim import DEFAULT_BACKEND
    from morphdistill.viz.robots import episode_gif

    card = P.cards().get(name)
    kind, params, _ = load_controller(f"{P.PREFIX}{name}")  # an unknown name: its one-line error
    task = card["map"]["task"]
    backend = backend or DEFAULT_BACKEND
    with np.load(showcase_path(name)) as f:
        bodies, closest, base, in_map = (
            f["bodies"],
            f["closest"],
            f["closest_params"].astype(np.float64),
            f["in_map"],
        )
    kw = {"repeats": episodes, "executor": executor, "backend": backend}
    kw["max_decisions"] = max_decisions
    stu = evaluate(
        task,
        list(bodies),
        np.tile(params, (len(bodies), 1)),
        kind=kind,
        seed=np.random.SeedSequence(seed, spawn_key=(1,)),
        **kw,
    )
    ref = evaluate(
        task,
        list(bodies),
        base,
        kind="global_fc",
        seed=np.random.SeedSequence(seed, spawn_key=(2,)),
        **kw,
    )
    out = Path(out)
    (out / "gifs").mkdir(parents=True, exist_ok=True)
    rows = []
    for i, body in enumerate(bodies):
        gifs = {"controller": f"gifs/body{i}_{name}.gif", "closest": f"gifs/body{i}_closest.gif"}
        episode_gif(
            out / gifs["controller"], task, body, kind, params, seed, backend, max_decisions
        )
        episode_gif(
            out / gifs["closest"], task, body, "global_fc", base[i], seed, backend, max_decisions
        )
        rows.append(
            {
                "body": format_body(body),
                "where": "in its map" if in_map[i] else "in no map",
                "closest": format_body(closest[i]),
                "distance": int((body != closest[i]).sum()),
                "controller_fitness": _finite(stu.fitness[i]),
                "closest_fitness": _finite(ref.fitness[i]),
                "error": stu.errors[i] or ref.errors[i],
                "gifs": gifs,
            }
        )
    doc = {
        "controller": f"{P.PREFIX}{name}",
        "kind": kind,
        "task": task,
        "episodes": episodes,
        "seed": seed,
        "max_decisions": max_decisions,
        "bodies": rows,
    }
    atomic_write_text(out / SHOWCASE_FILE, json.dumps(doc, indent=1) + "\n")
    return doc


def _finite(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None
