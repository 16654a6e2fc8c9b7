"""Teacher selection: which elites of a MAP-Elites run teach the student.

Specs (docs/paper-facts.md, section 8.3):

* `all`: every elite (the authors' code used the whole map).
* `top:K%`: the floor(K% x n) fittest, so 10/40/75/100% of 296 give 29/118/222/296 as in the
  paper. K may be fractional (`top:12.5%`); the floor is exact (rational arithmetic).
* `best:N`: the N fittest.
* `spread:N`: N elites spread over the (voxels, active voxels) descriptor plane by farthest-point
  selection: start from the fittest elite, then repeatedly add the elite whose Euclidean distance
  to the nearest already chosen one is largest; ties go to the fitter elite, then the lower cell.
  The paper's "35 maximally spread individuals" gives no algorithm; this one is deterministic.

Elites are ordered best first (fitness descending, ties by cell index), and every selection is
returned in that order.

Teachers may also come from `evolve` (AFPO) runs: a run's champion teaches on its body (the paper's
Fig. 4: one champion per fixed body per repetition). Several runs (`--map` repeated) pool their
candidates before the spec selects.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from morphdistill.errors import MorphdistillError

_SPEC = re.compile(r"^(?:(all)|top:(\d+(?:\.\d+)?)%|(best|spread):(\d+))$")


class TeacherError(MorphdistillError, ValueError):
    """A bad teacher spec, an empty selection or a map run that cannot be read."""


@dataclass
class Teachers:
    """The selected elites, best first.

    Attributes:
        bodies: (T, 5, 5) int8.
        params: (T, P) float64 Global FC weights.
        fitness: (T,) float64 map fitness.
        cells: (T, 2) int64 (voxels, active voxels) descriptors.
        spec: the selection spec that chose them.
    """

    bodies: np.ndarray
    params: np.ndarray
    fitness: np.ndarray
    cells: np.ndarray
    spec: str = "all"

    def __len__(self) -> int:
        return len(self.fitness)

    def subset(self, idx: np.ndarray, spec: str) -> Teachers:
        """The teachers at `idx` (kept in the given order)."""
        idx = np.asarray(idx, dtype=np.int64)
        b, p, f, c = self.bodies, self.params, self.fitness, self.cells
        return Teachers(b[idx], p[idx], f[idx], c[idx], spec)


def parse_spec(spec: str) -> tuple[str, Fraction | int | None]:
    """`all` -> ("all", None); `top:K%` -> ("top", Fraction(K)); `best:N`, `spread:N` -> (mode, N).

    Raises:
        TeacherError: the spec is none of these.
    """
    m = _SPEC.match(str(spec).strip())
    if not m:
        raise TeacherError(
            f"bad teacher spec {spec!r}; use all, top:K% (e.g. top:10%), best:N or spread:N"
        )
    if m.group(1):
        return "all", None
    if m.group(2) is not None:
        k = Fraction(m.group(2))
        if not 0 < k <= 100:
            raise TeacherError(f"top:K% needs 0 < K <= 100; got {spec!r}")
        return "top", k
    n = int(m.group(4))
    if n < 1:
        raise TeacherError(f"{m.group(3)}:N needs N >= 1; got {spec!r}")
    return m.group(3), n


def best_first(fitness: np.ndarray, cell_index: np.ndarray) -> np.ndarray:
    """Order of elites by fitness descending, ties by cell index ascending."""
    return np.lexsort((np.asarray(cell_index), -np.asarray(fitness, dtype=np.float64)))


def farthest_points(points: np.ndarray, n: int) -> np.ndarray:
    """Greedy farthest-point selection of `n` rows of `points` (K, D), starting at row 0.

    Rows are assumed ordered by preference (best first): on equal distance the earlier row wins.
    Returns the chosen row indices in the order they were chosen.
    """
    points = np.asarray(points, dtype=np.float64)
    if not 1 <= n <= len(points):
        raise TeacherError(f"cannot pick {n} spread points from {len(points)}")
    chosen = [0]
    nearest = np.linalg.norm(points - points[0], axis=1)
    for _ in range(n - 1):
        nearest[chosen] = -1.0  # never re-pick (distance 0 ties would otherwise repeat a point)
        nxt = int(np.argmax(nearest))  # argmax returns the first maximum: the fitter elite
        chosen.append(nxt)
        nearest = np.minimum(nearest, np.linalg.norm(points - points[nxt], axis=1))
    return np.asarray(chosen, dtype=np.int64)


def select(fitness: np.ndarray, cells: np.ndarray, spec: str) -> np.ndarray:
    """Indices (into the given arrays) of the elites `spec` selects, best first.

    Args:
        fitness: (n,) float64 elite fitness.
        cells: (n, 2) (voxels, active) descriptors; also the tie-break (lower cell first).
        spec: a teacher spec (see the module docstring).

    Raises:
        TeacherError: bad spec, or a selection that is empty or larger than the map.
    """
    fitness = np.asarray(fitness, dtype=np.float64)
    cells = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
    n = len(fitness)
    mode, value = parse_spec(spec)
    if n == 0:
        raise TeacherError("the map has no elites to teach")
    order = best_first(fitness, cells[:, 0] * 100 + cells[:, 1])
    if mode == "all":
        return order
    if mode == "top":
        k = math.floor(value * n / 100)
        if k == 0:
            raise TeacherError(
                f"{spec} of {n} elites selects no teacher (floor({float(value)}% x {n}) = 0)"
            )
        return order[:k]
    if value > n:
        raise TeacherError(f"{spec} asks for {value} teachers but the map has only {n} elites")
    if mode == "best":
        return order[:value]
    picked = order[farthest_points(cells[order], value)]
    return order[np.isin(order, picked)]


def load_map(run: str | Path) -> Teachers:
    """Every elite of a MAP-Elites run folder (its newest readable checkpoint), best first.

    Raises:
        TeacherError: not a readable `explore` run.
    """
    from morphdistill.search.archive_view import elites_table, load_run_state
    from morphdistill.search.runner import RunError

    try:
        kind, cfg, state, _ = load_run_state(run)
    except RunError as exc:
        raise TeacherError(f"--map: {exc}") from None
    if kind != "explore":
        raise TeacherError(
            f"--map {run} is an {kind!r} run; load_map reads explore (map) runs (load_run_teachers "
            "reads evolve runs too)"
        )
    t = elites_table(kind, cfg, state)
    cells = np.stack([t["voxels"], t["active"]], axis=1).astype(np.int64)
    order = best_first(t["fitness"], cells[:, 0] * 100 + cells[:, 1])
    return Teachers(
        bodies=np.asarray(t["bodies"], np.int8)[order],
        params=np.asarray(t["params"], np.float64)[order],
        fitness=np.asarray(t["fitness"], np.float64)[order],
        cells=cells[order],
    )


def load_champion(run: str | Path) -> Teachers:
    """The champion (fittest individual of the newest checkpoint) of an `evolve` (AFPO) run, as a
    teacher on each of the run's bodies: one teacher for a fixed-body run (the paper's Fig. 4), K
    teachers sharing one controller for a joint run on K bodies. The fitness is the champion's
    fitness on that body (its per-body detail for a joint run).

    Raises:
        TeacherError: not a readable evolve run, no population yet, or a non-Global-FC champion.
    """
    from morphdistill.bodies import descriptors, resolve_body
    from morphdistill.search.archive_view import elites_table, load_run_state
    from morphdistill.search.runner import RunError

    try:
        kind, cfg, state, _ = load_run_state(run)
    except RunError as exc:
        raise TeacherError(f"--map: {exc}") from None
    if kind != "evolve":
        raise TeacherError(f"--map {run} is an {kind!r} run; expected an evolve (AFPO) run")
    if cfg.controller != "global_fc":
        raise TeacherError(
            f"--map {run}: its champion is a {cfg.controller} controller; teachers must be "
            "global_fc"
        )
    t = elites_table(kind, cfg, state)
    if len(t["fitness"]) == 0 or not np.isfinite(t["fitness"][0]):
        raise TeacherError(f"--map {run}: the evolve run has no evaluated population yet")
    bodies = np.stack([resolve_body(b) for b in cfg.bodies]).astype(np.int8)
    detail = np.asarray(t["detail"], np.float64).reshape(len(t["fitness"]), -1)[0]
    fitness = detail if len(detail) == len(bodies) else np.full(len(bodies), t["fitness"][0])
    cells = np.array([descriptors(b) for b in bodies], np.int64).reshape(-1, 2)
    params = np.tile(np.asarray(t["params"][0], np.float64), (len(bodies), 1))
    return Teachers(bodies, params, np.asarray(fitness, np.float64), cells)


def run_kind(run: str | Path) -> str:
    """`explore` or `evolve` (or another search kind) of a run folder."""
    from morphdistill.search.runner import RunError, read_run_config

    try:
        return read_run_config(Path(run))[0]
    except RunError as exc:
        raise TeacherError(f"--map: {exc}") from None


def load_run_teachers(run: str | Path) -> Teachers:
    """All candidate teachers of one run: every elite of an explore map (`load_map`), or the
    champion of an evolve run on its body or bodies (`load_champion`)."""
    kind = run_kind(run)
    if kind == "evolve":
        return load_champion(run)
    return load_map(run)


def _runs(run: str | Path | Sequence[str | Path]) -> list[Path]:
    runs = [run] if isinstance(run, str | Path) else list(run)
    if not runs:
        raise TeacherError("--map: give at least one explore or evolve run")
    return [Path(r) for r in runs]


def map_task(run: str | Path | Sequence[str | Path]) -> str:
    """The task the run(s) searched on; several runs must share one task."""
    from morphdistill.search.runner import RunError, read_run_config

    tasks = []
    for r in _runs(run):
        try:
            tasks.append(read_run_config(r)[1].task)
        except RunError as exc:
            raise TeacherError(f"--map: {exc}") from None
    if len(set(tasks)) > 1:
        raise TeacherError(
            f"--map: the runs are on different tasks ({', '.join(sorted(set(tasks)))}); "
            "teachers of one student must share a task"
        )
    return tasks[0]


def concat(parts: Sequence[Teachers], spec: str = "all") -> Teachers:
    """The teachers of several runs, in the given order."""
    return Teachers(
        bodies=np.concatenate([p.bodies for p in parts]),
        params=np.concatenate([p.params for p in parts]),
        fitness=np.concatenate([p.fitness for p in parts]),
        cells=np.concatenate([p.cells for p in parts]),
        spec=spec,
    )


def select_teachers(run: str | Path | Sequence[str | Path], spec: str) -> Teachers:
    """The teachers `spec` selects from one run or several (see the module docstring).

    Each run is an explore map (its elites) or an evolve run (its champion on its body); the
    candidates of all runs are pooled, then `spec` selects among them, best first.
    """
    parse_spec(spec)  # a bad spec fails before the map is read
    runs = _runs(run)
    pool = (
        load_run_teachers(runs[0])
        if len(runs) == 1
        else concat([load_run_teachers(r) for r in runs])
    )
    return pool.subset(select(pool.fitness, pool.cells, spec), spec)
