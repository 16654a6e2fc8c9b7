"""Torch policies give the same actions whatever torch's thread count at the call site."""

import numpy as np
import pytest

from morphdistill import bodies as B
from morphdistill.controllers import init_params
from morphdistill.evaluation.policies import make_policy


@pytest.mark.parametrize("kind", ["global_tx", "modular_fc"])
def test_actions_do_not_depend_on_callers_torch_threads(kind):
    torch = pytest.importorskip("torch")
    rng = np.random.default_rng(0)
    bodies = [B.named_body(n) for n in ("biped", "worm", "triped", "block")]
    params = np.stack([init_params(kind, rng) for _ in bodies])
    policy = make_policy(kind, params, bodies)
    obs = rng.normal(size=(len(bodies), 201))
    rows = np.arange(len(bodies))
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = policy(rows, obs)
        torch.set_num_threads(2)
        two = policy(rows, obs)
        assert torch.get_num_threads() == 2  # the caller's setting is restored
    finally:
        torch.set_num_threads(before)
    assert np.array_equal(one, two)
    # empty and passive cells get no action from the modular student; actuators do
    assert np.all(np.isfinite(one)) and np.any(one != 0)
