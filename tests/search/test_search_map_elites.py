"""MAP-Elites: emitter invariants, insertion rule, descriptors, state round trip (no simulator)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from morphdistill.bodies import descriptors, is_valid, n_active, n_voxels, random_body
from morphdistill.search.map_elites import (
    N_CELLS,
    QD_OFFSET,
    MapElites,
    MapElitesParams,
    emit_children,
    map_stats,
    pick_parent_cells,
)


def _filled(me: MapElites, rng_seed: int = 0, gens: int = 3) -> MapElites:
    rng = np.random.default_rng(rng_seed)
    for _ in range(gens):
        batch = me.ask()
        me.tell(rng.normal(size=len(batch)))
    return me


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 8))
def test_every_child_is_a_valid_body_and_one_operator_applies(seed, n):
    rng = np.random.default_rng(seed)
    parents = np.stack([random_body(rng) for _ in range(n)])
    params = rng.normal(size=(n, 20))
    kids = emit_children(parents, params, rng, body_mutation_prob=0.5, sigma=0.1)
    assert len(kids) == n
    for i in range(n):
        body = kids.bodies[i]
        assert body.dtype == np.int8 and body.shape == (5, 5)
        assert is_valid(body, min_actuators=2)
        if kids.origin[i] == "body":
            # the Foundation's operator: >= 5 voxels, differs from the parent; weights untouched
            assert n_voxels(body) >= 5 and n_active(body) >= 2
            assert not np.array_equal(body, parents[i])
            assert np.array_equal(kids.params[i], params[i])
        else:
            assert kids.origin[i] == "controller"
            assert np.array_equal(body, parents[i])
            assert np.all(kids.params[i] != params[i])  # N(0, 0.1) on *every* weight


def test_emitter_does_not_modify_parents():
    rng = np.random.default_rng(1)
    parents = np.stack([random_body(rng) for _ in range(4)])
    params = rng.normal(size=(4, 5))
    p0, w0 = parents.copy(), params.copy()
    emit_children(parents, params, rng)
    assert np.array_equal(parents, p0) and np.array_equal(params, w0)


def test_operator_mix_and_sigma():
    rng = np.random.default_rng(2)
    parents = np.stack([random_body(rng) for _ in range(400)])
    params = np.zeros((400, 2000))
    kids = emit_children(parents, params, rng)
    share = np.mean([o == "body" for o in kids.origin])
    assert 0.4 < share < 0.6
    ctrl = np.array([o == "controller" for o in kids.origin])
    assert abs(kids.params[ctrl].std() - 0.1) < 0.005


def test_only_body_or_only_controller_when_prob_is_extreme():
    rng = np.random.default_rng(3)
    parents = np.stack([random_body(rng) for _ in range(10)])
    params = rng.normal(size=(10, 3))
    assert set(emit_children(parents, params, rng, body_mutation_prob=1.0).origin) == {"body"}
    assert set(emit_children(parents, params, rng, body_mutation_prob=0.0).origin) == {"controller"}


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_filled=st.integers(1, 40))
def test_parents_are_distinct_filled_cells(seed, n_filled):
    rng = np.random.default_rng(seed)
    filled = np.sort(rng.choice(N_CELLS, size=n_filled, replace=False))
    picked = pick_parent_cells(filled, 16, rng)
    assert len(picked) == min(16, n_filled)
    assert len(set(picked.tolist())) == len(picked)
    assert set(picked.tolist()) <= set(filled.tolist())


def test_first_generation_is_random_then_children_of_distinct_elites(fake_init):
    me = MapElites(MapElitesParams(), seed=0, init_params=fake_init)
    first = me.ask()
    assert len(first) == 16 and set(first.origin) == {"random"}
    assert np.all(first.parent == -1)
    assert all(is_valid(b, min_actuators=2) for b in first.bodies)
    me.tell(np.arange(16, dtype=float))
    n_filled = len(me.filled_cells())
    batch = me.ask()
    assert len(batch) == min(16, n_filled)  # fewer while fewer are filled
    assert len(set(batch.parent.tolist())) == len(batch)
    el = me.elites()
    by_cell = {int(c): i for i, c in enumerate(el["index"])}
    for i, cell in enumerate(batch.parent):
        j = by_cell[int(cell)]
        if batch.origin[i] == "body":
            assert np.array_equal(batch.params[i], el["params"][j])
        else:
            assert np.array_equal(batch.bodies[i], el["bodies"][j])


def test_random_newcomers_are_appended(fake_init):
    me = _filled(MapElites(MapElitesParams(n_random=3), seed=0, init_params=fake_init))
    assert len(MapElites(MapElitesParams(n_random=3), init_params=fake_init).ask()) == 16 + 3
    batch = me.ask()
    assert batch.origin[-3:] == ("random",) * 3
    assert np.all(batch.parent[-3:] == -1)
    assert len(batch) == min(16, len(me.filled_cells())) + 3


def test_elites_sit_in_their_descriptor_cell(fake_init):
    me = _filled(MapElites(seed=5, init_params=fake_init), gens=5)
    el = me.elites()
    for b, v, a in zip(el["bodies"], el["voxels"], el["active"], strict=True):
        assert descriptors(b) == (v, a)
    assert np.all(el["active"] >= 2) and np.all(el["active"] <= el["voxels"])


def test_child_replaces_elite_only_if_strictly_fitter(fake_init):
    me = MapElites(MapElitesParams(batch_size=1), seed=0, init_params=fake_init)
    me.ask()
    me.tell(np.array([1.0]))
    (cell,) = me.filled_cells()
    original = me.elites()["params"][0].copy()

    def child_into_same_cell(fitness):
        # force a controller mutation (same body, same cell)
        me.params = MapElitesParams(batch_size=1, body_mutation_prob=0.0)
        batch = me.ask()
        assert batch.parent[0] == cell
        me.tell(np.array([fitness]))
        return batch

    child_into_same_cell(1.0)  # equal: kept out
    assert np.array_equal(me.elites()["params"][0], original)
    assert me.elites()["fitness"][0] == 1.0
    b = child_into_same_cell(1.5)  # strictly fitter: replaces
    assert np.array_equal(me.elites()["params"][0], b.params[0])
    assert me.elites()["fitness"][0] == 1.5


def test_failed_evaluations_are_not_inserted(fake_init):
    me = MapElites(seed=0, init_params=fake_init)
    batch = me.ask()
    fit = np.full(len(batch), np.nan)
    counts = me.tell(fit)
    assert counts["failed"] == 16 and len(me.filled_cells()) == 0
    assert me.n_failed == 16 and me.generation == 1


def test_tell_checks_shape_and_order(fake_init):
    me = MapElites(seed=0, init_params=fake_init)
    with pytest.raises(RuntimeError, match="call ask"):
        me.tell(np.zeros(16))
    me.ask()
    with pytest.raises(ValueError, match=r"fitness must have shape \(16,\); got \(3,\)"):
        me.tell(np.zeros(3))


def test_asking_twice_gives_the_same_batch(fake_init):
    me = _filled(MapElites(seed=1, init_params=fake_init))
    a, b = me.ask(), me.ask()
    assert np.array_equal(a.bodies, b.bodies) and np.array_equal(a.params, b.params)


def test_state_dict_round_trip_is_bit_exact(fake_init):
    me = _filled(MapElites(seed=7, init_params=fake_init), gens=4)
    me.ask()  # a pending ask is not part of the state
    state = me.state_dict()
    other = MapElites(seed=123, init_params=fake_init)
    other.load_state_dict(state)
    for k in ("index", "fitness", "bodies", "params"):
        assert np.array_equal(me.elites()[k], other.elites()[k])
    a, b = me.ask(), other.ask()
    assert np.array_equal(a.bodies, b.bodies)
    assert np.array_equal(a.params, b.params)
    f = np.linspace(-1, 1, len(a))
    me.tell(f)
    other.tell(f)
    assert me.state_dict()["rng"] == other.state_dict()["rng"]
    for k in ("index", "fitness", "bodies", "params"):
        assert np.array_equal(me.elites()[k], other.elites()[k])


def test_map_stats_definition():
    s = map_stats(np.array([-1.0, 0.5]))
    assert s["filled"] == 2 and s["coverage"] == 2 / 625
    assert s["qd_score"] == pytest.approx((-1.0 - QD_OFFSET) + (0.5 - QD_OFFSET))
    assert s["max_fitness"] == 0.5 and s["mean_fitness"] == -0.25
