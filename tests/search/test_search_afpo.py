"""AFPO: dominance counting, fill-by-level selection, ages, fixed/joint bodies (no simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from morphdistill.bodies import named_body
from morphdistill.search.afpo import (
    Afpo,
    AfpoParams,
    dominators,
    select_survivors,
    sort_by_objectives,
)


def test_dominators_count_not_rank():
    # a chain: everyone is dominated by all fitter ones of the same age
    level, _ = dominators([3.0, 2.0, 1.0, 0.0], [0, 0, 0, 0])
    assert level.tolist() == [0, 1, 2, 3]


def test_trade_off_is_non_dominated():
    # old but fit vs young but weak: neither dominates the other
    level, _ = dominators([5.0, 3.0, 2.0], [4, 0, 1])
    # 2 (fitness 2, age 1) is dominated by 1 (fitness 3, age 0) only
    assert level.tolist() == [0, 0, 1]


def test_fitness_tie_goes_to_the_younger():
    level, _ = dominators([1.0, 1.0], [3, 2])
    assert level.tolist() == [1, 0]


def test_exact_ties_never_dominate_each_other_and_the_later_one_wins():
    # identical (fitness, age): the one visited first in the stable age sort is dominated
    level, visit = dominators([1.0, 1.0, 1.0], [0, 0, 0])
    assert visit.tolist() == [0, 1, 2]
    # 0 is dominated by 1 and 2; 1 only by 2 (0 already lost to 1); 2 by no one
    assert level.tolist() == [2, 1, 0]


def test_nan_fitness_is_dominated_by_everyone():
    level, _ = dominators([float("nan"), 0.0, -1.0], [5, 0, 0])
    assert level.tolist() == [2, 0, 1]


def test_sort_by_level_then_fitness_then_age():
    fit, age = [1.0, 2.0, 2.0, 0.5], [1, 3, 2, 0]
    level, visit = dominators(fit, age)
    # idx1 (2.0, age 3) is dominated by idx2 (2.0, age 2); nobody else is dominated
    assert level.tolist() == [0, 1, 0, 0]
    assert sort_by_objectives(fit, age, level, visit) == [2, 0, 3, 1]


def test_equal_fitness_in_a_level_sorts_younger_first():
    # (1.0, age 0) and (1.0, age 0) tie exactly; (3.0, age 4) trades off against both
    fit, age = [3.0, 1.0, 1.0], [4, 0, 0]
    level, visit = dominators(fit, age)
    assert level.tolist() == [0, 1, 0]
    assert sort_by_objectives(fit, age, level, visit) == [0, 2, 1]


def test_sort_within_level_is_fitness_descending():
    fit, age = [1.0, 3.0, 2.0], [0, 2, 1]  # all non-dominated (fitter = older)
    level, visit = dominators(fit, age)
    assert level.tolist() == [0, 0, 0]
    assert sort_by_objectives(fit, age, level, visit) == [1, 2, 0]


def test_selection_takes_whole_levels_while_they_fit():
    fit = [6.0, 5.0, 4.0, 3.0, 2.0, 1.0]
    chosen = select_survivors(fit, [0] * 6, 3, np.random.default_rng(0))
    assert chosen == [0, 1, 2]


def test_selection_of_a_partial_level_keeps_its_best_and_uses_rank_bias():
    # 5 non-dominated individuals (fitter = older), 3 places
    fit, age = [1.0, 2.0, 3.0, 4.0, 5.0], [0, 1, 2, 3, 4]
    rng = np.random.default_rng(42)
    chosen = select_survivors(fit, age, 3, rng)
    assert chosen[0] == 4  # the level's first (highest fitness) always goes in
    assert len(set(chosen)) == 3
    # replay the authors' rule with the same stream: rank i when log i/log L <= u < log(i+1)/log L
    ranked = [4, 3, 2, 1, 0]
    replay = np.random.default_rng(42)
    expect = [4]
    while len(expect) < 3:
        u = replay.random()
        for r in range(1, 5):
            if math.log(r) / math.log(5) <= u < math.log(r + 1) / math.log(5):
                if ranked[r] not in expect:
                    expect.append(ranked[r])
    assert chosen == expect


def test_rank_bias_favours_better_ranks():
    fit, age = list(range(1, 9)), list(range(8))  # 8 non-dominated, ranked 7, 6, ..., 0
    counts = np.zeros(8)
    rng = np.random.default_rng(0)
    for _ in range(2000):
        for i in select_survivors([float(f) for f in fit], age, 2, rng)[1:]:
            counts[i] += 1
    # rank 1 (index 6) is picked with prob log(2)/log(8) = 1/3,
    # rank 7 (index 0) with log(8/7)/log(8)
    assert counts[6] / 2000 == pytest.approx(1 / 3, abs=0.04)
    assert counts[0] / 2000 == pytest.approx(math.log(8 / 7) / math.log(8), abs=0.03)
    assert counts[7] == 0  # rank 0 only enters as the level's first member


def test_selection_mixes_levels():
    # level 0: {0, 1}; level 1: {2, 3, 4}; 4 places -> both of level 0, best of level 1, one more
    fit, age = [10.0, 1.0, 9.0, 8.0, 0.5], [5, 0, 6, 7, 1]
    level, _ = dominators(fit, age)
    assert level.tolist() == [0, 0, 1, 2, 1]
    chosen = select_survivors(fit, age, 4, np.random.default_rng(3))
    assert chosen[:2] == [0, 1] and chosen[2] == 2
    assert len(set(chosen)) == 4


def test_selection_needs_enough_individuals():
    with pytest.raises(ValueError, match="need at least 4"):
        select_survivors([1.0, 2.0], [0, 0], 4, np.random.default_rng(0))


def test_generation_zero_then_children_inherit_age_and_newcomers_are_zero(fake_init):
    a = Afpo(
        AfpoParams(population=4, n_random=1),
        seed=0,
        fixed_bodies=named_body("biped"),
        init_params=fake_init,
    )
    first = a.ask()
    assert len(first) == 4 and set(first.origin) == {"random"}
    a.tell(np.array([0.1, 0.4, 0.2, 0.3]))
    assert a.pop.age.tolist() == [0, 0, 0, 0]  # the initial population is ranked, not aged
    assert a.pop.fitness.tolist() == [0.4, 0.3, 0.2, 0.1]
    batch = a.ask()
    assert len(batch) == 5
    assert batch.parent[:4].tolist() == a.pop.ids.tolist() and batch.parent[4] == -1
    assert a._pending["age"].tolist() == [0, 0, 0, 0, 0]
    a.tell(np.array([0.0, 0.0, 0.0, 0.0, 9.0]))
    assert len(a.pop.params) == 4
    assert np.all(a.pop.age >= 1)  # every survivor aged by one
    # the newcomer is the fittest and youngest: it survives, with age 1
    assert a.pop.fitness[0] == 9.0 and a.pop.age[0] == 1


def test_fixed_bodies_mutate_only_the_controller_and_evaluate_jointly(fake_init):
    bodies = np.stack([named_body("biped"), named_body("worm")])
    a = Afpo(
        AfpoParams(population=3, n_random=1), seed=1, fixed_bodies=bodies, init_params=fake_init
    )
    b0 = a.ask()
    items_b, items_p = a.eval_items(b0)
    assert items_b.shape == (6, 5, 5) and items_p.shape == (6, b0.params.shape[1])
    assert np.array_equal(items_b[0], bodies[0]) and np.array_equal(items_b[1], bodies[1])
    assert np.array_equal(items_p[0], items_p[1]) and np.array_equal(items_p[0], b0.params[0])
    a.tell(np.array([[0.5, 0.1], [0.2, 0.3], [0.9, -1.0]]), joint="min")
    assert a.pop.fitness.tolist() == [0.2, 0.1, -1.0]
    parents = a.pop.params.copy()
    b1 = a.ask()
    assert set(b1.origin[:3]) == {"controller"}
    for i in range(3):
        assert np.all(b1.params[i] != parents[i])
    assert b1.bodies.shape == (4, 5, 5)


def test_joint_mean_and_max(fake_init):
    for how, expect in (("mean", [0.3, 0.25]), ("max", [0.5, 0.3])):
        a = Afpo(
            AfpoParams(population=2),
            seed=0,
            fixed_bodies=np.stack([named_body("biped"), named_body("worm")]),
            init_params=fake_init,
        )
        a.ask()
        a.tell(np.array([[0.5, 0.1], [0.2, 0.3]]), joint=how)
        assert sorted(a.pop.fitness.tolist(), reverse=True) == pytest.approx(expect)


def test_start_params_seed_every_initial_individual_and_newcomer(fake_init):
    start = np.arange(12, dtype=float)
    a = Afpo(
        AfpoParams(population=3, n_random=2),
        seed=0,
        fixed_bodies=named_body("worm"),
        init_params=fake_init,
        start_params=start,
    )
    first = a.ask()
    assert all(np.array_equal(p, start) for p in first.params)
    a.tell(np.zeros(3))
    batch = a.ask()
    assert np.array_equal(batch.params[3], start) and np.array_equal(batch.params[4], start)
    assert not np.array_equal(batch.params[0], start)


def test_evolving_bodies_when_none_are_fixed(fake_init):
    a = Afpo(AfpoParams(population=8, n_random=0), seed=0, init_params=fake_init)
    a.ask()
    a.tell(np.linspace(0, 1, 8))
    parents_b, parents_p = a.pop.bodies.copy(), a.pop.params.copy()
    batch = a.ask()
    for i in range(8):
        if batch.origin[i] == "body":
            assert np.array_equal(batch.params[i], parents_p[i])
            assert not np.array_equal(batch.bodies[i], parents_b[i])
        else:
            assert np.array_equal(batch.bodies[i], parents_b[i])


def test_state_dict_round_trip(fake_init):
    a = Afpo(
        AfpoParams(population=5), seed=3, fixed_bodies=named_body("biped"), init_params=fake_init
    )
    rng = np.random.default_rng(0)
    for _ in range(3):
        a.tell(rng.normal(size=len(a.ask())))
    b = Afpo(
        AfpoParams(population=5), seed=99, fixed_bodies=named_body("biped"), init_params=fake_init
    )
    b.load_state_dict(a.state_dict())
    x, y = a.ask(), b.ask()
    assert np.array_equal(x.params, y.params) and np.array_equal(x.parent, y.parent)
    f = rng.normal(size=len(x))
    a.tell(f)
    b.tell(f)
    for k in ("params", "fitness", "age", "ids"):
        assert np.array_equal(getattr(a.pop, k), getattr(b.pop, k))


def test_both_searchers_ask_and_tell_in_one_shape():
    """ask_items / tell_items: the run loop's one shape; AFPO's equals ask + eval_items + tell."""
    from morphdistill.search.afpo import Afpo, AfpoParams
    from morphdistill.search.map_elites import MapElites, MapElitesParams

    fixed = np.stack([named_body("biped"), named_body("worm")])
    a = Afpo(AfpoParams(population=4), seed=1, fixed_bodies=fixed, joint="mean")
    b = Afpo(AfpoParams(population=4), seed=1, fixed_bodies=fixed)
    me = MapElites(MapElitesParams(batch_size=4), seed=1)
    rng = np.random.default_rng(0)
    for _ in range(3):
        bodies, params = a.ask_items()
        batch = b.ask()
        want_bodies, want_params = b.eval_items(batch)
        np.testing.assert_array_equal(bodies, want_bodies)
        np.testing.assert_array_equal(params, want_params)
        assert params.shape == (len(batch) * 2, a.n_params)
        fit = rng.normal(size=len(params))
        assert a.tell_items(fit) == b.tell(fit.reshape(len(batch), 2), "mean")
        mb, mp = me.ask_items()
        assert mb.shape == (len(mp), 5, 5) and mp.shape[1] == me.n_params
        me.tell_items(rng.normal(size=len(mp)))
    assert a.state_dict().keys() == b.state_dict().keys()
    np.testing.assert_array_equal(a.best()[1], b.best()[1])
    assert me.stats()["filled"] >= 1
