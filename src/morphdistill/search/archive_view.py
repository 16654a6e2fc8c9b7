"""Reading a run's map (or AFPO population) back: `archive show`, `archive export`."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from morphdistill.bodies import format_body
from morphdistill.fileio import atomic_write_bytes, read_jsonl
from morphdistill.search.checkpoint import CheckpointError, load_latest
from morphdistill.search.runfolder import CKPT_DIR, METRICS_FILE, RunError, read_run_config


def load_run_state(run: str | Path) -> tuple[str, Any, dict[str, Any], Path]:
    """(kind, config, state, checkpoint path) of the newest readable checkpoint of a run.

    Raises:
        RunError: not a run folder, or it has no readable checkpoint yet.
    """
    run = Path(run)
    kind, cfg = read_run_config(run)

    def fits(state: dict[str, Any]) -> None:
        # the same content checks as a resume: a checkpoint that reads but holds a body of
        # material 9 or the wrong shapes is named and the previous one shown
        from morphdistill.search import afpo, map_elites
        from morphdistill.search.checkpoint import check_search_state

        init = (map_elites if kind == "explore" else afpo).default_init_params(cfg.controller)
        n_par = len(init(np.random.default_rng(0)))
        check_search_state(state, kind, n_par, len(getattr(cfg, "bodies", ())) or 1)

    try:
        found = load_latest(run / CKPT_DIR, quarantine=False, accept=fits)
    except CheckpointError as exc:
        raise RunError(str(exc)) from None
    if found is None:
        raise RunError(f"{run} has no checkpoint yet (checkpoints are in {run / CKPT_DIR})")
    state, _, path = found
    return kind, cfg, state, path


def elites_table(kind: str, cfg: Any, state: dict[str, Any]) -> dict[str, np.ndarray]:
    """Column arrays: MAP-Elites cells (voxels, active, fitness, body) or the AFPO population
    (rank, age, fitness, body), sorted by fitness, best first."""
    if kind == "explore":
        index = np.asarray(state["index"], np.int64)
        fit = np.asarray(state["fitness"], np.float64)
        bodies = np.asarray(state["bodies"], np.int8).reshape(-1, 5, 5)
        params = np.asarray(state["params"], np.float64)
        order = np.lexsort((index, -fit))
        return {
            "voxels": (index // 25 + 1)[order],
            "active": (index % 25 + 1)[order],
            "fitness": fit[order],
            "body": np.array([format_body(b) for b in bodies[order]], dtype=object),
            "bodies": bodies[order],
            "params": params[order],
        }
    if not state.get("has_pop"):
        return {"fitness": np.zeros(0), "body": np.zeros(0, object), "age": np.zeros(0, np.int64)}
    fit = np.asarray(state["fitness"], np.float64)
    order = np.argsort(-np.where(np.isnan(fit), -np.inf, fit), kind="stable")
    text = "+".join(cfg.bodies)
    return {
        "age": np.asarray(state["age"], np.int64)[order],
        "fitness": fit[order],
        "detail": np.asarray(state["detail"], np.float64)[order],
        "body": np.array([text] * len(fit), dtype=object),
        "params": np.asarray(state["params"], np.float64)[order],
    }


def show(run: str | Path, top: int | None = None) -> str:
    """A text table of a run's elites (best first) with a one-line summary."""
    kind, cfg, state, path = load_run_state(run)
    t = elites_table(kind, cfg, state)
    n = len(t["fitness"])
    rows = range(n if top is None else min(top, n))
    out = []
    if kind == "explore":
        from morphdistill.search.map_elites import map_stats

        s = map_stats(state["fitness"])
        out.append(
            f"{run}: generation {state['generation']}, {s['filled']} of 625 cells filled "
            f"(coverage {s['coverage']:.3f}), QD score {s['qd_score']:.2f}, "
            f"best {s['max_fitness']:.4f}  [{path.name}]"
        )
        out.append(f"{'cell':>9}  {'body':<29}  {'fitness':>9}")
        for i in rows:
            cell = f"({t['voxels'][i]},{t['active'][i]})"
            out.append(f"{cell:>9}  {t['body'][i]:<29}  {t['fitness'][i]:9.4f}")
    else:
        out.append(
            f"{run}: AFPO generation {state['generation']} on {', '.join(cfg.bodies)} "
            f"(joint {cfg.joint}), population {n}  [{path.name}]"
        )
        names = [b if len(b) <= 9 else b[:8] + "~" for b in cfg.bodies]
        head = f"{'rank':>4}  {'age':>5}  {'fitness':>9}"
        if len(names) > 1:
            head += "  " + "  ".join(f"{n:>9}" for n in names)
        out.append(head)
        for i in rows:
            line = f"{i:>4}  {t['age'][i]:>5}  {t['fitness'][i]:9.4f}"
            if len(names) > 1:
                line += "  " + "  ".join(f"{v:9.4f}" for v in t["detail"][i])
            out.append(line)
    return "\n".join(out)


def export(run: str | Path, fmt: str, out: str | Path | None = None) -> Path:
    """Write the map as CSV (cell, body text, fitness) or NPZ (also bodies and weights).

    Returns the written path (default `RUN/archive.csv` or `RUN/archive.npz`).
    """
    if fmt not in ("csv", "npz"):
        raise RunError(f"--format must be csv or npz; got {fmt!r}")
    run = Path(run)
    kind, cfg, state, _ = load_run_state(run)
    t = elites_table(kind, cfg, state)
    path = Path(out) if out else run / f"archive.{fmt}"
    path.parent.mkdir(parents=True, exist_ok=True)
    cols = [k for k in ("voxels", "active", "age", "fitness", "body") if k in t]
    if fmt == "csv":
        buf = io.StringIO()
        w = csv.writer(buf)
        w.writerow(cols)
        for i in range(len(t["fitness"])):
            w.writerow([repr(float(t[c][i])) if c == "fitness" else t[c][i] for c in cols])
        atomic_write_bytes(path, lambda f: f.write(buf.getvalue().encode()))
    else:
        arrays = {k: v for k, v in t.items() if k != "body"}
        arrays["body_text"] = np.array(list(t["body"]), dtype=str)
        arrays["meta"] = np.array(json.dumps({"kind": kind, "generation": state["generation"]}))
        atomic_write_bytes(path, lambda f: np.savez(f, **arrays))
    return path


def read_metrics(run: str | Path) -> list[dict[str, Any]]:
    """The parsed lines of `RUN/metrics.jsonl` (a torn last line is skipped)."""
    return read_jsonl(Path(run) / METRICS_FILE)
