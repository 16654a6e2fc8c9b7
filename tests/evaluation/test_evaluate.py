import numpy as np
import pytest

from morphdistill import bodies as B
from morphdistill.controllers import init_params
from morphdistill.evaluation import evaluate, joint_fitness, make_executor

pytestmark = pytest.mark.evogym

TINY = dict(repeats=2, max_decisions=6)


def _batch(n=4, seed=0):
    rng = np.random.default_rng(seed)
    bodies = [B.named_body("biped"), B.named_body("worm")] + [
        B.random_body(rng) for _ in range(n - 2)
    ]
    params = np.stack([init_params("global_fc", rng) for _ in bodies])
    return bodies, params


def test_result_shapes_and_fitness():
    bodies, params = _batch()
    res = evaluate("walker", bodies, params, seed=1, **TINY)
    assert res.returns.shape == (4, 2) and np.all(np.isfinite(res.returns))
    np.testing.assert_allclose(res.fitness, res.returns.mean(axis=1))
    assert res.decisions.max() <= 6 and res.errors == [None] * 4
    assert (
        res.env_steps == int(res.decisions.sum() * 5)
        or res.reached_goal.any()
        or res.unstable.any()
    )


def test_same_seed_same_result_different_seed_differs():
    bodies, params = _batch()
    a = evaluate("walker", bodies, params, seed=3, **TINY)
    b = evaluate("walker", bodies, params, seed=3, **TINY)
    c = evaluate("walker", bodies, params, seed=4, **TINY)
    np.testing.assert_array_equal(a.returns, b.returns)
    assert not np.array_equal(a.returns, c.returns)
    # repeats differ from one another (fresh noise per repeat)
    assert not np.array_equal(a.returns[:, 0], a.returns[:, 1])


def test_chunking_does_not_change_results():
    bodies, params = _batch()
    a = evaluate("walker", bodies, params, seed=5, **TINY)
    b = evaluate("walker", bodies, params, seed=5, chunk_size=1, **TINY)
    np.testing.assert_array_equal(a.returns, b.returns)


def test_a_subset_with_its_body_ids_gets_the_whole_sets_episodes():
    bodies, params = _batch(5)
    whole = evaluate("walker", bodies, params, seed=7, **TINY)
    ids = [3, 1]
    part = evaluate("walker", [bodies[i] for i in ids], params[ids], seed=7, body_ids=ids, **TINY)
    np.testing.assert_array_equal(part.returns, whole.returns[ids])
    # without them, a subset's bodies take the streams of their place in it
    plain = evaluate("walker", [bodies[i] for i in ids], params[ids], seed=7, **TINY)
    assert not np.array_equal(plain.returns, whole.returns[ids])
    with pytest.raises(ValueError, match="body_ids"):
        evaluate("walker", bodies, params, body_ids=[0], **TINY)


def test_no_bodies_is_an_empty_result():
    res = evaluate("walker", [], np.zeros((0, params_size())), record=True, **TINY)
    assert res.returns.shape == (0, 2) and res.errors == [] and res.transitions == []


def params_size() -> int:
    from morphdistill.controllers import n_params

    return n_params("global_fc")


def test_identical_on_serial_process_and_dask():
    bodies, params = _batch()
    ref = evaluate("walker", bodies, params, seed=11, **TINY)
    for name in ("process", "dask"):
        with make_executor(name, workers=2) as ex:
            res = evaluate("walker", bodies, params, seed=11, executor=ex, **TINY)
        np.testing.assert_array_equal(res.returns, ref.returns, err_msg=name)


def test_record_returns_transitions():
    bodies, params = _batch(2)
    res = evaluate("walker", bodies, params, seed=0, repeats=1, max_decisions=4, record=True)
    obs, act = res.transitions[0][0]
    assert obs.shape == (4, 201) and act.shape == (4, 25)
    # the one-hot of a noisy observation still shows the body
    onehot = obs[0, :200].reshape(25, 8)[:, :5].argmax(axis=1)
    np.testing.assert_array_equal(onehot, bodies[0].ravel())


@pytest.mark.parametrize("kind", ["modular_fc", "global_tx"])
def test_other_controller_kinds(kind):
    rng = np.random.default_rng(0)
    bodies = [B.named_body("worm"), B.named_body("triped")]
    params = np.stack([init_params(kind, rng)] * 2)
    res = evaluate("walker", bodies, params, kind=kind, repeats=1, max_decisions=3, seed=0)
    assert np.all(np.isfinite(res.returns))


def test_bridgewalker_runs():
    bodies, params = _batch(2)
    res = evaluate("bridgewalker", bodies, params, seed=0, repeats=1, max_decisions=3)
    assert np.all(np.isfinite(res.returns))


def test_bad_input():
    bodies, params = _batch(2)
    with pytest.raises(ValueError, match=r"params must have shape \(2, P\)"):
        evaluate("walker", bodies, params[:1])
    with pytest.raises(B.InvalidBodyError, match="not connected"):
        evaluate("walker", [B.parse_body("33333/...../...../...../33333")], params[:1])
    with pytest.raises(ValueError, match=r"global_fc parameters must have shape \(B, 7289\)"):
        evaluate("walker", bodies, params[:, :10], max_decisions=1)


def test_joint_fitness():
    f = np.array([[1.0, 2.0, 3.0], [0.0, 5.0, 1.0]])
    np.testing.assert_array_equal(joint_fitness(f, "min"), [1.0, 0.0])
    np.testing.assert_array_equal(joint_fitness(f, "max"), [3.0, 5.0])
    np.testing.assert_allclose(joint_fitness(f, "mean"), [2.0, 2.0])
    with pytest.raises(ValueError, match="min, mean, max"):
        joint_fitness(f, "median")
