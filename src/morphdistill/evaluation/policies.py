"""Batch policies for the rollout: controller kind + one flat parameter vector per item."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from morphdistill.controllers import global_fc_forward, make_model, n_params, unique_rows
from morphdistill.sim.observation import N_CELLS, active_cells, global_to_local, global_to_tokens


class GlobalFCPolicy:
    """Global FC for B items at once through the batched numpy forward."""

    def __init__(self, params: np.ndarray, which: np.ndarray | None = None) -> None:
        self.params = np.asarray(params, dtype=np.float64)
        self.which = which
        # one parameter row per item, gathered once: while every item is alive the forward
        # reads it as it is, instead of a fresh (B, 7289) gather per decision (~0.4 ms for a
        # generation's 80 items); same values in the same layout, so the same einsum bits
        self._items = self.params if which is None else self.params[np.asarray(which)]
        self._all = np.arange(self._items.shape[0])

    def __call__(self, rows: np.ndarray, obs: np.ndarray) -> np.ndarray:
        if np.array_equal(rows, self._all):
            return global_fc_forward(self._items, obs)
        return global_fc_forward(self._items[rows], obs)


class TorchPolicy:
    """Global Tx or Modular FC, one torch module per distinct parameter vector.

    Token and local views are derived from the noisy global view, exactly as the authors turn a
    global dataset into transformer and modular datasets (docs/paper-facts.md, sections 3.7-3.8).
    """

    def __init__(
        self,
        kind: str,
        params: np.ndarray,
        bodies: Sequence[np.ndarray],
        which: np.ndarray | None = None,
    ) -> None:
        self.kind = kind
        params = np.asarray(params, dtype=np.float64)
        # Items often share a controller (repeats, or one distilled controller on many bodies).
        if which is None:
            uniq, self._which = unique_rows(params)
        else:
            uniq, self._which = params, np.asarray(which, np.int64)
        self._models = [make_model(kind, p) for p in uniq]
        self._active = [active_cells(b) for b in bodies]
        from morphdistill.controllers.models import is_global

        self._global = is_global(kind)

    def __call__(self, rows: np.ndarray, obs: np.ndarray) -> np.ndarray:
        import torch

        # One tiny forward per robot: intra-op threads only add hand-off cost (measured ~60x
        # slower with 2 threads on a loaded 2-core machine); these sizes never split a matmul.
        before = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return self._forward(torch, rows, obs)
        finally:
            torch.set_num_threads(before)

    def _forward(self, torch, rows: np.ndarray, obs: np.ndarray) -> np.ndarray:
        out = np.zeros((len(rows), N_CELLS))
        if self._global:  # wider / deeper Global FC students: one forward per distinct model
            which = self._which[rows]
            with torch.no_grad():
                for m in np.unique(which):
                    sel = np.flatnonzero(which == m)
                    x = torch.from_numpy(np.ascontiguousarray(obs[sel], dtype=np.float64))
                    out[sel] = self._models[m](x).numpy()
            return out
        with torch.no_grad():
            for j, b in enumerate(rows):
                model = self._models[self._which[b]]
                if self.kind == "global_tx":
                    tokens = torch.from_numpy(global_to_tokens(obs[j])[None])
                    out[j] = model(tokens)[0].numpy()
                else:
                    cells = self._active[b]
                    local = torch.from_numpy(global_to_local(obs[j], cells))
                    out[j, cells] = model(local)[:, 0].numpy()
        return out


def make_policy(
    kind: str,
    params: np.ndarray,
    bodies: Sequence[np.ndarray],
    which: np.ndarray | None = None,
):
    """The batch policy for `kind`: one parameter row per item, or with `which` (B,) a table of
    parameter rows and the row of each item (items sharing a controller share one row)."""
    params = np.asarray(params, dtype=np.float64)
    expected = n_params(kind)
    if params.ndim != 2 or params.shape[1] != expected:
        raise ValueError(f"{kind} parameters must have shape (B, {expected}); got {params.shape}")
    if which is not None:
        which = np.asarray(which, np.int64)
        if which.shape != (len(bodies),) or (
            len(which) and not 0 <= which.min() <= which.max() < len(params)
        ):
            raise ValueError(
                f"which must be {len(bodies)} row indices into {len(params)} parameter rows"
            )
    if kind == "global_fc":
        return GlobalFCPolicy(params, which)
    return TorchPolicy(kind, params, bodies, which)
