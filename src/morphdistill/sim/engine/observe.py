"""The paper's noisy global view for many robots in one numba call, read from the engine's state.

Bit-for-bit `global_view(cell_features(body, *robot_points(b)), t) + noise` of
`morphdistill.sim.observation` (the per-robot numpy reference): the same x0.1 rounding of
`robot_points`, the same shoelace over TR, TL, BL, BR summed left to right (numpy's order for a
4-element row), the same mean (sum left to right, then / 4). `tests/sim/engine/test_engine_fast.py`
checks the equality on many states.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from morphdistill.sim.observation import (
    CELL_FEATURES,
    GLOBAL_SIZE,
    N_CELLS,
    REST_AREA,
    corner_table,
)

VOXEL_SIZE = 0.1


def cell_tables(bodies) -> tuple[np.ndarray, np.ndarray]:
    """Per robot: corner table (B, 25, 4) [TL, TR, BL, BR] (-1 empty) and materials (B, 25)."""
    corners = np.stack([corner_table(b) for b in bodies]).astype(np.int64)
    mats = np.stack([np.asarray(b, dtype=np.int64).ravel() for b in bodies])
    return corners, mats


@njit(cache=True, inline="always")
def _coord(a, b, i, k):
    return a[b, i, k] / VOXEL_SIZE * VOXEL_SIZE


@njit(cache=True)
def global_views(rows, snap_pos, snap_vel, corners, mats, t, noise, out):
    """out[j] = global view of robot rows[j] at time signal t, plus noise[j] (both (n, 201))."""
    for j in range(rows.shape[0]):
        b = rows[j]
        for c in range(N_CELLS):
            o = c * CELL_FEATURES
            m = mats[b, c]
            if m == 0:
                out[j, o] = 1.0 + noise[j, o]
                for f in range(1, CELL_FEATURES):
                    out[j, o + f] = 0.0 + noise[j, o + f]
                continue
            for f in range(5):
                v = 1.0 if f == m else 0.0
                out[j, o + f] = v + noise[j, o + f]
            tl = corners[b, c, 0]
            tr = corners[b, c, 1]
            bl = corners[b, c, 2]
            br = corners[b, c, 3]
            # ring TR, TL, BL, BR: term i = x_i * y_{i+1} - x_{i+1} * y_i
            x0 = _coord(snap_pos, b, tr, 0)
            y0 = _coord(snap_pos, b, tr, 1)
            x1 = _coord(snap_pos, b, tl, 0)
            y1 = _coord(snap_pos, b, tl, 1)
            x2 = _coord(snap_pos, b, bl, 0)
            y2 = _coord(snap_pos, b, bl, 1)
            x3 = _coord(snap_pos, b, br, 0)
            y3 = _coord(snap_pos, b, br, 1)
            s = (((x0 * y1 - x1 * y0) + (x1 * y2 - x2 * y1)) + (x2 * y3 - x3 * y2)) + (
                x3 * y0 - x0 * y3
            )
            area = 0.5 * abs(s)
            out[j, o + 5] = (area / REST_AREA - 1.0) + noise[j, o + 5]
            vx = (
                (_coord(snap_vel, b, tl, 0) + _coord(snap_vel, b, tr, 0))
                + _coord(snap_vel, b, bl, 0)
            ) + _coord(snap_vel, b, br, 0)
            vy = (
                (_coord(snap_vel, b, tl, 1) + _coord(snap_vel, b, tr, 1))
                + _coord(snap_vel, b, bl, 1)
            ) + _coord(snap_vel, b, br, 1)
            out[j, o + 6] = vx / 4.0 + noise[j, o + 6]
            out[j, o + 7] = vy / 4.0 + noise[j, o + 7]
        out[j, GLOBAL_SIZE - 1] = t + noise[j, GLOBAL_SIZE - 1]
