"""Zero-shot control of unseen bodies (the paper's section 4.3, Figs. 10-11).

Pairs of map elites are joined by one-voxel-at-a-time paths (`bodies.transition`). A body on the
way is unseen when it obeys the map's own validity rule (connected, at least `MIN_ACTUATORS`
actuators, as every body that mutation and sampling put in the map) and is no map body up to
translation: bodies are compared in the map's bottom-left-shifted form, which is also the form
they are evaluated in. Each is controlled by the distilled student and, as the baseline, by the map
controller of the closest map body (Hamming distance over the 25 cells of the shifted forms; ties
go to the fitter elite). The ratio is `stats.relative_performance` (the paper's student / baseline
where every baseline fitness is positive, else the named shifted fallback), and the one-sided
one-sample t-test asks whether the mean ratio is greater than 1, as in the paper.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from morphdistill import bodies as B
from morphdistill.runs import UNSEEN_FILE


@dataclass
class UnseenSet:
    """Unseen bodies and where they come from.

    Attributes:
        bodies: (U, 5, 5) int8, bottom-left shifted, distinct and absent from the map (up to
            translation).
        pair: (U,) index of the elite pair whose path produced the body.
        step: (U,) transition step: the cells changed from the first elite of the pair.
        closest: (U,) index (into the map) of the closest map body.
        distance: (U,) its Hamming distance.
        pairs: (P, 2) the elite pairs.
    """

    bodies: np.ndarray
    pair: np.ndarray
    step: np.ndarray
    closest: np.ndarray
    distance: np.ndarray
    pairs: np.ndarray


def unseen_bodies(
    map_bodies: np.ndarray, map_fitness: np.ndarray, n_pairs: int, rng: np.random.Generator
) -> UnseenSet:
    """Sample `n_pairs` distinct elite pairs and collect the unseen bodies between them."""
    n = len(map_bodies)
    if n < 2:
        raise ValueError(f"need at least 2 elites for pairs; the map has {n}")
    all_pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)])
    chosen = all_pairs[rng.choice(len(all_pairs), size=min(n_pairs, len(all_pairs)), replace=False)]

    shifted = np.array([B.shift_bottom_left(b) for b in map_bodies])
    seen = {B.body_key(b) for b in shifted}
    flat = shifted.reshape(n, -1)
    out_b, out_pair, out_step = [], [], []
    for k, (i, j) in enumerate(chosen):
        path = B.transition(map_bodies[i], map_bodies[j], rng, B.MIN_ACTUATORS)
        for s, body in path:
            canon = B.shift_bottom_left(body)
            if B.body_key(canon) in seen:
                continue
            seen.add(B.body_key(canon))
            out_b.append(canon)
            out_pair.append(k)
            out_step.append(s)
    bodies = np.array(out_b, dtype=np.int8).reshape(-1, 5, 5)
    dist = (bodies.reshape(len(bodies), 1, -1) != flat[None]).sum(axis=2)
    # closest by Hamming distance, the fitter elite on ties
    order = np.argsort(-np.asarray(map_fitness), kind="stable")  # fitter first
    d_sorted = dist[:, order]
    closest = order[np.argmin(d_sorted, axis=1)] if len(bodies) else np.zeros(0, np.int64)
    return UnseenSet(
        bodies=bodies,
        pair=np.array(out_pair, np.int64),
        step=np.array(out_step, np.int64),
        closest=np.asarray(closest, np.int64),
        distance=dist[np.arange(len(bodies)), closest] if len(bodies) else np.zeros(0, np.int64),
        pairs=chosen,
    )


def nearer_pair_elite(
    bodies: np.ndarray, map_bodies: np.ndarray, ends: np.ndarray, map_fitness: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The nearer of each unseen body's two pair elites: the path's own end, a second baseline.

    The paper names its baseline "the closest body from the map" without a metric; read as the
    end of the path the body lies on (rather than the closest of all elites), it is a weaker
    baseline wherever another elite is nearer. Args: bodies (U, 5, 5) shifted; ends (U, 2)
    indices into the map of the body's pair. Returns ((U,) index of the nearer end by Hamming
    distance over the shifted forms, the fitter on ties; (U,) that distance).
    """
    ends = np.asarray(ends, np.int64).reshape(-1, 2)
    if len(ends) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    shifted = np.array([B.shift_bottom_left(b) for b in map_bodies]).reshape(len(map_bodies), -1)
    flat = np.asarray(bodies).reshape(len(ends), 1, -1)
    dist = (flat != shifted[ends]).sum(axis=2)  # (U, 2)
    fit = np.asarray(map_fitness, float)[ends]
    second = (dist[:, 1] < dist[:, 0]) | ((dist[:, 1] == dist[:, 0]) & (fit[:, 1] > fit[:, 0]))
    pick = second.astype(np.int64)
    rows = np.arange(len(ends))
    return ends[rows, pick], dist[rows, pick]


