"""SB3's TD3 actor is Global FC: tanh squash + rescale onto [0.6, 1.6] = sigmoid(2z) + 0.6."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
import torch

from morphdistill import bodies as B
from morphdistill.controllers import global_fc_forward, make_model
from morphdistill.rl.agent import actor_to_global_fc, build_model
from morphdistill.rl.config import TD3Config, load_config
from morphdistill.rl.env import BodiesVecEnv


def test_actor_equals_global_fc_forward():
    env = BodiesVecEnv("walker", [B.named_body("biped"), B.named_body("worm")], max_decisions=3)
    try:
        model = build_model(env, load_config(TD3Config, "smoke"))
        layers = [type(m).__name__ for m in model.actor.mu]
        assert layers == ["Linear", "ReLU", "Linear", "Tanh"]
        assert model.actor.mu[0].in_features == 201 and model.actor.mu[0].out_features == 32
        with torch.no_grad():  # spread the outputs over the whole range, not just near 1.1
            model.actor.mu[2].weight.mul_(6.0)
        rng = np.random.default_rng(0)
        obs = rng.normal(0.0, 1.0, (64, 201)).astype(np.float32)
        sb3, _ = model.predict(obs, deterministic=True)  # tanh, then rescaled onto the box
        params = actor_to_global_fc(model.actor)
        ours = global_fc_forward(np.tile(params, (64, 1)), obs.astype(np.float64))
        assert params.dtype == np.float64 and params.shape == (7289,)
        assert sb3.min() < 0.7 and sb3.max() > 1.5  # the test covers the squashed ends too
        # float32 network and box bounds in SB3, float64 here; a wrong mapping (sigmoid(z) for
        # sigmoid(2z), a missing offset) would be off by > 1e-2.
        np.testing.assert_allclose(ours, sb3, rtol=0, atol=1e-5)
        # The same vector is a standard Global FC torch module, too.
        with torch.no_grad():
            torch_out = make_model("global_fc", params)(torch.from_numpy(obs.astype(np.float64)))
        np.testing.assert_allclose(torch_out.numpy(), ours, rtol=0, atol=1e-12)
    finally:
        env.close()
