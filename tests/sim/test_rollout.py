import numpy as np
import pytest

from morphdistill import bodies as B
from morphdistill.sim import StepResult, get_task, rollout
from morphdistill.sim.tasks import UnknownTaskError


def const(value):
    return lambda rows, obs: np.full((len(rows), 25), value)


def osc(period=4):
    def policy(rows, obs):
        # time signal is obs[:, -1] (noisy); use it to alternate extremes
        phase = (obs[:, -1] > 0.5).astype(float)
        return np.repeat((0.6 + phase)[:, None], 25, axis=1)

    return policy


def test_task_ids_and_aliases():
    assert get_task("walker").task_id == "walker-v1"
    assert get_task("Walker-v0").env_id == "Walker-v0"
    assert get_task("bridgewalker").goal_x == 6.0
    spec = get_task("walker")
    assert (spec.max_decisions, spec.action_repeat, spec.decision_penalty) == (100, 5, 0.05)
    with pytest.raises(UnknownTaskError, match="unknown task 'swim'"):
        get_task("swim")


class FakeBatch:
    """Unit-test double of a PhysicsBatch: every robot moves +0.01 per step; robot 1 hits the
    goal at its 7th step. Used beside the real-evogym tests below."""

    def __init__(self, n):
        self.n, self.t, self.sent = n, np.zeros(n, int), []

    def reset(self):
        self.t[:] = 0

    def robot_points(self, b):
        from morphdistill.sim.observation import corner_table

        n_pts = corner_table(B.named_body("worm")).max() + 1
        return np.zeros((2, n_pts)), np.zeros((2, n_pts))

    def step(self, actions):
        reward = np.full(self.n, np.nan)
        goal = np.zeros(self.n, bool)
        self.sent.append(actions)
        for b, a in enumerate(actions):
            if a is None:
                continue
            self.t[b] += 1
            reward[b] = 0.01
            if b == 1 and self.t[b] == 7:
                goal[b] = True
                reward[b] += 1.0
        return StepResult(reward, goal, np.zeros(self.n, bool))

    def close(self):
        pass


def test_rollout_shaping_with_fake_backend():
    bodies = [B.named_body("worm")] * 2
    fake = FakeBatch(2)
    res = rollout(
        "walker",
        bodies,
        const(1.0),
        [np.random.default_rng(i) for i in range(2)],
        backend=fake,
        max_decisions=4,
        record=True,
    )
    # robot 0: 4 decisions x 5 steps x 0.01 - 4 x 0.05
    assert res.returns[0] == pytest.approx(20 * 0.01 - 4 * 0.05)
    # robot 1: goal mid-way through decision 2 (its 7th step): stops, pays 2 penalties
    assert res.returns[1] == pytest.approx(7 * 0.01 + 1.0 - 2 * 0.05)
    assert res.decisions.tolist() == [4, 2] and res.sim_steps.tolist() == [20, 7]
    assert res.reached_goal.tolist() == [False, True]
    assert fake.sent[-1][1] is None  # finished robots drop out
    # only actuator slots are sent: worm has 10 actuators
    assert all(len(a) == 10 for a in fake.sent[0])
    obs, act = res.transitions[1]
    assert obs.shape == (2, 201) and act.shape == (2, 25)


@pytest.mark.evogym
def test_actuation_reaches_the_simulator():
    body = B.named_body("biped")
    rng = lambda: [np.random.default_rng(0)]  # noqa: E731
    r_low = rollout("walker", [body], const(0.6), rng(), max_decisions=30).returns[0]
    r_high = rollout("walker", [body], const(1.6), rng(), max_decisions=30).returns[0]
    r_osc = rollout("walker", [body], osc(), rng(), max_decisions=30).returns[0]
    assert abs(r_high - r_low) > 1e-3
    assert abs(r_osc - r_low) > 1e-3
    assert abs(r_osc - r_high) > 1e-3


@pytest.mark.evogym
def test_no_internal_action_offset_on_evogym_2():
    """evogym 2.x applies actions as given (clipped to [0.6, 1.6]); gym-era evogym added +1.
    With a +1 offset, 0.0 and 0.3 would act as 1.0 and 1.3; without, both clip to 0.6."""
    body = B.named_body("worm")
    rng = lambda: [np.random.default_rng(0)]  # noqa: E731
    r_00 = rollout("walker", [body], const(0.0), rng(), max_decisions=20).returns[0]
    r_03 = rollout("walker", [body], const(0.3), rng(), max_decisions=20).returns[0]
    r_10 = rollout("walker", [body], const(1.0), rng(), max_decisions=20).returns[0]
    assert r_00 == r_03
    assert abs(r_10 - r_00) > 1e-4


@pytest.mark.evogym
def test_reward_matches_evogym_env_step():
    """Our backend's reward equals evogym's own Walker-v0 env.step reward."""
    import evogym.envs  # noqa: F401  (registers Walker-v0 with gymnasium; not order-dependent)
    import gymnasium as gym
    from evogym import get_full_connectivity

    from morphdistill.sim.evogym_backend import EvogymBatch

    body = B.named_body("biped")
    env = gym.make("Walker-v0", body=body, connections=get_full_connectivity(body)).unwrapped
    env.reset()
    ours = EvogymBatch("Walker-v0", [body])
    ours.reset()
    rng = np.random.default_rng(5)
    for _ in range(40):
        a = rng.uniform(0.6, 1.6, 18)
        _, r_env, *_ = env.step(a)
        r_ours = ours.step([a]).reward[0]
        assert r_ours == r_env


@pytest.mark.evogym
def test_batched_rollout_equals_one_by_one():
    bodies = [B.named_body(n) for n in ("biped", "worm", "block")]
    batch = rollout(
        "walker", bodies, osc(), [np.random.default_rng(i) for i in range(3)], max_decisions=12
    )
    for i, body in enumerate(bodies):
        one = rollout("walker", [body], osc(), [np.random.default_rng(i)], max_decisions=12)
        assert one.returns[0] == batch.returns[i]


@pytest.mark.evogym
@pytest.mark.parametrize("env_id", ["Walker-v0", "BridgeWalker-v0"])
def test_named_bodies_make_reset_and_step_on_real_evogym(env_id):
    import gymnasium as gym
    from evogym import get_full_connectivity

    from morphdistill.sim import evogym_backend

    evogym_backend._import_evogym()  # registers the environments
    for name in B.NAMED_BODIES:
        body = B.named_body(name)
        env = gym.make(env_id, body=body, connections=get_full_connectivity(body))
        obs, _ = env.reset(seed=0)
        assert np.all(np.isfinite(obs))
        for _ in range(5):
            obs, reward, terminated, _truncated, _ = env.step(np.full(B.n_active(body), 1.2))
            assert np.isfinite(reward) and not terminated
        env.close()


@pytest.mark.evogym
def test_record_points_gives_one_frame_per_decision_plus_end():
    body = B.named_body("worm")
    res = rollout(
        "walker",
        [body],
        const(1.0),
        [np.random.default_rng(0)],
        max_decisions=3,
        record_points=True,
    )
    assert res.points[0].shape[0] == 4 and res.points[0].shape[1] == 2
    assert not np.array_equal(res.points[0][0], res.points[0][-1])
