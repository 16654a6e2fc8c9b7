"""The maturity series: zero-shot control of unseen bodies as one map grows.

`scripts/maturity-series` grows one map and keeps copies of it at several generations; on each
copy it runs the `unseen` study (`morphdistill study unseen --map COPY`). This module reads those
study folders and puts them side by side (docs/reproduction.md): the map (cells, best and median
fitness), each full-map student's match-or-better share on its own teachers, and on the unseen
bodies the count it wins against the closest elite, its mean ratio and the one-sided t-test,
overall and per Hamming distance from the closest elite. A student that trained on bodies besides
its teachers' (a remedy of `distill.augment`) is also counted on the unseen bodies it never
trained on ("held out"; for the paper's students that is every unseen body).

A second table asks why (`why_table`): the elites' map fitness (one episode) against the same
elites re-measured (10 runs, the students' assessment), how the closest elites' controllers fare
on the unseen bodies against their re-measured fitness on their own bodies, how many unseen
bodies each controller moves at all (more than `verdicts.MOVE_MARGIN` above standing still),
and the mean fitness per Hamming distance.

A third table (`against_table`) puts every other full-map student beside `wider` (the recipe the
remedies build on) on the same unseen bodies: the bodies where it does better, the median
per-body difference and the two-sided Wilcoxon signed-rank test.

A fourth table (`pair_table`) reads the baseline another way: against the nearer of each body's
two pair elites (the path's own end, the study's `unseen/pair_elite` stage) instead of the
closest of all elites, with how often the two are the same elite. A study made before that
stage existed gets it by `morphdistill study --resume RUN`; until then it has no row here.

`--keep FILE` also puts in the rows of an earlier `maturity.json` whose studies are not among
those given: a study shipped once (its tables in the repository, its run folder gone) keeps its
rows when the series' tables are written again.

    python -m morphdistill.experiments.maturity STUDY_RUN [...] [--out DIR] [--keep FILE]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

DISTANCES = ((1, 1), (2, 2), (3, 25))  # Hamming-distance groups: 1, 2, 3 or more
AGAINST = "full_global_fc_wider"  # the student the others are compared with, body by body


def _returns(folder: Path, name: str) -> np.ndarray:
    doc = json.loads((folder / "data" / f"{name}.json").read_text())
    return np.array([[np.nan if x is None else x for x in r] for r in doc["returns"]], float)


def snapshot(study: str | Path) -> dict[str, Any]:
    """One unseen-study folder's row: the map, then per full-map student its numbers."""
    from morphdistill import bodies as B
    from morphdistill.distill.run import trained_bodies
    from morphdistill.distill.teachers import load_map
    from morphdistill.errors import MorphdistillError
    from morphdistill.experiments.unseen_study import (
        BASELINE,
        PAIR_BASELINE,
        model_comparison,
        pair_elites,
    )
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
    doc = json.loads((folder / "data" / "bodies.json").read_text())
    bodies = doc["bodies"]
    dist = np.array([b["distance"] for b in bodies], np.int64)
    keys = [B.body_key(B.parse_body(b["body"])) for b in bodies]
    base = np.nanmean(_returns(folder, BASELINE), axis=1)
    still = _standing_still(map_run)
    # the teachers re-measured on their own bodies (10 runs; the map's fitness is one lucky
    # episode, the best of many tries), from the first student's assessment
    assessed = sorted((root / "students").glob("full_*/assessment.json"))
    remeasured = {}
    if assessed:
        for t in json.loads(assessed[0].read_text())["bodies"]:
            if t["teacher_fitness"] is not None:
                remeasured[t["body"]] = float(t["teacher_fitness"])
    own = np.array([remeasured.get(b["closest_body"], np.nan) for b in bodies], float)
    row: dict[str, Any] = {
        "study": root.name,
        "generation": int(load_run_state(map_run)[2]["generation"]),
        "cells": len(elites),
        "best": float(np.max(elites.fitness)),
        "median": float(np.median(elites.fitness)),
        "unseen": len(bodies),
        "standing_still": still,
        "teachers": {
            "map_median": float(np.median(elites.fitness)),
            "remeasured_median": (
                float(np.median(list(remeasured.values()))) if remeasured else float("nan")
            ),
        },
        "baseline": {
            "median_own": float(np.nanmedian(own)) if np.isfinite(own).any() else float("nan"),
            "median_unseen": float(np.nanmedian(base)) if len(base) else float("nan"),
            "kept": int((base >= own).sum()),  # the closest elite as good here as on its body
            "moving": _moving(base, still),
            "by_distance": _mean_by_distance(base, dist),
        },
        "students": {},
    }
    pair = None
    if (folder / "data" / f"{PAIR_BASELINE}.json").is_file():
        idx, _ = pair_elites(doc, elites)
        pair = np.nanmean(_returns(folder, PAIR_BASELINE), axis=1)
        row["pair_baseline"] = {
            "same": int((idx == np.array([b["closest"] for b in bodies], np.int64)).sum()),
            "median_unseen": float(np.nanmedian(pair)) if len(pair) else float("nan"),
        }
    fits = {
        d.stem: np.nanmean(_returns(folder, d.stem), axis=1)
        for d in sorted((folder / "data").glob("full_*.json"))
    }
    for name, fit in fits.items():
        assessment = json.loads((root / "students" / name / "assessment.json").read_text())
        s = assessment["summary"]
        n = assessment["n_teachers"]
        c = model_comparison(fit, base, name)
        groups = {}
        for lo, hi in DISTANCES:
            sel = (dist >= lo) & (dist <= hi)
            g = model_comparison(fit[sel], base[sel], f"{name} d{lo}")
            groups[f"{lo}" if lo == hi else f">={lo}"] = {"n": g["n"], "won": g["above"]}
        seen = trained_bodies(root / "students" / name)
        held = np.array([k not in seen for k in keys], bool)
        h = model_comparison(fit[held], base[held], f"{name} held out")
        row["students"][name] = {
            "match_or_better": (s["matched"] + s["better"]) / max(n, 1),
            "won": c["above"],
            "n": c["n"],
            "mean_ratio": c["mean_ratio"],
            "ratio_kind": c["ratio_kind"],
            "p": c["ttest"].p,
            "by_distance": groups,
            "held_out": {"won": h["above"], "n": h["n"]},
            "median": float(np.nanmedian(fit)) if len(fit) else float("nan"),
            "moving": _moving(fit, still),
            "mean_by_distance": _mean_by_distance(fit, dist),
        }
        if AGAINST in fits and name != AGAINST:
            row["students"][name]["against"] = _against(fit, fits[AGAINST])
        if pair is not None:
            v = model_comparison(fit, pair, f"{name} vs pair elite")
            row["students"][name]["vs_pair"] = {
                "won": v["above"],
                "n": v["n"],
                "mean_ratio": v["mean_ratio"],
                "ratio_kind": v["ratio_kind"],
                "p": v["ttest"].p,
            }
    return row


