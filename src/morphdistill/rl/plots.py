"""TD3 curves: read a run's per-body evaluations; the paper's Fig. 3 (left) from many runs."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from morphdistill.errors import MorphdistillError
from morphdistill.fileio import read_jsonl
from morphdistill.runs import CONFIG_FILE, METRICS_FILE

X_AXES = ("step", "body_steps")


class CurveError(MorphdistillError, ValueError):
    """Run folders whose curves cannot be read or combined; the message says which."""


def _bodies(run: Path) -> tuple[list[str], list[str]]:
    """(labels as given, canonical text forms) of a TD3 run."""
    path = run / CONFIG_FILE
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        raise CurveError(f"{run} is not a run folder (no config.json)") from None
    except json.JSONDecodeError as exc:
        raise CurveError(f"cannot read {path}: {exc}") from None
    if doc.get("kind") != "td3":
        raise CurveError(f"{run} is a {doc.get('kind')!r} run, not a TD3 run")
    return list(doc["bodies"]), list(doc["body_texts"])


def read_curves(run: str | Path, x: str = "step") -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per body label (as given to the run): (x (E,) int64, fitness (E,) float64, NaN = failed).

    Args:
        run: a TD3 run folder.
        x: `step` (transitions over all bodies) or `body_steps` (this body's transitions).
    """
    if x not in X_AXES:
        raise CurveError(f"x must be one of {', '.join(X_AXES)}; got {x!r}")
    run = Path(run)
    labels, _ = _bodies(run)
    rows = read_jsonl(run / METRICS_FILE)
    out = {}
    for label in labels:
        mine = sorted((r for r in rows if r.get("body") == label), key=lambda r: r["step"])
        xs = np.array([r[x] for r in mine], dtype=np.int64)
        fs = np.array([np.nan if r["fitness"] is None else r["fitness"] for r in mine], float)
        out[label] = (xs, fs)
    return out


def _group(runs: Sequence[str | Path], x: str):
    """{(body_text, joint?): (label, [(xs, fs) per run])}."""
    groups: dict[tuple[str, bool], tuple[str, list]] = {}
    for run in runs:
        run = Path(run)
        labels, texts = _bodies(run)
        curves = read_curves(run, x)
        joint = len(labels) > 1
        for label, text in zip(labels, texts, strict=True):
            key = (text, joint)
            groups.setdefault(key, (label, []))[1].append(curves[label])
    return groups


def mean_se(
    curves: list[tuple[np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(x, mean, standard error) over repetitions, on the x values every repetition has.

    The standard error is std(ddof=1) / sqrt(n); 0 for a single repetition.
    """
    common = curves[0][0]
    for xs, _ in curves[1:]:
        common = np.intersect1d(common, xs)
    mat = np.stack([fs[np.searchsorted(xs, common)] for xs, fs in curves])
    mean = np.nanmean(mat, axis=0) if mat.size else np.zeros(0)
    if len(curves) > 1:
        n = np.sum(~np.isnan(mat), axis=0)
        se = np.nanstd(mat, axis=0, ddof=1) / np.sqrt(np.maximum(n, 1))
    else:
        se = np.zeros_like(mean)
    return common, mean, se


def draw_td3_curves(ax, runs: Sequence[str | Path], *, x: str = "step", groups=None) -> list:
    """Draw the curves of `runs` on a matplotlib axis (see `plot_td3_curves`); returns the lines,
    each labelled "<body> (isolated|joint, n=<runs>)", solid for isolated and dashed for joint."""
    import matplotlib.pyplot as plt

    groups = _group(runs, x) if groups is None else groups
    texts = list(dict.fromkeys(text for text, _ in groups))
    colours = plt.get_cmap("tab10")
    lines = []
    for i, text in enumerate(texts):
        for joint in (False, True):
            if (text, joint) not in groups:
                continue
            label, curves = groups[(text, joint)]
            xs, mean, se = mean_se(curves)
            kind = "joint" if joint else "isolated"
            (line,) = ax.plot(
                xs,
                mean,
                ls="--" if joint else "-",
                color=colours(i % 10),
                label=f"{label} ({kind}, n={len(curves)})",
            )
            ax.fill_between(xs, mean - se, mean + se, color=colours(i % 10), alpha=0.2, lw=0)
            lines.append(line)
    return lines


def plot_td3_curves(
    runs: Sequence[str | Path],
    out: str | Path,
    *,
    x: str = "step",
    title: str | None = None,
) -> Path:
    """Fig. 3 (left): per body, isolated training (solid) vs joint training (dashed).

    A run with one body counts as isolated, one with several as joint. Runs are grouped by body
    (and isolated/joint); each group is drawn as its mean over the runs (repetitions) with the
    standard error shaded. Written atomically; the format follows `out`'s suffix.

    Args:
        runs: TD3 run folders.
        out: the image path (.png, .pdf, .svg).
        x: `step` (transitions over all bodies, the training budget) or `body_steps`.
        title: the figure title.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from morphdistill.fileio import save_figure

    if not runs:
        raise CurveError("give at least one TD3 run folder")
    groups = _group(runs, x)  # read everything before drawing anything
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    try:
        draw_td3_curves(ax, runs, x=x, groups=groups)
        ax.set_xlabel(
            "environment steps (all bodies)" if x == "step" else "environment steps (this body)"
        )
        ax.set_ylabel("fitness (mean of the noisy evaluation episodes)")
        ax.set_title(title or "TD3: isolated (solid) vs joint (dashed), mean ± SE")
        ax.legend(fontsize=7)
        fig.tight_layout()
        return save_figure(fig, out)
    finally:
        plt.close(fig)
