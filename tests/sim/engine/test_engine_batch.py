"""EngineBatch behaviour that needs no evogym simulator (only its world files)."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from engine_parity_helpers import action, parity_bodies

from morphdistill.sim.backend import BackendUnavailableError, make_batch
from morphdistill.sim.engine import EngineBatch
from morphdistill.sim.engine import world as world_mod

needs_world_files = pytest.mark.skipif(
    importlib.util.find_spec("evogym") is None, reason="evogym's world files are not installed"
)


@needs_world_files
def test_make_batch_builds_the_engine():
    batch = make_batch("engine", "Walker-v0", parity_bodies(n_random=2, seed=1))
    assert isinstance(batch, EngineBatch) and batch.n == 10


@needs_world_files
@pytest.mark.parametrize("env_id", ["Walker-v0", "BridgeWalker-v0"])
def test_threads_and_batch_composition_do_not_change_results(env_id):
    import numba

    bodies = parity_bodies(n_random=4, seed=3)
    runs = []
    for threads, order in ((1, slice(None)), (2, slice(None)), (2, slice(None, None, -1))):
        numba.set_num_threads(threads)
        batch = EngineBatch(env_id, bodies[order])
        idx = np.arange(len(bodies))[order]
        out = np.zeros((len(bodies), 20))
        for t in range(20):
            res = batch.step(
                [action("osc", int(i), int(batch.n_actuators[j]), t) for j, i in enumerate(idx)]
            )
            out[idx, t] = res.reward
        runs.append(out)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])


@needs_world_files
def test_reset_replays_the_same_episode_and_skipped_robots_wait():
    bodies = parity_bodies(n_random=2, seed=5)[:3]
    batch = EngineBatch("Walker-v0", bodies)
    acts = [[action("osc", b, int(batch.n_actuators[b]), t) for b in range(3)] for t in range(10)]
    first = [batch.step(a).reward for a in acts]
    batch.reset()
    again = [batch.step(a).reward for a in acts]
    np.testing.assert_array_equal(first, again)
    batch.reset()
    res = batch.step([acts[0][0], None, acts[0][2]])
    assert np.isnan(res.reward[1]) and not np.isnan(res.reward[0])
    pos, vel = batch.robot_points(1)
    np.testing.assert_array_equal(pos, batch.packed.pos0[1, : pos.shape[1]].T / 0.1 * 0.1)
    assert not vel.any()


@needs_world_files
def test_errors_name_the_fix():
    batch = EngineBatch("Walker-v0", parity_bodies(n_random=0, seed=0)[:1])
    with pytest.raises(ValueError, match=r"must have \d+ values"):
        batch.step([np.ones(3)])
    with pytest.raises(ValueError, match="one entry per robot"):
        batch.step([])
    with pytest.raises(ValueError, match="engine supports env_id"):
        EngineBatch("Climber-v0", parity_bodies(n_random=0, seed=0)[:1])


def test_missing_evogym_data_is_a_backend_error(monkeypatch):
    monkeypatch.setattr(world_mod.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(BackendUnavailableError, match="evogym is not installed"):
        world_mod.sim_files_dir()


@needs_world_files
def test_run_several_steps_per_call_equals_stepping():
    bodies = parity_bodies(n_random=3, seed=9)
    a = EngineBatch("Walker-v0", bodies)
    b = EngineBatch("Walker-v0", bodies)
    acts = [action("policy", i, int(a.n_actuators[i]), 0) for i in range(a.n)]
    coms = []
    for _ in range(5):
        a.step(acts)
        coms.append(a.com.copy())
    b.set_actions(range(b.n), acts)
    com, unstable, steps = b.run(np.arange(b.n), 5)
    np.testing.assert_array_equal(com.T, np.array(coms))
    np.testing.assert_array_equal(b.pos, a.pos)
    assert (steps == 5).all() and not unstable.any()


@needs_world_files
def test_any_action_form_sets_the_same_goals():
    """1-D float64 arrays take the batched path; lists, float32, (n, 1) columns and scalars the
    per-robot one: the same goals either way, and a wrong length is still named."""
    bodies = parity_bodies(n_random=3, seed=4)
    ref = EngineBatch("Walker-v0", bodies)
    n_act = [int(k) for k in ref.n_actuators]
    acts = [np.float32(action("osc", b, n_act[b], 3)).astype(np.float64) for b in range(ref.n)]
    ref.set_actions(range(ref.n), acts)
    forms = {
        "lists": [a.tolist() for a in acts],
        "float32": [a.astype(np.float32) for a in acts],
        "columns": [a[:, None] for a in acts],
        "mixed": [a[:, None] if b % 2 else a for b, a in enumerate(acts)],
    }
    for name, form in forms.items():
        other = EngineBatch("Walker-v0", bodies)
        other.set_actions(np.arange(other.n), form)
        np.testing.assert_array_equal(other.goal, ref.goal, err_msg=name)
    lone = np.zeros((5, 5), dtype=np.int8)
    lone[4] = [1, 1, 3, 1, 1]  # one actuator: a scalar action
    one = EngineBatch("Walker-v0", [lone])
    one.set_actions([0], [1.2])
    assert one._actions[0, 0] == 1.2
    # the right total over the batch, the wrong split: still an error naming the robot
    assert n_act[0] != n_act[1]
    swapped = [acts[1], acts[0], *acts[2:]]
    with pytest.raises(ValueError, match=r"action for robot 0 must have"):
        EngineBatch("Walker-v0", bodies).set_actions(range(len(bodies)), swapped)


@needs_world_files
def test_ticks_time_the_robots_of_the_last_call_only():
    from morphdistill.sim.engine import simd

    bodies = parity_bodies(n_random=0, seed=0)[:3]
    batch = EngineBatch("Walker-v0", bodies)
    batch.step([action("osc", b, int(batch.n_actuators[b]), 0) for b in range(3)])
    if simd._HAS_TSC:
        assert (batch.ticks > 0).all()
    else:  # no counter readable from user code: zeros, never a crash
        assert not batch.ticks.any()
    batch.step([None, action("osc", 1, int(batch.n_actuators[1]), 1), None])
    assert batch.ticks[0] == 0 and batch.ticks[2] == 0
    assert (batch.ticks[1] > 0) == simd._HAS_TSC


@needs_world_files
def test_bad_robot_indices_are_named_not_stepped():
    batch = EngineBatch("Walker-v0", parity_bodies(n_random=0, seed=0)[:3])
    before = batch.pos.copy()
    for rows, what in (
        ([3], "lie in 0..2"),
        ([-1], "lie in 0..2"),
        ([1, 1], "not repeat"),
        ([[0, 1]], "1-d list"),
        ([0.5], "integer"),
    ):
        with pytest.raises(ValueError, match=what):
            batch.run(np.array(rows), 1)
        with pytest.raises(ValueError, match=what):
            batch.decide(np.array(rows), np.ones((np.array(rows).size, 25)), 1)
    np.testing.assert_array_equal(batch.pos, before)  # nothing moved
    _, _, steps = batch.run(np.array([], dtype=np.int64), 1)  # no robots: nothing to do
    assert not steps.any()
    _, _, steps = batch.run([2, 0], 1)  # any order, a plain list
    assert steps.tolist() == [1, 0, 1]
