"""Teacher selection on hand-made archives: top-k floor counts, best, spread, errors, real maps."""

from __future__ import annotations

import numpy as np
import pytest

from morphdistill.distill.teachers import (
    TeacherError,
    farthest_points,
    parse_spec,
    select,
    select_teachers,
)


def _archive(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """n distinct feasible cells (voxels >= active >= 2) with random distinct fitness."""
    cells = np.array([(v, a) for v in range(2, 26) for a in range(2, v + 1)])
    rng = np.random.default_rng(seed)
    cells = cells[rng.choice(len(cells), size=n, replace=False)]
    return rng.permutation(n).astype(np.float64) * 0.1 - 3.0, cells


@pytest.mark.parametrize(("spec", "count"), [("top:10%", 29), ("top:40%", 118), ("top:75%", 222)])
def test_top_k_is_the_floor_on_the_papers_map(spec, count):
    fitness, cells = _archive(296)
    idx = select(fitness, cells, spec)
    assert len(idx) == count  # the paper's 29 / 118 / 222 (rounding would give 30 for 10%)
    assert len(select(fitness, cells, "top:100%")) == 296
    chosen = fitness[idx]
    assert np.all(np.diff(chosen) <= 0)  # best first
    assert chosen.min() > np.delete(fitness, idx).max()  # exactly the fittest ones


@pytest.mark.parametrize(("n", "k", "expected"), [(10, "12.5", 1), (8, "12.5", 1), (7, "12.5", 0)])
def test_top_k_fractional_percent_is_exact(n, k, expected):
    fitness, cells = _archive(n, seed=n)
    if expected == 0:
        with pytest.raises(TeacherError, match="selects no teacher"):
            select(fitness, cells, f"top:{k}%")
    else:
        assert len(select(fitness, cells, f"top:{k}%")) == expected


def test_best_and_all_order_ties_by_cell():
    fitness = np.array([1.0, 2.0, 2.0, 0.5])
    cells = np.array([[5, 2], [9, 3], [4, 2], [6, 6]])
    assert select(fitness, cells, "all").tolist() == [2, 1, 0, 3]  # tie at 2.0: lower cell first
    assert select(fitness, cells, "best:2").tolist() == [2, 1]
    with pytest.raises(TeacherError, match="only 4 elites"):
        select(fitness, cells, "best:5")


def test_spread_starts_at_the_best_and_reaches_the_extreme_cells():
    # a dense interior blob plus the three corners of the feasible triangle
    interior = [(v, a) for v in range(10, 14) for a in range(5, 9)]
    corners = [(2, 2), (25, 2), (25, 25)]
    cells = np.array(interior + corners)
    fitness = np.linspace(1.0, 0.0, len(cells))  # the interior is fitter than every corner
    idx = select(fitness, cells, "spread:4")
    assert len(set(idx.tolist())) == 4  # distinct elites
    assert 0 in idx  # the fittest elite seeds the selection
    assert {tuple(c) for c in cells[idx]} >= set(corners)
    assert np.all(np.diff(fitness[idx]) <= 0)  # returned best first


def test_farthest_points_is_greedy_max_min():
    rng = np.random.default_rng(7)
    pts = rng.integers(1, 26, size=(40, 2)).astype(float)
    chosen = farthest_points(pts, 8).tolist()
    assert chosen[0] == 0 and len(set(chosen)) == 8
    for i in range(1, 8):
        d = np.min(np.linalg.norm(pts[:, None] - pts[chosen[:i]][None], axis=2), axis=1)
        d[chosen[:i]] = -1
        assert d[chosen[i]] == d.max()
        assert chosen[i] == int(np.flatnonzero(d == d.max())[0])  # tie: the earlier (fitter) row


def test_spread_all_cells_and_duplicates_are_distinct():
    fitness, cells = _archive(30, seed=3)
    idx = select(fitness, cells, "spread:30")
    assert sorted(idx.tolist()) == list(range(30))
    same = np.array([[5, 3]] * 3)  # identical descriptors still give distinct elites
    assert sorted(select(np.array([3.0, 2.0, 1.0]), same, "spread:3").tolist()) == [0, 1, 2]


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("top10%", "bad teacher spec"),
        ("top:0%", "0 < K <= 100"),
        ("top:150%", "0 < K <= 100"),
        ("spread:0", "N >= 1"),
        ("best:-1", "bad teacher spec"),
        ("random:5", "bad teacher spec"),
    ],
)
def test_bad_specs(spec, message):
    with pytest.raises(TeacherError, match=message):
        parse_spec(spec)


def test_empty_map_is_an_error():
    with pytest.raises(TeacherError, match="no elites"):
        select(np.zeros(0), np.zeros((0, 2)), "all")


@pytest.mark.evogym
def test_select_from_a_real_map(tiny_map):
    from morphdistill.search.archive_view import elites_table, load_run_state

    kind, cfg, state, _ = load_run_state(tiny_map)
    table = elites_table(kind, cfg, state)
    n = len(table["fitness"])
    t = select_teachers(tiny_map, "all")
    assert len(t) == n and t.params.shape == (n, 7289) and t.bodies.shape == (n, 5, 5)
    # each teacher's cell is its body's descriptors, and its weights are the map's
    for b, c in zip(t.bodies, t.cells, strict=True):
        assert (int((b > 0).sum()), int(np.isin(b, (3, 4)).sum())) == tuple(c)
    ours = {(tuple(c), f) for c, f in zip(t.cells.tolist(), t.fitness, strict=True)}
    cols = zip(table["voxels"], table["active"], table["fitness"], strict=True)
    assert ours == {((int(v), int(a)), f) for v, a, f in cols}
    top = select_teachers(tiny_map, "top:50%")
    assert len(top) == n // 2 and np.array_equal(top.params, t.params[: n // 2])
    with pytest.raises(TeacherError, match="does not exist"):
        select_teachers(tiny_map / "nope", "all")