def model_comparison(student: np.ndarray, baseline: np.ndarray, label: str) -> dict:
    """Fig. 11 numbers of one student: bodies above the diagonal, the mean ratio (the paper's
    student / baseline where every baseline fitness is > 0, else the named shifted fallback), the
    one-sided t-test of the ratio > 1 and the one-sided signed-rank test of student - baseline."""
    from morphdistill import stats as S

    student, baseline = np.asarray(student, float), np.asarray(baseline, float)
    ok = np.isfinite(student) & np.isfinite(baseline)
    s, b = student[ok], baseline[ok]
    rel = S.relative_performance(s, b)
    return {
        "n": int(ok.sum()),
        "failed": int((~ok).sum()),
        "above": int((s > b).sum()),
        "mean_ratio": float(np.nanmean(rel.values)) if len(s) else float("nan"),
        "ratio_label": rel.label,
        "ratio_kind": rel.kind,
        "ttest": S.ttest_1samp(rel.values, 1.0, "greater", name=f"{label}: ratio > 1"),
        "signed_rank": S.signed_rank(s, b, "greater", name=f"{label}: student - closest > 0"),
    }


def run_unseen(
    map_run: str | Path,
    student: str | Path,
    out: str | Path,
    *,
    pairs: int = 30,
    runs: int = 10,
    seed: int = 0,
    max_decisions: int | None = None,
    executor=None,
    backend: str | None = None,
) -> dict:
    """Evaluate the student and the closest-body baseline on the unseen bodies; write
    `OUT/unseen.json` and `OUT/unseen.png`. Returns the summary."""
    from morphdistill.controllers import load_controller
    from morphdistill.distill.teachers import load_map, map_task
    from morphdistill.evaluation import evaluate
    from morphdistill.fileio import atomic_write_text
    from morphdistill.sim import DEFAULT_BACKEND

    out = Path(out)
    student_path = Path(student)
    if student_path.is_dir():
        student_path = student_path / "student.npz"
    kind, params, _ = load_controller(student_path)
    elites = load_map(map_run)
    task = map_task(map_run)
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0,)))
    u = unseen_bodies(elites.bodies, elites.fitness, pairs, rng)
    if len(u.bodies) == 0:
        raise ValueError("the sampled paths hold no unseen valid bodies; try more --pairs")
    kw = dict(
        repeats=runs,
        executor=executor,
        backend=backend or DEFAULT_BACKEND,
        max_decisions=max_decisions,
    )
    stu = evaluate(
        task,
        list(u.bodies),
        np.tile(params, (len(u.bodies), 1)),
        kind=kind,
        seed=np.random.SeedSequence(seed, spawn_key=(1,)),
        **kw,
    )
    base = evaluate(
        task,
        list(u.bodies),
        elites.params[u.closest],
        kind="global_fc",
        seed=np.random.SeedSequence(seed, spawn_key=(2,)),
        **kw,
    )
    s_fit, b_fit = stu.fitness, base.fitness
    ok = np.isfinite(s_fit) & np.isfinite(b_fit)
    c = model_comparison(s_fit, b_fit, kind)  # the unseen study's numbers for this student
    summary = {
        "map": str(map_run),
        "student": str(student_path),
        "kind": kind,
        "task": task,
        "pairs": len(u.pairs),
        "unseen_bodies": len(u.bodies),
        "failed": c["failed"],
        "student_better": c["above"],
        "mean_ratio": c["mean_ratio"] if c["n"] else None,
        "ratio": c["ratio_label"],
        "ratio_kind": c["ratio_kind"],
        "p_ttest_greater": c["ttest"].as_dict()["p"],
        "runs": runs,
        "seed": seed,
        "bodies": [
            {
                "body": B.format_body(u.bodies[i]),
                "pair": int(u.pair[i]),
                "step": int(u.step[i]),
                "closest": B.format_body(elites.bodies[u.closest[i]]),
                "distance": int(u.distance[i]),
                "student": None if not np.isfinite(s_fit[i]) else float(s_fit[i]),
                "baseline": None if not np.isfinite(b_fit[i]) else float(b_fit[i]),
                "error": stu.errors[i] or base.errors[i],
            }
            for i in range(len(u.bodies))
        ],
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / UNSEEN_FILE, json.dumps(summary, indent=1))
    plot_unseen(s_fit[ok], b_fit[ok], summary, out / "unseen.png")
    return summary


def plot_unseen(student: np.ndarray, baseline: np.ndarray, summary: dict, path: Path) -> Path:
    """Scatter of student vs closest-body baseline fitness with the diagonal (Fig. 11)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from morphdistill.fileio import save_figure

    fig, ax = plt.subplots(figsize=(5, 5))
    ax.scatter(baseline, student, s=12, alpha=0.7)
    lo = float(min(student.min(initial=0), baseline.min(initial=0)))
    hi = float(max(student.max(initial=0), baseline.max(initial=0)))
    ax.plot([lo, hi], [lo, hi], "k:", lw=1)
    ax.set_xlabel("closest map controller (baseline) fitness")
    ax.set_ylabel(f"distilled {summary['kind']} fitness")
    ax.set_title(f"{summary['student_better']} of {len(student)} unseen bodies above the diagonal")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path
