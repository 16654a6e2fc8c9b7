"""Flat-parameter views of the controller models, and seeded initialization."""

from __future__ import annotations

import functools

import numpy as np

from morphdistill.errors import MorphdistillError


class UnknownControllerError(MorphdistillError, ValueError):
    """A controller kind that does not exist."""


def _model_cls(kind: str):
    from morphdistill.controllers.models import MODELS, GlobalMLP, parse_wide

    wide = parse_wide(str(kind))
    if wide is not None:
        return functools.partial(GlobalMLP, *wide)
    try:
        return MODELS[kind]
    except KeyError:
        raise UnknownControllerError(
            f"unknown controller kind {kind!r}; known: {', '.join(MODELS)} and "
            "global_fc_w{WIDTH}_d{DEPTH}"
        ) from None


def make_model(kind: str, params: np.ndarray | None = None):
    """A float64 torch module of `kind`; with `params`, its weights set from the flat vector."""
    import torch

    model = _model_cls(kind)().to(torch.float64)
    model.eval()
    if params is not None:
        set_flat(model, params)
    return model


@functools.cache
def n_params(kind: str) -> int:
    """Number of trainable parameters of a controller kind."""
    return sum(p.numel() for p in make_model(kind).parameters())


def get_flat(model) -> np.ndarray:
    """The model's parameters as one float64 vector (torch's `parameters_to_vector` order)."""
    from torch.nn.utils import parameters_to_vector

    return parameters_to_vector(model.parameters()).detach().cpu().numpy().astype(np.float64)


def set_flat(model, params: np.ndarray) -> None:
    """Write a flat vector into the model's parameters; raises on a length mismatch."""
    import torch
    from torch.nn.utils import vector_to_parameters

    params = np.asarray(params, dtype=np.float64)
    expected = sum(p.numel() for p in model.parameters())
    if params.shape != (expected,):
        raise ValueError(f"controller parameters must have shape ({expected},); got {params.shape}")
    with torch.no_grad():
        vector_to_parameters(torch.from_numpy(params.copy()), model.parameters())


def init_params(kind: str, rng: np.random.Generator) -> np.ndarray:
    """PyTorch's default initialization of `kind`, drawn from a torch generator seeded by `rng`."""
    import torch

    seed = int(rng.integers(0, 2**63 - 1))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = make_model(kind)
    return get_flat(model)


def unique_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(table, inverse): the bitwise-distinct rows of a 2-D array in first-seen order, and the
    table row of each row (rows[i] is table[inverse[i]] bit for bit).

    `np.unique(axis=0)` builds a structured dtype with one field per column: ~15 ms for 16
    controllers of 7k parameters, once per generation. Rows are keyed by their first columns
    and confirmed on all their bits.
    """
    rows = np.ascontiguousarray(rows)
    if rows.ndim != 2:
        raise ValueError(f"unique_rows takes a 2-D array; got shape {rows.shape}")
    bits = rows.view(np.uint8).reshape(rows.shape[0], -1)
    head = min(bits.shape[1], 128)
    buckets: dict[bytes, list[int]] = {}
    first: list[int] = []
    inverse = np.empty(rows.shape[0], np.int64)
    for i in range(rows.shape[0]):
        bucket = buckets.setdefault(bits[i, :head].tobytes(), [])
        for j in bucket:
            if np.array_equal(bits[first[j]], bits[i]):
                inverse[i] = j
                break
        else:
            bucket.append(len(first))
            inverse[i] = len(first)
            first.append(i)
    return rows[first], inverse
