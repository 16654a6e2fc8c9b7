"""Undisturbed terrain (`sim.engine.lazy`): the same worlds, bit for bit, as simulating it all.

A BridgeWalker robot simulates only the bridge groups it has reached and takes the others from
the robot-free run of the bridge. Every case here runs the same bodies and actions twice, with
`lazy_terrain=True` (the default) and False (every group simulated for every robot, the engine
as before), and compares everything the engine hands out and its whole world (`full_state`:
the groups left out filled in from the table) after every step. The cases cover the ways a group
joins: robots that walk onto later groups (bang-bang gaits, 400 steps), a step run again from its
start (`reruns`), and instabilities with groups left out.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from engine_parity_helpers import action

from morphdistill.bodies import parse_body, random_body
from morphdistill.sim.engine import EngineBatch
from morphdistill.sim.engine import batch as batch_module
from morphdistill.sim.engine.layout import pack_rows
from morphdistill.sim.engine.world import build_world

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("evogym") is None, reason="evogym's world files are not installed"
)

BRIDGE = "BridgeWalker-v0"
# soft-heavy bodies that bang-bang control folds onto themselves (test_engine_termination)
FOLDING = ["43442/2.232/..333/...32/....2", "44242/32232/.2.2./443../2.422"]


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.uint8)


def _gaits(n: int, seed: int):
    """Bang-bang gaits: per robot a frequency and per actuator a phase."""
    rng = np.random.default_rng(seed)
    return rng.uniform(0.1, 0.6, size=n), rng.uniform(0, 2 * np.pi, size=(n, 25))


def _run_both(bodies, steps: int, control):
    """Both batches through `steps` steps of `control`; (the lazy batch, which robots turned
    unstable)."""
    lazy = EngineBatch(BRIDGE, bodies)
    full = EngineBatch(BRIDGE, bodies, lazy_terrain=False)
    assert lazy._table is not None and full._table is None
    unstable = np.zeros(lazy.n, dtype=bool)
    for t in range(steps):
        acts = control(t, lazy)
        a, b = lazy.step(acts), full.step(acts)
        unstable |= a.unstable
        for field in ("reward", "goal", "unstable"):
            np.testing.assert_array_equal(
                _bits(getattr(a, field)), _bits(getattr(b, field)), err_msg=f"{field}, step {t}"
            )
        for x, y in zip(lazy.full_state(), full.full_state(), strict=True):
            np.testing.assert_array_equal(_bits(x), _bits(y), err_msg=f"world, step {t}")
        np.testing.assert_array_equal(_bits(lazy.snap_vel), _bits(full.snap_vel))
    return lazy, unstable


def test_walking_robots_match_the_whole_bridge():
    rng = np.random.default_rng(5)
    bodies = [random_body(rng) for _ in range(24)]
    freq, phase = _gaits(len(bodies), 1)

    def control(t, eb):
        return [
            1.1 + 0.5 * np.sign(np.sin(t * freq[b] + phase[b, : eb.n_actuators[b]]))
            for b in range(eb.n)
        ]

    lazy, _ = _run_both(bodies, 400, control)
    reached = lazy.live[:, 1:].sum(axis=1)
    # the check means something: robots joined groups past their start, some steps ran again
    assert reached.min() >= 2 and reached.max() >= 4, reached
    assert lazy.reruns.sum() > 0
    assert (lazy.live[:, 1:] == 0).any()  # and some groups were never simulated


def test_instabilities_with_groups_left_out():
    bodies = [parse_body(s) for s in FOLDING] * 3
    seeds = [7000 + k for k in range(len(bodies))]

    def control(t, eb):
        return [action("rand", seeds[b], int(eb.n_actuators[b]), t) for b in range(eb.n)]

    lazy, unstable = _run_both(bodies, 300, control)
    assert unstable.any(), "expected a folding body to become unstable within 300 steps"
    # with groups left out an unstable step runs again with all of them
    assert lazy.live[unstable].all()
    assert lazy.reruns[unstable].min() >= 1


def test_decide_matches_step_and_the_whole_bridge():
    rng = np.random.default_rng(11)
    bodies = [random_body(rng) for _ in range(8)]
    lazy = EngineBatch(BRIDGE, bodies)
    full = EngineBatch(BRIDGE, bodies, lazy_terrain=False)
    rows = np.arange(len(bodies))
    for _ in range(30):
        acts = np.where(rng.random((len(bodies), 25)) < 0.5, 0.6, 1.6)
        a, b = lazy.decide(rows, acts, 5), full.decide(rows, acts, 5)
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(_bits(x), _bits(y))
    for x, y in zip(lazy.full_state(), full.full_state(), strict=True):
        np.testing.assert_array_equal(_bits(x), _bits(y))


def test_reset_leaves_the_groups_out_again():
    rng = np.random.default_rng(3)
    bodies = [random_body(rng) for _ in range(4)]
    eb = EngineBatch(BRIDGE, bodies)
    eb.step([np.ones(int(k)) for k in eb.n_actuators])
    assert eb.live[:, 1:].any()
    eb.reset()
    assert (eb.live[:, 0] == 1).all() and not eb.live[:, 1:].any()


def test_the_table_belongs_to_its_terrain():
    first = pack_rows(build_world(BRIDGE, random_body(np.random.default_rng(0))))
    table = batch_module._terrain_table(BRIDGE, [first])
    assert table is not None and table.length >= 0
    rows = pack_rows(build_world(BRIDGE, random_body(np.random.default_rng(1))))
    assert table.holds(rows)
    moved = dict(rows)
    moved["pos0"] = rows["pos0"].copy()
    moved["pos0"][-1, 0] += 1e-12  # another terrain: not this table's
    assert not table.holds(moved)
    # the table (one per process) grows to what is asked and keeps what it had
    table.ensure(10)
    first = table.arrays()[0][:11].copy()
    more = table.length + 50
    table.ensure(more)
    assert table.length == more + 1
    np.testing.assert_array_equal(table.arrays()[0][:11], first)


def test_walker_has_no_terrain_groups():
    eb = EngineBatch("Walker-v0", [random_body(np.random.default_rng(0))])
    assert eb._table is None and eb.live.shape[1] == 1
