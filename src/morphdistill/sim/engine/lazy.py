"""Undisturbed terrain: the robot-free run of a task's moving terrain, shared by every robot.

BridgeWalker's bridge is simulated per robot, but a robot reaches only the groups of the bridge
near it (a group: the bridge points joined by springs, between two fixed pillars), and a group no
robot has touched moves exactly as it does with no robot at all. So one run of the terrain alone
(the kernel with the robot left out, `record` = 1) gives, for every step, where each group is,
the AABB its voxels cover over the step, and which groups its contacts touched; a robot's kernel
simulates only the groups it has reached and takes a group from this table, at the start of the
step in which something live could reach it (docs/engine.md, "Undisturbed terrain"). The table
grows on demand, to the longest episode a batch asks for, and lives as long as the process.
"""

from __future__ import annotations

import numpy as np

STATE_WIDTH = 6  # per terrain point: x, y, vx, vy, true vx, true vy


def empty_tables(steps: int, n_points: int, n_groups: int):
    """(state (S, T, 6), env (S, G, 4), couple (S, G) int64) for S steps, T terrain points and G
    groups (column 0 the robot's, never set)."""
    s = max(1, steps)
    return (
        np.zeros((s, max(1, n_points), STATE_WIDTH)),
        np.zeros((s, n_groups, 4)),
        np.zeros((s, n_groups), dtype=np.int64),
    )


class TerrainTable:
    """The robot-free run of one task's terrain, step by step (see the module docstring).

    Args:
        recorder: a one-robot `EngineBatch` made with `_record=True` (its robot is left out).
    """

    def __init__(self, recorder) -> None:
        self.recorder = recorder
        self.length = 0  # steps recorded
        p = recorder.packed
        nr, n = int(p.n_robot_pts[0]), int(p.n_pts[0])
        self._pos0 = p.pos0[0, nr:n].copy()
        self._gid = p.gid[0, nr:n].copy()

    def holds(self, rows: dict) -> bool:
        """Whether a robot's packed rows (`layout.pack_rows`) hold this very terrain, point for
        point after its robot's points."""
        nr = int(rows["n_robot_pts"])
        return np.array_equal(rows["pos0"][nr:], self._pos0) and np.array_equal(
            rows["gid"][nr:], self._gid
        )

    def ensure(self, steps: int) -> None:
        """Record the run up to the start of step `steps` (included)."""
        if steps < self.length:
            return
        rec = self.recorder
        cap = rec.tab_state.shape[0]
        if steps + 1 > cap:
            grown = empty_tables(max(2 * cap, steps + 1, 64), self._pos0.shape[0], rec._ng1)
            for new, old in zip(grown, (rec.tab_state, rec.tab_env, rec.tab_couple), strict=True):
                new[:cap] = old
            rec.tab_state, rec.tab_env, rec.tab_couple = grown
        # one step more than asked: the state at the start of step `steps` is written by it
        rec.run(np.zeros(1, dtype=np.int64), steps + 1 - self.length)
        self.length = steps + 1

    def arrays(self):
        """(state, env, couple) as the kernels read them."""
        rec = self.recorder
        return rec.tab_state, rec.tab_env, rec.tab_couple
