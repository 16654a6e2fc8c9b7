"""The rollout's batched engine path returns exactly what the per-robot Python path returns.

`EngineBatch.observe` (numba global views), `EngineBatch.decide` (one call per decision, the
robot stops at instability or at the goal inside the kernel) and the rollout's block noise draws
must not change a single bit: compared here against the numpy reference (`cell_features`,
`global_view`, `robot_points`) and `EngineBatch.step`, and pinned to numbers computed before the
fast path existed (evaluate on both tasks, a 3-generation explore run).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from engine_parity_helpers import CORNER_BODIES, action

from morphdistill.bodies import named_body, parse_body, random_body
from morphdistill.controllers import init_params
from morphdistill.evaluation import evaluate
from morphdistill.evaluation.policies import make_policy
from morphdistill.sim import rollout
from morphdistill.sim.engine import EngineBatch
from morphdistill.sim.observation import active_cells, cell_features, global_view

pytestmark = pytest.mark.evogym

# soft-heavy bodies that random bang-bang control drives unstable (test_engine_termination)
UNSTABLE_BODIES = ["43442/2.232/..333/...32/....2", "44242/32232/.2.2./443../2.422"]


def _bits(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.int64)


def _bodies(rng, n=6):
    names = [named_body(x) for x in ("biped", "worm", "triped")]
    extra = [parse_body(s) for s in (*UNSTABLE_BODIES, *CORNER_BODIES[1:3])]
    return names + extra + [random_body(rng) for _ in range(n)]


@pytest.mark.parametrize("env_id", ["Walker-v0", "BridgeWalker-v0"])
def test_observe_is_the_numpy_reference(env_id, rng):
    bodies = _bodies(rng, 3)
    sim = EngineBatch(env_id, bodies)
    for t in range(6):
        acts = [action("osc", b, int(sim.n_actuators[b]), t) for b in range(sim.n)]
        sim.step(acts)
        rows = np.arange(sim.n)[t % 2 :: 1 + t % 2]
        noise = rng.normal(0.0, 0.01, (rows.size, 201))
        got = sim.observe(rows, 0.37 * t, noise)
        for j, b in enumerate(rows):
            pos, vel = sim.robot_points(int(b))
            ref = global_view(cell_features(bodies[b], pos, vel), 0.37 * t) + noise[j]
            np.testing.assert_array_equal(_bits(got[j]), _bits(ref))


# (body, bang-bang seed) pairs that go unstable in mid-decision with 5-step held actions
UNSTABLE_PAIRS = [(UNSTABLE_BODIES[0], 7004), (UNSTABLE_BODIES[1], 7005)]


@pytest.mark.parametrize("moved_goal", [True, False])
def test_decide_is_step_repeated(moved_goal):
    """Same rewards, stops, goal/unstable flags and states as `step` called once per env step.
    With the goal moved next to the start robots pass it in mid-decision; with evogym's goal two
    robots go unstable in mid-decision."""
    bodies = [named_body(x) for x in ("biped", "worm", "triped")] + [parse_body(CORNER_BODIES[1])]
    seeds = [1, 2, 3, 4]
    if not moved_goal:
        bodies += [parse_body(b) for b, _ in UNSTABLE_PAIRS]
        seeds += [s for _, s in UNSTABLE_PAIRS]
    fast, slow = EngineBatch("Walker-v0", bodies), EngineBatch("Walker-v0", bodies)
    if moved_goal:
        goal_x = float(np.median(fast.com)) + 0.004
        for sim in (fast, slow):
            sim.spec = dataclasses.replace(sim.spec, goal_x=goal_x)
    cells = [active_cells(b) for b in bodies]
    alive = np.ones(len(bodies), bool)
    seen_goal = seen_unstable = 0
    for k in range(16):
        rows = np.flatnonzero(alive)
        if rows.size == 0:
            break
        acts = np.stack([action("rand", seeds[b], 25, k) for b in rows])
        reward, taken, goal, unstable = fast.decide(rows, acts, 5)
        stepping = alive.copy()
        for r in range(5):
            send = [None] * len(bodies)
            for j, b in enumerate(rows):
                if stepping[b]:
                    send[b] = acts[j][cells[b]]
            res = slow.step(send)
            for j, b in enumerate(rows):
                if stepping[b]:
                    assert taken[j] > r
                    assert _bits(reward[j, r]) == _bits(res.reward[b])
                else:
                    assert taken[j] <= r and np.isnan(reward[j, r])
            stepping &= ~(res.goal | res.unstable)
        np.testing.assert_array_equal(goal | unstable, ~stepping[rows])
        np.testing.assert_array_equal(_bits(fast.pos), _bits(slow.pos))
        np.testing.assert_array_equal(_bits(fast.snap_vel), _bits(slow.snap_vel))
        np.testing.assert_array_equal(_bits(fast.com), _bits(slow.com))
        seen_goal += int(goal.sum())
        seen_unstable += int(unstable.sum())
        alive[rows] &= ~(goal | unstable)
    if moved_goal:
        assert seen_goal >= 2, seen_goal
    else:
        assert seen_unstable == 2 and seen_goal == 0, (seen_unstable, seen_goal)


class _NoFastPath:
    """An EngineBatch seen through the plain PhysicsBatch protocol (no observe / decide)."""

    def __init__(self, sim: EngineBatch) -> None:
        self._sim = sim
        self.n = sim.n

    def reset(self):
        self._sim.reset()

    def step(self, actions):
        return self._sim.step(actions)

    def robot_points(self, b):
        return self._sim.robot_points(b)

    def close(self):
        pass


@pytest.mark.parametrize("env_id", ["Walker-v0", "BridgeWalker-v0"])
def test_rollout_fast_path_equals_python_path(env_id, rng):
    bodies = _bodies(rng, 3 if env_id == "Walker-v0" else 0)
    params = np.stack([init_params("global_fc", rng) for _ in bodies])
    policy = make_policy("global_fc", params, bodies)
    results = []
    for wrap in (False, True):
        sim = EngineBatch(env_id, bodies)
        sim.spec = dataclasses.replace(sim.spec, goal_x=float(np.median(sim.com)) + 0.004)
        backend = _NoFastPath(sim) if wrap else sim
        rngs = [np.random.default_rng(100 + i) for i in range(len(bodies))]
        results.append(
            rollout(
                "walker" if env_id == "Walker-v0" else "bridgewalker",
                bodies,
                policy,
                rngs,
                backend=backend,
                max_decisions=25,  # > the noise block (20): a second block is drawn
                record=True,
                record_points=True,
            )
        )
    fast, slow = results
    assert fast.reached_goal.any()
    for f in ("returns", "decisions", "reached_goal", "unstable", "sim_steps"):
        np.testing.assert_array_equal(getattr(fast, f), getattr(slow, f))
    np.testing.assert_array_equal(_bits(fast.returns), _bits(slow.returns))
    for (o1, a1), (o2, a2) in zip(fast.transitions, slow.transitions, strict=True):
        np.testing.assert_array_equal(_bits(o1), _bits(o2))
        np.testing.assert_array_equal(_bits(a1), _bits(a2))
    for p1, p2 in zip(fast.points, slow.points, strict=True):
        np.testing.assert_array_equal(_bits(p1), _bits(p2))


# Computed on main before the batched path (commit d949169), engine backend.
PINNED_EVALUATE = {
    "walker": [
        -1.4890968807966005,
        -1.4894847662359574,
        -1.4913377648923298,
        -1.4917554487871014,
        -1.495938849108459,
        -1.4964651916284202,
    ],
    "bridgewalker": [
        -1.4514714122359431,
        -1.453677322541626,
        -1.443847532472917,
        -1.446854428725022,
        -1.5269997390415708,
        -1.5280251988452773,
    ],
}


@pytest.mark.parametrize("task", ["walker", "bridgewalker"])
def test_evaluate_pinned(task):
    rng = np.random.default_rng(2026)
    bodies = [named_body("biped"), named_body("triped"), random_body(rng)]
    params = np.stack([init_params("global_fc", rng) for _ in bodies])
    res = evaluate(task, bodies, params, repeats=2, seed=5, max_decisions=30)
    # Pinned on an earlier machine; on another kind of CPU the last bits of vectorised math
    # differ (docs/design.md, "Determinism": measured here at 1e-15), so the pin holds to 1e-12;
    # bit-for-bit equality of the paths on one machine: test_rollout_fast_path_equals_python_path.
    np.testing.assert_allclose(res.returns.ravel(), PINNED_EVALUATE[task], rtol=1e-12, atol=0)
    assert res.env_steps == 900


def test_explore_pinned(tmp_path):
    from morphdistill.search.config import ExploreConfig
    from morphdistill.search.runner import run_search

    cfg = ExploreConfig(task="walker", generations=3, seed=3, repeats=1, max_decisions=10)
    run_search("explore", tmp_path / "run", cfg, progress=False, plots=False)
    last = json.loads((tmp_path / "run" / "metrics.jsonl").read_text().splitlines()[-1])
    assert (last["qd_score"], last["max_fitness"]) == (180.67489492771836, -0.46030902169929155)
    assert (last["filled"], last["env_steps"]) == (19, 2100)