def _against(fit: np.ndarray, other: np.ndarray) -> dict[str, Any]:
    """`fit` beside `other` on the same bodies: (n_bodies,) mean fitness each."""
    from morphdistill.stats import signed_rank

    ok = np.isfinite(fit) & np.isfinite(other)
    d = fit[ok] - other[ok]
    t = signed_rank(fit, other, name=f"- {AGAINST}")  # over the same finite pairs
    return {
        "student": AGAINST,
        "better": int((d > 0).sum()),
        "n": t.n,
        "median_diff": float(np.median(d)) if len(d) else float("nan"),
        "p": t.p,
    }


def _p(p: float) -> str:
    """A p-value as the tables print it."""
    return "n/a" if not np.isfinite(p) else f"{p:.3g}"


def _standing_still(map_run: Path) -> float:
    """The standing-still return of the map's task and episode length (the unseen episodes')."""
    from morphdistill.search.runner import read_run_config
    from morphdistill.sim import get_task

    _, cfg = read_run_config(map_run)
    task = get_task(cfg.task)
    return -task.decision_penalty * (cfg.max_decisions or task.max_decisions)


def _moving(fitness: np.ndarray, still: float) -> int:
    """How many fitnesses are more than `MOVE_MARGIN` above standing still."""
    from morphdistill.experiments.verdicts import moving

    return int(sum(moving(float(x), still) for x in fitness))


def _mean_by_distance(fitness: np.ndarray, dist: np.ndarray) -> dict[str, float]:
    out = {}
    for lo, hi in DISTANCES:
        sel = (dist >= lo) & (dist <= hi) & np.isfinite(fitness)
        out[f"{lo}" if lo == hi else f">={lo}"] = (
            float(fitness[sel].mean()) if sel.any() else float("nan")
        )
    return out


def table(rows: list[dict[str, Any]]) -> str:
    """The series as Markdown: one line per (snapshot, student)."""
    head = (
        "| generation | cells | best / median fitness | student | full-map match-or-better | "
        "unseen won | held out: won | mean ratio (one-sided p) | won at distance 1 / 2 / >=3 |"
    )
    out = [head, "|" + "---|" * 9]
    for r in sorted(rows, key=lambda r: r["generation"]):
        for name, s in r["students"].items():
            by = " / ".join(f"{g['won']} of {g['n']}" for g in s["by_distance"].values())
            p = _p(s["p"])
            h = s["held_out"]
            out.append(
                f"| {r['generation']:,} | {r['cells']} | {r['best']:.3g} / {r['median']:.3g} | "
                f"{name} | {s['match_or_better']:.0%} | {s['won']} of {s['n']} | "
                f"{h['won']} of {h['n']} | {s['mean_ratio']:.3f} ({s['ratio_kind']}; p = {p}) "
                f"| {by} |"
            )
    return "\n".join(out) + "\n"


