"""(c) Episodes end at the same step as in evogym, and evogym's reward on the last step.

Instability is rare (about 1 in 100-200 random episodes), so the episodes are drawn on four
soft-heavy bodies under random bang-bang control, where it is frequent: 12 (body, seed) pairs
known to become unstable within 300 steps plus 28 more, 40 episodes of up to 300 env steps.
The test asserts equality with evogym, whatever the outcome; it also requires that evogym itself
reports enough instabilities for the check to mean something.
The goal (+1, done) is never reached by such controllers (x > 9.9 m), so its logic is checked on
the engine alone, with the goal moved next to the start.
"""

from __future__ import annotations

import numpy as np
import pytest
from engine_parity_helpers import action, engine_episodes, run_evogym

from morphdistill.bodies import named_body, parse_body
from morphdistill.sim.engine import EngineBatch
from morphdistill.sim.engine.world import EnvSpec

UNSTABLE_BODIES = [
    "22332/3..3./44222/2.2.2/.34.4",
    "24222/3.223/3.232/222.4/.23.4",
    "44242/32232/.2.2./443../2.422",
    "43442/2.232/..333/...32/....2",
]
KNOWN_UNSTABLE = [
    (0, 7008),
    (1, 7006),
    (1, 7008),
    (1, 7022),
    (2, 7005),
    (2, 7014),
    (2, 7017),
    (3, 7000),
    (3, 7003),
    (3, 7006),
    (3, 7012),
    (3, 7016),
]
N_STEPS = 300


@pytest.mark.evogym
def test_termination_steps_match_evogym():
    pairs = list(KNOWN_UNSTABLE) + [(i % 4, 7100 + i) for i in range(28)]
    bodies = [parse_body(UNSTABLE_BODIES[i]) for i, _ in pairs]
    ctrl = [("rand", s) for _, s in pairs]
    ref = run_evogym(
        [
            ("Walker-v0", b, k, s, N_STEPS, 0.0, False)
            for b, (k, s) in zip(bodies, ctrl, strict=True)
        ]
    )
    eng = engine_episodes("Walker-v0", bodies, ctrl, N_STEPS)
    ends = []
    for i, (r, e) in enumerate(zip(ref, eng, strict=True)):
        assert e["done"] == r["done"], (
            f"episode {i}: evogym done at {r['done']}, engine {e['done']}"
        )
        assert len(e["rewards"]) == len(r["rewards"])
        if r["done"] >= 0:
            assert r["rewards"][-1] == e["rewards"][-1] == -3.0
        ends.append(r["done"])
    n_unstable = sum(d >= 0 for d in ends)
    steps = sorted(d for d in ends if d >= 0)
    print(f"\n{len(pairs)} episodes, {n_unstable} unstable in evogym, at steps {steps}")
    assert n_unstable >= 8


def test_goal_gives_bonus_and_done():
    batch = EngineBatch("Walker-v0", [named_body("biped")])
    start = batch.com[0]
    batch.spec = EnvSpec("Walker-v0", "Walker-v0.json", (1, 1), start + 1e-4)
    for t in range(200):
        before = batch.com[0]
        res = batch.step([action("osc", 1, int(batch.n_actuators[0]), t)])
        after = batch.com[0]
        assert res.goal[0] == (after > start + 1e-4)
        expected = (after - before) + (1.0 if res.goal[0] else 0.0)
        assert res.reward[0] == expected
        if res.goal[0]:
            break
    assert res.goal[0], "the biped should pass a goal 0.1 mm ahead within 200 steps"


def test_unstable_reward_and_stale_points():
    # force the unstable branch on the engine alone: reward is exactly -3, points stay stale
    batch = EngineBatch("Walker-v0", [parse_body(UNSTABLE_BODIES[3])])
    for t in range(N_STEPS):
        pos_before, _ = batch.robot_points(0)
        res = batch.step([action("rand", 7000, int(batch.n_actuators[0]), t)])
        if res.unstable[0]:
            assert res.reward[0] == -3.0
            np.testing.assert_array_equal(batch.robot_points(0)[0], pos_before)
            return
    pytest.fail("expected this (body, controller) to become unstable within 300 steps")
