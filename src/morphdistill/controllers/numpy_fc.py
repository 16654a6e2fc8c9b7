"""Batched numpy forward of Global FC: B parameter vectors applied to B observations at once.

Evolution evaluates many different controllers per step; one einsum over the batch is much
cheaper than B torch calls.
"""

from __future__ import annotations

import numpy as np

IN, HIDDEN, OUT = 201, 32, 25
# torch's parameters_to_vector order: W1 (32, 201), b1 (32,), W2 (25, 32), b2 (25,)
_SIZES = (HIDDEN * IN, HIDDEN, OUT * HIDDEN, OUT)
N_PARAMS = sum(_SIZES)


def unpack(params: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Split (B, 7289) parameters into W1 (B, 32, 201), b1 (B, 32), W2 (B, 25, 32), b2 (B, 25)."""
    params = np.asarray(params, dtype=np.float64)
    if params.ndim != 2 or params.shape[1] != N_PARAMS:
        raise ValueError(
            f"Global FC parameters must have shape (B, {N_PARAMS}); got {params.shape}"
        )
    b = params.shape[0]
    o = np.cumsum((0, *_SIZES))
    return (
        params[:, o[0] : o[1]].reshape(b, HIDDEN, IN),
        params[:, o[1] : o[2]],
        params[:, o[2] : o[3]].reshape(b, OUT, HIDDEN),
        params[:, o[3] : o[4]],
    )


def global_fc_forward(params: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """Actions (B, 25) in (0.6, 1.6) for observations (B, 201) under parameters (B, 7289)."""
    w1, b1, w2, b2 = unpack(params)
    obs = np.asarray(obs, dtype=np.float64)
    if obs.shape != (params.shape[0], IN):
        raise ValueError(f"observations must have shape ({params.shape[0]}, {IN}); got {obs.shape}")
    h = np.maximum(np.einsum("bhi,bi->bh", w1, obs) + b1, 0.0)
    z = np.einsum("boh,bh->bo", w2, h) + b2
    return 1.0 / (1.0 + np.exp(-z)) + 0.6
