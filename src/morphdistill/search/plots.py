"""The map heatmap (like the paper's Fig. 5) and the best-fitness curve; matplotlib Agg, lazy."""

from __future__ import annotations

from pathlib import Path

import numpy as np

MAP_PNG = "map.png"
CURVE_PNG = "fitness.png"


def _save(fig, path: str | Path) -> Path:
    """Write a figure atomically (temp file + rename)."""
    from morphdistill.fileio import save_figure

    return save_figure(fig, path)


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def fitness_grid(voxels: np.ndarray, active: np.ndarray, fitness: np.ndarray) -> np.ndarray:
    """(25, 25) float64, [active - 1, voxels - 1] = fitness; NaN where empty."""
    grid = np.full((25, 25), np.nan)
    grid[np.asarray(active) - 1, np.asarray(voxels) - 1] = fitness
    return grid


def plot_map(voxels, active, fitness, path: str | Path, title: str = "") -> Path:
    """Heatmap: x number of voxels, y number of active voxels, colour fitness."""
    plt = _plt()
    grid = fitness_grid(voxels, active, fitness)
    fig, ax = plt.subplots(figsize=(6, 5), dpi=120)
    im = ax.imshow(
        np.ma.masked_invalid(grid),
        origin="lower",
        extent=(0.5, 25.5, 0.5, 25.5),
        cmap="viridis",
        interpolation="nearest",
    )
    ax.set_xlabel("number of voxels")
    ax.set_ylabel("number of active voxels")
    ax.set_xticks([1, 5, 10, 15, 20, 25])
    ax.set_yticks([1, 5, 10, 15, 20, 25])
    ax.set_title(title or f"MAP-Elites map: {np.isfinite(grid).sum()} cells")
    fig.colorbar(im, ax=ax, label="fitness")
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return Path(path)


def plot_curve(records: list[dict], path: str | Path, title: str = "") -> Path:
    """Best fitness (and mean) per generation from metrics records."""
    plt = _plt()
    gen = [r["generation"] for r in records]
    best = [np.nan if r.get("max_fitness") is None else r["max_fitness"] for r in records]
    mean = [np.nan if r.get("mean_fitness") is None else r["mean_fitness"] for r in records]
    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    ax.plot(gen, best, label="best", marker="." if len(gen) < 30 else None)
    ax.plot(gen, mean, label="mean", alpha=0.7)
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness")
    ax.set_title(title or "fitness over generations")
    ax.legend()
    fig.tight_layout()
    _save(fig, path)
    plt.close(fig)
    return Path(path)


def plot_run(run: str | Path) -> list[Path]:
    """Write RUN/map.png (MAP-Elites runs) and RUN/fitness.png; returns the paths written."""
    from morphdistill.search.archive_view import elites_table, load_run_state, read_metrics

    run = Path(run)
    kind, cfg, state, _ = load_run_state(run)
    out = []
    if kind == "explore":
        t = elites_table(kind, cfg, state)
        out.append(
            plot_map(
                t["voxels"],
                t["active"],
                t["fitness"],
                run / MAP_PNG,
                f"{cfg.task}: {len(t['fitness'])} cells, generation {state['generation']}",
            )
        )
    recs = [r for r in read_metrics(run) if r["generation"] <= state["generation"]]
    out.append(plot_curve(recs, run / CURVE_PNG))
    return out