def why_table(rows: list[dict[str, Any]]) -> str:
    """Why the students win or lose, as Markdown: one line per (snapshot, controller)."""
    head = (
        "| generation | controller | median fitness on unseen bodies | moves (> standing still "
        "+ 0.5) | mean fitness at distance 1 / 2 / >=3 |"
    )
    out = [head, "|" + "---|" * 5]

    def cells(d: dict[str, float]) -> str:
        return " / ".join("n/a" if not np.isfinite(v) else f"{v:.2f}" for v in d.values())

    for r in sorted(rows, key=lambda r: r["generation"]):
        b, n, t = r["baseline"], r["unseen"], r["teachers"]
        out.append(
            f"| {r['generation']:,} | the map's elites on their own bodies (map fitness, one "
            f"episode: median {t['map_median']:.2f}) | {t['remeasured_median']:.2f} "
            f"(re-measured, 10 runs) | | |"
        )
        out.append(
            f"| {r['generation']:,} | closest elite (re-measured on its own body: median "
            f"{b['median_own']:.2f}; as good on the unseen body on {b['kept']} of {n}) | "
            f"{b['median_unseen']:.2f} | {b['moving']} of {n} | {cells(b['by_distance'])} |"
        )
        for name, s in r["students"].items():
            out.append(
                f"| {r['generation']:,} | {name} | "
                f"{s['median']:.2f} | "
                f"{s['moving']} of {n} | {cells(s['mean_by_distance'])} |"
            )
    return "\n".join(out) + "\n"


def against_table(rows: list[dict[str, Any]]) -> str:
    """Every other full-map student against `AGAINST` on the same unseen bodies, as Markdown
    (empty where no snapshot has both)."""
    out = []
    for r in sorted(rows, key=lambda r: r["generation"]):
        for name, s in r["students"].items():
            a = s.get("against")
            if a is None:
                continue
            p = _p(a["p"])
            out.append(
                f"| {r['generation']:,} | {name} | {a['better']} of {a['n']} | "
                f"{a['median_diff']:+.3f} | {p} |"
            )
    if not out:
        return ""
    head = (
        f"| generation | student | better than {AGAINST} on | median difference | "
        "signed-rank p (two-sided) |"
    )
    return "\n".join([head, "|" + "---|" * 5, *out]) + "\n"


def pair_table(rows: list[dict[str, Any]]) -> str:
    """Each full-map student against the nearer pair elite beside the closest elite, as
    Markdown (empty where no snapshot has the pair-elite baseline)."""
    out = []
    for r in sorted(rows, key=lambda r: r["generation"]):
        pb = r.get("pair_baseline")
        if pb is None:
            continue
        for name, s in r["students"].items():
            v = s.get("vs_pair")
            if v is None:
                continue
            p = _p(v["p"])
            out.append(
                f"| {r['generation']:,} | {pb['same']} of {r['unseen']} | "
                f"{pb['median_unseen']:.2f} | {name} | {s['won']} of {s['n']} | "
                f"{v['won']} of {v['n']} | {v['mean_ratio']:.3f} ({v['ratio_kind']}; p = {p}) |"
            )
    if not out:
        return ""
    head = (
        "| generation | pair elite is the closest elite on | pair elite's median on unseen "
        "bodies | student | won against the closest elite | won against the nearer pair elite "
        "| mean ratio there (one-sided p) |"
    )
    return "\n".join([head, "|" + "---|" * 7, *out]) + "\n"


def series_text(rows: list[dict[str, Any]]) -> str:
    """The series' tables, as `maturity.md` holds them."""
    parts = [table(rows), why_table(rows), against_table(rows), pair_table(rows)]
    return "\n".join(p for p in parts if p)


def kept_rows(path: str | Path, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """`rows` with the rows of the earlier maturity.json `path` whose studies `rows` lacks, in
    order of generation (then study name)."""
    from morphdistill.errors import MorphdistillError

    try:
        earlier = json.loads(Path(path).read_text())
        names = {r["study"] for r in rows}
        extra = [r for r in earlier if r["study"] not in names]
        return sorted(rows + extra, key=lambda r: (int(r["generation"]), str(r["study"])))
    except FileNotFoundError:
        return rows
    except (OSError, ValueError, TypeError, KeyError) as exc:
        raise MorphdistillError(f"{path}: not a maturity.json of rows ({exc})") from exc


def main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(
        prog="python -m morphdistill.experiments.maturity",
        description="the maturity series' tables from its unseen-study runs",
    )
    p.add_argument("studies", nargs="*", metavar="STUDY_RUN")
    p.add_argument(
        "--out",
        metavar="DIR",
        help="also write DIR/maturity.md (the tables) and DIR/maturity.json (the rows)",
    )
    p.add_argument(
        "--keep",
        metavar="FILE",
        help="an earlier maturity.json: its rows of studies not given here stay in the tables",
    )
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    if not args.studies:
        print(__doc__.strip().splitlines()[-1].strip(), file=sys.stderr)
        return 2
    from morphdistill.errors import MorphdistillError

    try:
        rows = [snapshot(a) for a in args.studies]
        if args.keep:
            rows = kept_rows(args.keep, rows)
    except MorphdistillError as exc:  # not an unseen study run: one line, as the CLI prints
        print(exc, file=sys.stderr)
        return 2
    text = series_text(rows)
    print(text, end="")
    if args.out:
        from morphdistill.fileio import atomic_write_text

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "maturity.md", text)
        atomic_write_text(out / "maturity.json", json.dumps(rows, indent=1, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
