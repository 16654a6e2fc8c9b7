"""The maturity series: zero-shot control of unseen bodies as one map grows.

`scripts/maturity-series` grows one map and keeps copies of it at several generations; on each
copy it runs the `unseen` study (`morphdistill study unseen --map COPY`). This module reads those
study folders and puts them side by side (docs/reproduction.md): the map (cells, best and median
fitness), each full-map student's match-or-better share on its own teachers, and on the unseen
bodies the count it wins against the closest elite, its mean ratio and the one-sided t-test,
overall and per Hamming distance from the closest elite.

    python -m morphdistill.experiments.maturity STUDY_RUN [STUDY_RUN ...]   # prints Markdown
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

DISTANCES = ((1, 1), (2, 2), (3, 25))  # Hamming-distance groups: 1, 2, 3 or more


def _returns(folder: Path, name: str) -> np.ndarray:
    doc = json.loads((folder / "data" / f"{name}.json").read_text())
    return np.array([[np.nan if x is None else x for x in r] for r in doc["returns"]], float)


def snapshot(study: str | Path) -> dict[str, Any]:
    """One unseen-study folder's row: the map, then per full-map student its numbers."""
    from morphdistill.distill.teachers import load_map
    from morphdistill.errors import MorphdistillError
    from morphdistill.experiments.unseen_study import BASELINE, model_comparison
    from morphdistill.runs import read_run_doc
    from morphdistill.search.archive_view import load_run_state

    root = Path(study)  # a `study unseen` run, or a reproduce run holding unseen/
    cfg, _ = read_run_doc(
        root,
        ("study", "reproduce"),
        "an unseen study run",
        "morphdistill study unseen --map MAP --out",
        MorphdistillError,
    )
    folder = root / "unseen" if (root / "unseen" / "data").is_dir() else root
    if not (folder / "data" / "bodies.json").is_file():
        raise MorphdistillError(
            f"{root}: the unseen study has not made its bodies yet (no data/bodies.json); "
            f"continue it with `morphdistill study --resume {root}`"
        )
    map_run = Path(cfg["map"]) if cfg.get("map") else root / "map"
    elites = load_map(map_run)
    bodies = json.loads((folder / "data" / "bodies.json").read_text())["bodies"]
    dist = np.array([b["distance"] for b in bodies], np.int64)
    base = np.nanmean(_returns(folder, BASELINE), axis=1)
    row: dict[str, Any] = {
        "study": root.name,
        "generation": int(load_run_state(map_run)[2]["generation"]),
        "cells": len(elites),
        "best": float(np.max(elites.fitness)),
        "median": float(np.median(elites.fitness)),
        "unseen": len(bodies),
        "students": {},
    }
    for data in sorted((folder / "data").glob("full_*.json")):
        name = data.stem
        fit = np.nanmean(_returns(folder, name), axis=1)
        assessment = json.loads((root / "students" / name / "assessment.json").read_text())
        s = assessment["summary"]
        n = assessment["n_teachers"]
        c = model_comparison(fit, base, name)
        groups = {}
        for lo, hi in DISTANCES:
            sel = (dist >= lo) & (dist <= hi)
            g = model_comparison(fit[sel], base[sel], f"{name} d{lo}")
            groups[f"{lo}" if lo == hi else f">={lo}"] = {"n": g["n"], "won": g["above"]}
        row["students"][name] = {
            "match_or_better": (s["matched"] + s["better"]) / max(n, 1),
            "won": c["above"],
            "n": c["n"],
            "mean_ratio": c["mean_ratio"],
            "ratio_kind": c["ratio_kind"],
            "p": c["ttest"].p,
            "by_distance": groups,
        }
    return row


def table(rows: list[dict[str, Any]]) -> str:
    """The series as Markdown: one line per (snapshot, student)."""
    head = (
        "| generation | cells | best / median fitness | student | full-map match-or-better | "
        "unseen won | mean ratio (one-sided p) | won at distance 1 / 2 / >=3 |"
    )
    out = [head, "|" + "---|" * 8]
    for r in sorted(rows, key=lambda r: r["generation"]):
        for name, s in r["students"].items():
            by = " / ".join(f"{g['won']} of {g['n']}" for g in s["by_distance"].values())
            p = "n/a" if not np.isfinite(s["p"]) else f"{s['p']:.3g}"
            out.append(
                f"| {r['generation']:,} | {r['cells']} | {r['best']:.3g} / {r['median']:.3g} | "
                f"{name} | {s['match_or_better']:.0%} | {s['won']} of {s['n']} | "
                f"{s['mean_ratio']:.3f} ({s['ratio_kind']}; p = {p}) | {by} |"
            )
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args:
        print(__doc__.strip().splitlines()[-1].strip(), file=sys.stderr)
        return 2
    from morphdistill.errors import MorphdistillError

    try:
        rows = [snapshot(a) for a in args]
    except MorphdistillError as exc:  # not an unseen study run: one line, as the CLI prints
        print(exc, file=sys.stderr)
        return 2
    print(table(rows), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
