"""The SB3 TD3 agent with a Global FC actor, its conversion to a Global FC controller, and the
parts of its state a checkpoint needs (replay buffer, random number generators).

Why the actor *is* a Global FC controller: SB3's actor is Linear(201, 32) - ReLU - Linear(32, 25)
- tanh, and `predict` rescales tanh's (-1, 1) onto the action box [low, high] = [0.6, 1.6]:
    a = low + (tanh(z) + 1) / 2 * (high - low) = 0.6 + sigmoid(2 z),
since (tanh(z) + 1) / 2 = sigmoid(2 z). Global FC is sigmoid(W2 h + b2) + 0.6, so the actor with
its last layer's weights and bias doubled is exactly Global FC (up to float32 rounding of SB3's
float32 network and box bounds).
"""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import torch
from stable_baselines3 import TD3
from stable_baselines3.common.noise import NormalActionNoise
from torch import nn

from morphdistill.controllers.numpy_fc import HIDDEN, IN, OUT
from morphdistill.rl.config import TD3Config
from morphdistill.sim.observation import N_CELLS

ACTOR_HIDDEN = [HIDDEN]  # the paper's Global FC: one hidden layer of 32


def sb3_seed(seed: int) -> int:
    """SB3's seed (torch init, exploration noise, replay sampling) derived from the run seed."""
    return int(np.random.SeedSequence(int(seed), spawn_key=(2,)).generate_state(1)[0])


def build_model(env, cfg: TD3Config) -> TD3:
    """SB3 TD3 on `env` (a BodiesVecEnv) with the config's hyper-parameters, on `cfg.device`."""
    from morphdistill.validation import resolve_device

    noise = NormalActionNoise(
        mean=np.zeros(N_CELLS), sigma=np.full(N_CELLS, float(cfg.exploration_noise))
    )
    return TD3(
        "MlpPolicy",
        env,
        learning_rate=cfg.lr,
        buffer_size=cfg.buffer_size,
        learning_starts=cfg.learning_starts,
        batch_size=cfg.batch_size,
        tau=cfg.tau,
        gamma=cfg.gamma,
        train_freq=1,
        gradient_steps=cfg.gradient_steps,
        action_noise=noise,
        policy_delay=cfg.policy_frequency,
        target_policy_noise=cfg.policy_noise,
        target_noise_clip=cfg.noise_clip,
        policy_kwargs={
            "net_arch": {"pi": list(ACTOR_HIDDEN), "qf": list(cfg.critic_hidden)},
            "activation_fn": nn.ReLU,
        },
        seed=sb3_seed(cfg.seed),
        device=resolve_device(cfg.device),
        verbose=0,
    )


def _actor_layers(actor) -> tuple[nn.Linear, nn.Linear]:
    layers = [m for m in actor.mu if isinstance(m, nn.Linear)]
    if len(layers) != 2 or layers[0].in_features != IN or layers[1].out_features != OUT:
        raise ValueError(
            f"the actor must be Linear({IN}, {HIDDEN}) - ReLU - Linear({HIDDEN}, {OUT}); got "
            f"{actor.mu}"
        )
    return layers[0], layers[1]


def actor_to_global_fc(actor) -> np.ndarray:
    """SB3 TD3 actor -> (7289,) float64 Global FC parameters (last layer doubled, see module)."""
    l1, l2 = _actor_layers(actor)
    with torch.no_grad():
        parts = [
            l1.weight.double().reshape(-1),
            l1.bias.double(),
            (2.0 * l2.weight.double()).reshape(-1),
            2.0 * l2.bias.double(),
        ]
        return torch.cat(parts).cpu().numpy().astype(np.float64)


# ---------------------------------------------------------------------- replay buffer
_BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def buffer_arrays(buffer) -> dict[str, np.ndarray]:
    """The filled part of an SB3 ReplayBuffer as arrays (not the whole preallocated capacity)."""
    upto = buffer.buffer_size if buffer.full else buffer.pos
    out = {k: np.ascontiguousarray(getattr(buffer, k)[:upto]) for k in _BUFFER_FIELDS}
    out["pos"] = np.array(buffer.pos, np.int64)
    out["full"] = np.array(buffer.full, bool)
    return out


def load_buffer_arrays(buffer, arrays: dict[str, np.ndarray]) -> None:
    """Inverse of `buffer_arrays` into an (empty) buffer of the same capacity and shapes."""
    full = bool(arrays["full"])
    for k in _BUFFER_FIELDS:
        a = arrays[k]
        dest = getattr(buffer, k)
        if a.shape[1:] != dest.shape[1:] or a.shape[0] > dest.shape[0]:
            raise ValueError(f"replay buffer {k} of shape {a.shape} does not fit {dest.shape}")
        dest[: a.shape[0]] = a
    buffer.pos = int(arrays["pos"])
    buffer.full = full


# ---------------------------------------------------------------------- random state
def rng_state(model: TD3) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(JSON-able, arrays) of every generator SB3 draws from: numpy's and Python's global ones
    (exploration noise, replay sampling), torch's (target policy noise) and the action space's
    (random warm-up actions)."""
    # SB3 draws from numpy's legacy global generator, so that is the state to keep.
    kind, keys, pos, has_gauss, gauss = np.random.get_state()  # noqa: NPY002
    version, internal, py_gauss = random.getstate()
    meta = {
        "numpy": {"kind": kind, "pos": int(pos), "has_gauss": int(has_gauss), "gauss": gauss},
        "python": {"version": version, "gauss": py_gauss},
        "action_space": model.action_space.np_random.bit_generator.state,
    }
    arrays = {
        "rng_numpy_keys": np.asarray(keys, np.uint32),
        "rng_python_internal": np.asarray(internal, np.int64),
        "rng_torch": torch.get_rng_state().numpy().copy(),
    }
    return meta, arrays


def set_rng_state(model: TD3, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
    """Inverse of `rng_state`."""
    n = meta["numpy"]
    np.random.set_state(  # noqa: NPY002
        (n["kind"], arrays["rng_numpy_keys"], n["pos"], n["has_gauss"], n["gauss"])
    )
    p = meta["python"]
    internal = tuple(int(v) for v in arrays["rng_python_internal"])
    random.setstate((p["version"], internal, p["gauss"]))
    torch.set_rng_state(torch.from_numpy(np.asarray(arrays["rng_torch"], np.uint8).copy()))
    model.action_space.np_random.bit_generator.state = meta["action_space"]
