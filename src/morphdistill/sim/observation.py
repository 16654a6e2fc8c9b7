"""The paper's observations (docs/paper-facts.md, section 3): per-cell features and the three views.

Per cell, row-major over the 5x5 box: [one-hot material (5), volume, vx, vy]. Volume is the relative
area change of the voxel's 4 corners (0 at rest); velocity is the mean corner velocity. Empty cells
read [1, 0, 0, 0, 0, 0, 0, 0]. The time signal is sin(pi * (k mod 25) / 25) at decision k: the
authors' code, where the paper says "saw wave ... mod 25".
"""

from __future__ import annotations

import functools

import numpy as np

from morphdistill.bodies import ACTIVE_MATERIALS, EMPTY, SHAPE, as_body

N_CELLS = SHAPE[0] * SHAPE[1]
CELL_FEATURES = 8
GLOBAL_SIZE = N_CELLS * CELL_FEATURES + 1  # 201
TOKEN_SIZE = CELL_FEATURES + 1  # 9
LOCAL_SIZE = 9 * CELL_FEATURES + 1  # 73
REST_AREA = 0.01  # a 0.1 x 0.1 voxel in the x0.1 units evogym's BenchmarkBase reports
_EMPTY_CELL = np.array([1, 0, 0, 0, 0, 0, 0, 0], dtype=np.float64)


def corner_table(body: np.ndarray) -> np.ndarray:
    """Point-mass indices of every voxel's corners [TL, TR, BL, BR], shape (25, 4), -1 if empty.

    Follows evogym's ObjectCreator (full connectivity): voxels in reading order reuse the corner
    points of already-built neighbours above, left and diagonal (a diagonal only through a shared
    edge neighbour, so corner-only contacts get duplicated points); new points numbered in order.
    """
    return _corner_table(as_body(body).tobytes()).copy()


@functools.lru_cache(maxsize=4096)
def _corner_table(key: bytes) -> np.ndarray:
    grid = np.frombuffer(key, dtype=np.int8).reshape(SHAPE)
    h, w = SHAPE
    occ = grid != EMPTY
    # Full connectivity: an edge between every pair of side-adjacent voxels.
    nb_top = np.zeros(SHAPE, bool)
    nb_left = np.zeros(SHAPE, bool)
    nb_top[1:] = occ[1:] & occ[:-1]
    nb_left[:, 1:] = occ[:, 1:] & occ[:, :-1]
    nb_bot = np.zeros(SHAPE, bool)
    nb_right = np.zeros(SHAPE, bool)
    nb_bot[:-1] = nb_top[1:]
    nb_right[:, :-1] = nb_left[:, 1:]
    corners = np.full((h, w, 4), -1, dtype=np.int64)
    TL, TR, BL, BR = range(4)
    count = 0
    for y in range(h):
        for x in range(w):
            if not occ[y, x]:
                continue

            def get(cond: bool, yy: int, xx: int, k: int) -> int:
                return int(corners[yy, xx, k]) if cond else -1

            top, left, right, bot = nb_top[y, x], nb_left[y, x], nb_right[y, x], nb_bot[y, x]
            tl = (top and nb_left[y - 1, x]) or (left and nb_top[y, x - 1])
            tr = (top and nb_right[y - 1, x]) or (right and nb_top[y, x + 1])
            bl = (bot and nb_left[y + 1, x]) or (left and nb_bot[y, x - 1])
            br = (bot and nb_right[y + 1, x]) or (right and nb_bot[y, x + 1])
            # Same precedence as evogym: the last matching neighbour wins.
            cands = (
                (TL, ((top, y - 1, x, BL), (left, y, x - 1, TR), (tl, y - 1, x - 1, BR))),
                (TR, ((top, y - 1, x, BR), (right, y, x + 1, TL), (tr, y - 1, x + 1, BL))),
                (BL, ((bot, y + 1, x, TL), (left, y, x - 1, BR), (bl, y + 1, x - 1, TR))),
                (BR, ((bot, y + 1, x, TR), (right, y, x + 1, BL), (br, y + 1, x + 1, TL))),
            )
            for k, options in cands:
                idx = -1
                for cond, yy, xx, kk in options:
                    found = get(cond, yy, xx, kk)
                    # evogym tests `index != NULL`, so point 0 never counts as shared.
                    if found > 0:
                        idx = found
                if idx < 0:
                    idx = count
                    count += 1
                corners[y, x, k] = idx
    return corners.reshape(N_CELLS, 4)


def cell_features(body: np.ndarray, pos: np.ndarray, vel: np.ndarray) -> np.ndarray:
    """The (25, 8) noise-free cell features of one robot from its points (2, N) and velocities."""
    body = as_body(body)
    table = corner_table(body)
    feats = np.tile(_EMPTY_CELL, (N_CELLS, 1))
    occ = np.flatnonzero(body.ravel() != EMPTY)
    mats = body.ravel()[occ]
    feats[occ, 0] = 0.0
    feats[occ, mats] = 1.0
    c = table[occ]  # (n, 4) in TL, TR, BL, BR
    # Shoelace over TR, TL, BL, BR (counter-clockwise), as the authors' code.
    ring = c[:, [1, 0, 2, 3]]
    x, y = pos[0][ring], pos[1][ring]
    area = 0.5 * np.abs(np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1))
    feats[occ, 5] = area / REST_AREA - 1.0
    feats[occ, 6] = vel[0][c].mean(axis=1)
    feats[occ, 7] = vel[1][c].mean(axis=1)
    return feats


def time_signal(decision: int, period: int = 25) -> float:
    """sin(pi * (k mod P) / P): a rectified-sine hump, 0 at reset, period P decisions."""
    return float(np.sin(np.pi * (decision % period) / period))


def global_view(features: np.ndarray, t: float) -> np.ndarray:
    """(201,) = 25 cells x 8 features, row-major, then the time signal."""
    return np.concatenate([features.reshape(-1), [t]])


def global_to_tokens(obs: np.ndarray) -> np.ndarray:
    """Global views (..., 201) -> token views (..., 25, 9): each cell's 8 features plus time."""
    obs = np.asarray(obs, dtype=np.float64)
    cells = obs[..., :-1].reshape(*obs.shape[:-1], N_CELLS, CELL_FEATURES)
    t = np.broadcast_to(obs[..., -1:, None], (*obs.shape[:-1], N_CELLS, 1))
    return np.concatenate([cells, t], axis=-1)


def active_cells(body: np.ndarray) -> np.ndarray:
    """Row-major indices of the actuator voxels (the order evogym's actions use)."""
    return np.flatnonzero(np.isin(as_body(body).ravel(), ACTIVE_MATERIALS))


def global_to_local(obs: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """Global view (201,) -> local views (len(cells), 73): the 3x3 Moore neighbourhood of each cell
    (row offset -1..1 outer, column offset -1..1 inner), out-of-bounds cells as empty, then time."""
    grid = np.asarray(obs[:-1], dtype=np.float64).reshape(SHAPE[0], SHAPE[1], CELL_FEATURES)
    padded = np.tile(_EMPTY_CELL, (SHAPE[0] + 2, SHAPE[1] + 2, 1))
    padded[1:-1, 1:-1] = grid
    out = np.empty((len(cells), LOCAL_SIZE))
    for i, cell in enumerate(cells):
        r, c = divmod(int(cell), SHAPE[1])
        out[i, :-1] = padded[r : r + 3, c : c + 3].reshape(-1)
    out[:, -1] = obs[-1]
    return out
