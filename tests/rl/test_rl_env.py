"""The bodies' vectorised env: rollout's episode semantics, all bodies in one physics batch."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from morphdistill import bodies as B
from morphdistill.controllers import global_fc_forward, init_params
from morphdistill.evaluation import evaluate
from morphdistill.rl.env import BodiesVecEnv, reset_rows
from morphdistill.sim import make_batch


def _run_episodes(env: BodiesVecEnv, params: np.ndarray, episodes: int):
    """Drive the env with Global FC `params` on its float64 observations; per body the returns,
    decisions and truncation flags of its first `episodes` episodes."""
    n = env.num_envs
    out = [[] for _ in range(n)]
    env.reset()
    while min(len(o) for o in out) < episodes:
        obs, _, dones, infos = env.step(global_fc_forward(params, env.raw_obs))
        assert obs.shape == (n, 201) and obs.dtype == np.float32
        np.testing.assert_array_equal(obs, env.raw_obs.astype(np.float32))
        for b in np.flatnonzero(dones):
            ep = infos[b]["episode"]
            out[b].append((ep["r"], ep["l"], infos[b]["TimeLimit.truncated"]))
            assert infos[b]["terminal_observation"].shape == (201,)
    return [o[:episodes] for o in out]


@pytest.mark.parametrize("backend", ["engine", pytest.param("evogym", marks=pytest.mark.evogym)])
def test_vec_env_returns_equal_evaluate(backend):
    # Same policy, same noise streams: episode e of body b in the env is repeat e of body b in
    # `evaluate` (itself a thin wrapper over `sim.rollout`), so the returns agree to the last bit.
    bodies = [B.named_body("biped"), B.named_body("worm")]
    rng = np.random.default_rng(3)
    params = np.stack([init_params("global_fc", rng) for _ in bodies])
    episodes, limit = 2, 6
    env = BodiesVecEnv("walker", bodies, seed=11, backend=backend, max_decisions=limit)
    try:
        got = _run_episodes(env, params, episodes)
    finally:
        env.close()
    ref = evaluate(
        "walker", bodies, params, repeats=episodes, seed=11, backend=backend, max_decisions=limit
    )
    returns = np.array([[r for r, _, _ in g] for g in got])
    np.testing.assert_array_equal(returns, ref.returns)
    assert [[d for _, d, _ in g] for g in got] == ref.decisions.tolist()
    # Neither body reaches the goal or fails in 6 decisions: every end is the decision limit.
    assert not ref.reached_goal.any() and not ref.unstable.any()
    assert all(t for g in got for _, _, t in g)


def test_vec_env_spaces_are_padded():
    env = BodiesVecEnv("walker", [B.named_body("worm"), B.named_body("block")], max_decisions=3)
    try:
        assert env.num_envs == 2
        assert env.observation_space.shape == (201,)
        assert env.action_space.shape == (25,)
        np.testing.assert_allclose(env.action_space.low, 0.6, rtol=1e-6)
        np.testing.assert_allclose(env.action_space.high, 1.6, rtol=1e-6)
        env.reset()
        # Only the actuator slots reach the simulator: changing an empty slot changes nothing.
        a = np.full((2, 25), 1.2)
        b = a.copy()
        b[0, :15] = 0.6  # worm: rows 0-2 are empty
        state = env.state_dict()
        r1 = env.step(a)[1]
        env.load_state_dict(state)
        r2 = env.step(b)[1]
        np.testing.assert_array_equal(r1, r2)
    finally:
        env.close()


def test_reset_rows_resets_only_those_robots():
    bodies = [B.named_body("biped"), B.named_body("worm")]
    rng = np.random.default_rng(0)
    acts = [rng.uniform(0.6, 1.6, (16, 18)), rng.uniform(0.6, 1.6, (16, 10))]

    def points(sim, b):
        return np.concatenate(sim.robot_points(b))

    sim = make_batch("engine", "Walker-v0", bodies)
    sim.reset()
    for t in range(6):
        sim.step([acts[0][t], acts[1][t]])
    reset_rows(sim, [0])
    fresh = make_batch("engine", "Walker-v0", bodies)  # body 0 from its start
    fresh.reset()
    cont = make_batch("engine", "Walker-v0", bodies)  # body 1 never reset
    cont.reset()
    for t in range(6):
        cont.step([None, acts[1][t]])
    for t in range(10):
        r = sim.step([acts[0][t], acts[1][t + 6]]).reward
        r0 = fresh.step([acts[0][t], None]).reward[0]
        r1 = cont.step([None, acts[1][t + 6]]).reward[1]
        assert r[0] == r0 and r[1] == r1
        np.testing.assert_array_equal(points(sim, 0), points(fresh, 0))
        np.testing.assert_array_equal(points(sim, 1), points(cont, 1))
