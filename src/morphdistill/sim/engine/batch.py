"""EngineBatch: the `PhysicsBatch` backend on top of the numba kernels."""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from morphdistill.bodies import validate
from morphdistill.sim.engine import bookkeeping, kernels, lazy, simd
from morphdistill.sim.engine.layout import Packed, pack_from_rows, pack_rows
from morphdistill.sim.engine.observe import cell_tables, global_views
from morphdistill.sim.engine.world import EnvSpec, build_world, env_spec
from morphdistill.sim.observation import GLOBAL_SIZE, active_cells
from morphdistill.sim.physics import StepResult

VOXEL_SIZE = 0.1
UNSTABLE_PENALTY = 3.0
GOAL_BONUS = 1.0


class EngineBatch:
    """B robots, each in its own copy of an evogym world, stepped by the batched engine.

    Same semantics as evogym's Walker-v0 / BridgeWalker-v0 `step`: actions clipped to [0.6, 1.6]
    (|a| < 1e-8 set to 0), 30 physics updates per step, reward = delta x of the centre of mass
    (x0.1 units), -3 on instability (observations then stale, as evogym's), +1 past the goal.

    Args:
        env_id: "Walker-v0" or "BridgeWalker-v0".
        bodies: (5, 5) int bodies, row 0 on top, each with at least one actuator.
        lazy_terrain: take the terrain groups a robot has not reached from the robot-free run
            of the terrain (`lazy`; the same results bit for bit, faster); False simulates the
            whole terrain for every robot, as a check.
    """

    def __init__(
        self,
        env_id: str,
        bodies: Sequence[np.ndarray],
        *,
        lazy_terrain: bool = True,
        _meshes=None,
        _record=False,
    ) -> None:
        self.bodies = [validate(b) for b in bodies]
        if not self.bodies:
            raise ValueError("bodies must hold at least one body; got an empty sequence")
        if _meshes is None:
            self.spec = env_spec(env_id)
            rows = [_robot_rows(env_id, b.tobytes()) for b in self.bodies]
        else:  # test hook: a world of the caller's (e.g. the robot alone, free fall)
            self.spec = EnvSpec(env_id, "", (0, 0), np.inf)
            rows = [pack_rows(m) for m in _meshes]
        self.env_id = env_id
        self.n = len(self.bodies)
        self.packed: Packed = pack_from_rows(rows)
        p = self.packed
        self.n_actuators = p.n_act.copy()
        self._nr_max = int(p.n_robot_pts.max())
        self.goal = p.e_l0.copy()
        self._actions = np.zeros((self.n, max(1, int(p.n_act.max()))))
        # decide(): row-major cell of each actuator slot (evogym's action order), padded with 0
        self._act_cells = np.zeros(self._actions.shape, dtype=np.int64)
        for b, body in enumerate(self.bodies):
            cells = active_cells(body)
            self._act_cells[b, : cells.size] = cells
        self._corners, self._mats = cell_tables(self.bodies)
        self._order_key: tuple | None = None  # _schedule's last (threads, robots) and order
        self._order = np.zeros(0, dtype=np.int64)
        # time-stamp counter ticks each robot took in the last kernel call (0 for robots not in
        # it, and everywhere on CPUs without a readable counter): a timing diagnostic
        self.ticks = np.zeros(self.n, dtype=np.int64)
        self._verlet_arrays()
        self._self_pair_arrays()
        # undisturbed terrain (docs/engine.md): the groups each robot simulates (column 0 the
        # robot, then the terrain's groups); the others come from the robot-free run's table
        self._ng1 = max(1, int(p.gid.max()) + 1)
        self.live = np.ones((self.n, self._ng1), dtype=np.int64)
        self.reruns = np.zeros(self.n, dtype=np.int64)  # steps run again to let a group join
        self._record = bool(_record)
        self._table: lazy.TerrainTable | None = None
        if self._record:  # this batch is a table's robot-free run
            self.tab_state, self.tab_env, self.tab_couple = lazy.empty_tables(
                0, int(p.n_pts[0] - p.n_robot_pts[0]), self._ng1
            )
        elif lazy_terrain and _meshes is None and self._ng1 > 1:
            self._table = _terrain_table(env_id, rows)
        self._no_tables = lazy.empty_tables(1, 1, self._ng1)  # what the kernel gets without one
        self.reset()

    # ------------------------------------------------------------------ PhysicsBatch
    def reset(self) -> None:
        """Put every robot back to its initial state (evogym's revert(0))."""
        p = self.packed
        self.pos = p.pos0.copy()
        self.vel = np.zeros_like(self.pos)
        self.pos_last = p.pos0.copy()
        self.vel_true = np.zeros_like(self.pos)
        self.snap_pos = p.pos0[:, : self._nr_max].copy()
        self.snap_vel = np.zeros_like(self.snap_pos)
        self.com = np.array([_bench_com(p.pos0[b, : p.n_robot_pts[b]]) for b in range(self.n)])
        self.time = np.zeros(self.n, dtype=np.int64)
        self.vl_meta[:, 0] = 0  # the terrain's candidate lists are rebuilt on the next update
        self.sl_valid[:] = 0  # and so are the robots' self-pair lists
        self.reruns[:] = 0
        if self._record:  # the terrain alone
            self.live[:, 0] = 0
            self.live[:, 1:] = 1
        elif self._table is not None:  # the robot alone until it reaches a terrain group
            self.live[:, 0] = 1
            self.live[:, 1:] = 0
        self.boxes = np.zeros((self.n, p.vox.shape[1], 4))
        # the kernels' corner table (simd.voxel_aabb)
        self.corners = np.zeros((self.n, p.vox.shape[1], simd.TABLE_WIDTH))
        self.colb = np.zeros((self.n, 5, max(2, p.col_start.shape[1])))
        kernels.init_static(
            self.pos,
            p.vox,
            p.ts,
            p.n_ts,
            p.col_start,
            p.col_len,
            p.col_vox,
            p.n_cols,
            self.boxes,
            self.corners,
            self.colb,
        )

    def step(self, actions: Sequence[np.ndarray | None]) -> StepResult:
        """One env step (30 updates) for every robot whose action is not None."""
        if len(actions) != self.n:
            raise ValueError(
                f"actions must have one entry per robot ({self.n}); got {len(actions)}"
            )
        active = [b for b, a in enumerate(actions) if a is not None]
        idx = np.array(active, dtype=np.int64)
        self.set_actions(idx, actions if len(active) == self.n else [actions[b] for b in active])
        com, unstable, steps = self._kernel(idx, 1, np.inf)
        reward = np.full(self.n, np.nan)
        goal = np.zeros(self.n, dtype=bool)
        unst = np.zeros(self.n, dtype=bool)
        bookkeeping.finish_step(
            idx,
            steps,
            com,
            self.com,
            self.time,
            unstable,
            self.spec.goal_x,
            UNSTABLE_PENALTY,
            GOAL_BONUS,
            reward,
            goal,
            unst,
        )
        return StepResult(reward=reward, goal=goal, unstable=unst)

    def robot_points(self, b: int) -> tuple[np.ndarray, np.ndarray]:
        """Robot b's positions and velocities, (2, N) float64, x0.1 units, evogym's point order."""
        nr = int(self.packed.n_robot_pts[b])
        pos = np.asfortranarray(self.snap_pos[b, :nr].T) / VOXEL_SIZE * VOXEL_SIZE
        vel = np.asfortranarray(self.snap_vel[b, :nr].T) / VOXEL_SIZE * VOXEL_SIZE
        return pos, vel

    def close(self) -> None:
        """Nothing to free."""

    # ------------------------------------------------------------------ engine extras
    def set_action(self, b: int, action: np.ndarray) -> None:
        """evogym's set_action for robot b: goal = mean action of the edge's actuators x L0."""
        self.set_actions([b], [action])

    def set_actions(self, robots: Sequence[int], actions: Sequence[np.ndarray]) -> None:
        """set_action for several robots at once (clip to [0.6, 1.6], |a| < 1e-8 -> 0)."""
        p = self.packed
        idx = np.asarray(robots, dtype=np.int64)
        flat = _flat_actions(actions, p.n_act[idx]) if len(actions) == idx.size else None
        if flat is not None:
            bookkeeping.fill_and_set_goals(
                idx, flat, self._actions, p.n_act, p.ag_edge, p.ag_a0, p.ag_a1, p.ag_fac, p.n_ag,
                self.goal,
            )  # fmt: skip
            return
        # the per-robot path: any shape reshape(-1) takes, and the error for a wrong one
        for b, a in zip(robots, actions, strict=True):
            a = np.asarray(a, dtype=np.float64).reshape(-1)
            if a.shape[0] != p.n_act[b]:
                raise ValueError(
                    f"action for robot {b} must have {p.n_act[b]} values (its actuators); "
                    f"got {a.shape[0]}"
                )
            self._actions[b, : a.shape[0]] = a
        bookkeeping.set_goals(
            idx, self._actions, p.n_act, p.ag_edge, p.ag_a0, p.ag_a1, p.ag_fac, p.n_ag, self.goal
        )

    def run(self, active: np.ndarray, n_steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance `active` robots by `n_steps` env steps holding their current actions.

        Returns (com, unstable, steps): com (B, n_steps) centre-of-mass x after each step
        (x0.1 units, stale after instability), unstable (B,), steps (B,) completed steps.
        """
        return self._advance(self._rows(active), n_steps)

    def _verlet_arrays(self) -> None:
        """Storage of the terrain self-contact candidate lists (kernels.VL_MARGIN): the corner
        points of moving terrain voxels, their positions at the last build, the lists."""
        p = self.packed
        pts = []
        for b in range(self.n):
            q = np.flatnonzero(p.t_moving[b, : p.n_ts[b]])
            pts.append(np.unique(p.vox[b, p.ts[b, q], :4]) if q.size else np.zeros(0, np.int64))
        width = max(1, max(x.size for x in pts))
        self.vl_pts = np.zeros((self.n, width), dtype=np.int64)
        # [valid, number of points, number of listed pairs]
        self.vl_meta = np.zeros((self.n, 3), dtype=np.int64)
        for b, x in enumerate(pts):
            self.vl_pts[b, : x.size] = x
            self.vl_meta[b, 1] = x.size
        self.vl_ref = np.zeros((self.n, width, 2))
        nts = max(1, int(p.n_ts.max()))
        cap = 24 * nts if p.any_moving.any() else 1
        self.vl_pv = np.zeros((self.n, cap, 2), dtype=np.int64)  # listed pairs (voxel, voxel)
        self.vl_pm = np.zeros((self.n, cap), dtype=np.int64)  # their corner masks

    def _self_pair_arrays(self) -> None:
        """The robots' self-contact pair tables and their Verlet lists (kernels.SELF_MARGIN)."""
        p = self.packed
        n_rs = p.n_rs.astype(np.int64)
        width = max(1, int((n_rs * (n_rs - 1) // 2).max()))
        self.sp_v = np.zeros((self.n, width, 2), dtype=np.int64)
        self.sp_mask = np.zeros((self.n, width), dtype=np.int64)
        self.n_sp = np.zeros(self.n, dtype=np.int64)
        kernels.init_self_pairs(
            p.vox, p.v_gx, p.v_gy, p.rs, p.n_rs, self.sp_v, self.sp_mask, self.n_sp
        )
        self.sl_pv = np.zeros((self.n, width, 2), dtype=np.int64)
        self.sl_pm = np.zeros((self.n, width), dtype=np.int64)
        self.sl_n = np.zeros(self.n, dtype=np.int64)
        self.sl_ref = np.zeros((self.n, self._nr_max, 2))
        self.sl_valid = np.zeros(self.n, dtype=np.int64)

    # ------------------------------------------------------------------ rollout fast path
    def observe(self, rows: np.ndarray, t: float, noise: np.ndarray) -> np.ndarray:
        """Noisy global views (n, 201) of robots `rows` at time signal t, noise (n, 201) added.

        Bit-for-bit `global_view(cell_features(body, *robot_points(b)), t) + noise[j]`.
        """
        rows = np.asarray(rows, dtype=np.int64)
        noise = np.ascontiguousarray(noise, dtype=np.float64)
        out = np.empty((rows.size, GLOBAL_SIZE))
        global_views(rows, self.snap_pos, self.snap_vel, self._corners, self._mats, t, noise, out)
        return out

    def decide(self, rows: np.ndarray, actions: np.ndarray, n_steps: int):
        """One decision: robots `rows` hold 25-slot actions (n, 25) for up to `n_steps` env steps.

        The actuator slots are read from the row-major cells (as `step` gets them); a robot stops
        after the step it turns unstable or passes the goal. Returns
        (reward (n, n_steps) with NaN after a robot stopped, steps taken (n,) counting the
        unstable step, goal (n,), unstable (n,)); each step's reward is exactly what `step`
        returns for it.
        """
        rows = self._rows(rows)
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (rows.size, 25):
            raise ValueError(f"actions must have shape ({rows.size}, 25); got {actions.shape}")
        p = self.packed
        self._actions[rows] = np.take_along_axis(actions, self._act_cells[rows], axis=1)
        bookkeeping.set_goals(
            rows,
            self._actions,
            p.n_act,
            p.ag_edge,
            p.ag_a0,
            p.ag_a1,
            p.ag_fac,
            p.n_ag,
            self.goal,
        )
        com_before = self.com[rows].copy()
        com, unstable, steps = self._advance(rows, n_steps, self.spec.goal_x)
        com = com[rows, :n_steps]
        unstable = unstable[rows]
        steps = steps[rows]
        prev = np.concatenate([com_before[:, None], com[:, :-1]], axis=1)
        reward = com - prev  # an unstable step's COM is stale: 0.0 there
        k = np.arange(n_steps)[None, :]
        at_unstable = unstable[:, None] & (k == steps[:, None])
        reward[at_unstable] -= UNSTABLE_PENALTY
        last = com[np.arange(rows.size), np.maximum(steps - 1, 0)]
        goal = ~unstable & (steps > 0) & (last > self.spec.goal_x)
        reward[goal[:, None] & (k == steps[:, None] - 1)] += GOAL_BONUS
        taken = steps + unstable
        reward[k >= taken[:, None]] = np.nan
        return reward, taken, goal, unstable

    def _rows(self, rows) -> np.ndarray:
        """Robot indices as int64, checked: the kernel does not bounds-check, and a robot listed
        twice would be stepped by two threads at once."""
        rows = np.asarray(rows)
        if rows.ndim != 1 or (rows.size and not np.issubdtype(rows.dtype, np.integer)):
            raise ValueError(f"robots must be a 1-d list of integer indices; got {rows!r}")
        rows = rows.astype(np.int64, copy=False)
        if rows.size and (rows.min() < 0 or rows.max() >= self.n):
            raise ValueError(f"robot indices must lie in 0..{self.n - 1}; got {rows.tolist()}")
        if rows.size > 1 and not (np.diff(rows) > 0).all() and np.unique(rows).size < rows.size:
            raise ValueError(f"robot indices must not repeat; got {rows.tolist()}")
        return rows

    def _schedule(self, active: np.ndarray) -> np.ndarray:
        """Order robots so that numba's equal-size per-thread blocks get equal work.

        The cost proxy is springs + contact voxels; results do not depend on the order.
        """
        import numba

        threads = numba.get_num_threads()
        if threads <= 1 or active.size <= threads:
            return active
        # a batch steps the same robots many times in a row: keep the last order (argsort and
        # interleave are ~6 us, a fair share of a 2-thread step's serial time)
        key = (threads, active.tobytes())
        if self._order_key != key:
            p = self.packed
            cost = p.n_springs[active] + 4 * p.n_rs[active]
            order = active[np.argsort(-cost, kind="stable")]
            self._order = _interleave(order, threads)
            self._order_key = key
        return self._order

    def _advance(self, active: np.ndarray, n_steps: int, goal_x: float = np.inf):
        com, unstable, steps = self._kernel(active, n_steps, goal_x)
        if active.size:
            bookkeeping.after_advance(active, n_steps, steps, com, self.com, self.time)
        return com, unstable, steps

    def _kernel(self, active: np.ndarray, n_steps: int, goal_x: float):
        """The kernel call alone: (com, unstable, steps) as it leaves them (no bookkeeping)."""
        p = self.packed
        com = np.zeros((self.n, max(n_steps, 1)))
        unstable = np.zeros(self.n, dtype=np.bool_)
        steps = np.zeros(self.n, dtype=np.int64)
        self.ticks.fill(0)
        if self._table is not None and active.size:
            self._table.ensure(int(self.time[active].max()) + n_steps)
            tabs = self._table.arrays()
        elif self._record:
            tabs = (self.tab_state, self.tab_env, self.tab_couple)
        else:
            tabs = self._no_tables
        if active.size:
            kernels.step_batch(
                self._schedule(active),
                n_steps * kernels.UPDATES_PER_STEP,
                self.pos,
                self.vel,
                self.pos_last,
                self.vel_true,
                self.goal,
                self.snap_pos,
                self.snap_vel,
                com,
                unstable,
                steps,
                p.n_pts,
                p.n_robot_pts,
                p.fixed,
                p.dyn,
                p.n_dyn,
                p.e_a,
                p.e_b,
                p.e_l0,
                p.e_k,
                p.e_surf,
                p.n_springs,
                p.lo2,
                p.hi2,
                p.rlo2,
                p.rhi2,
                p.pa_ptr,
                p.pa_idx,
                p.pb_ptr,
                p.pb_idx,
                p.vox,
                p.v_gx,
                p.v_gy,
                p.rs,
                p.n_rs,
                p.n_surface,
                p.rigid,
                p.n_rigid,
                p.ts,
                p.n_ts,
                p.t_moving,
                p.t_relevant,
                p.col_start,
                p.col_len,
                p.col_vox,
                p.n_cols,
                p.col_origin,
                p.t_col,
                p.any_moving,
                self.boxes,
                self.colb,
                float(goal_x),
                self.vl_ref,
                self.vl_meta,
                self.vl_pts,
                self.vl_pv,
                self.vl_pm,
                self.sp_v,
                self.sp_mask,
                self.n_sp,
                self.sl_pv,
                self.sl_pm,
                self.sl_n,
                self.sl_ref,
                self.sl_valid,
                self.corners,
                self.ticks,
                self.time,
                p.gid,
                p.vgid,
                self.live,
                *tabs,
                int(self._record),
                self.reruns,
            )
        return com, unstable, steps

    def full_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(pos, vel, pos_last, vel_true), each (B, P, 2): the whole world of every robot, the
        terrain groups it has not disturbed filled in from the robot-free run (where they are
        at this step). Copies; for checks and drawings (the kernels never need them)."""
        out = [a.copy() for a in (self.pos, self.vel, self.pos_last, self.vel_true)]
        if self._table is None:
            return tuple(out)
        state = self._table.arrays()[0]
        p = self.packed
        for b in range(self.n):
            nr, n = int(p.n_robot_pts[b]), int(p.n_pts[b])
            g = p.gid[b, nr:n]
            rows = np.flatnonzero((g > 0) & (self.live[b, np.maximum(g, 0)] == 0))
            if rows.size:
                s = state[int(self.time[b]), rows]
                out[0][b, nr + rows] = s[:, 0:2]
                out[1][b, nr + rows] = s[:, 2:4]
                out[2][b, nr + rows] = s[:, 0:2]
                out[3][b, nr + rows] = s[:, 4:6]
        return tuple(out)


_TABLES: dict[str, lazy.TerrainTable] = {}


def _terrain_table(env_id: str, rows: list[dict]) -> lazy.TerrainTable | None:
    """The process's robot-free run of `env_id`'s terrain (made on first use), or None where a
    robot's world does not hold that very terrain (then every group is simulated)."""
    table = _TABLES.get(env_id)
    if table is None:
        body = np.zeros((5, 5), dtype=np.int8)  # any robot: the run leaves it out
        body[4, 0] = 3
        table = _TABLES[env_id] = lazy.TerrainTable(EngineBatch(env_id, [body], _record=True))
    if not all(table.holds(r) for r in rows):
        return None
    return table


@functools.lru_cache(maxsize=1024)
def _robot_rows(env_id: str, body: bytes) -> dict:
    """The packed rows of one robot's world (built once per process: MAP-Elites evaluates the
    same body in every repeat and in every controller mutation). Read only."""
    grid = np.frombuffer(body, dtype=np.int8).reshape(5, 5)
    rows = pack_rows(build_world(env_id, grid))
    for v in rows.values():
        if isinstance(v, np.ndarray):
            v.flags.writeable = False
    return rows


def _flat_actions(actions: Sequence, n_act: np.ndarray) -> np.ndarray | None:
    """The actions end to end as float64, when each is 1-D with its robot's n_act values;
    None otherwise (the caller's per-robot path then takes it, or says what is wrong)."""
    try:
        lens = np.fromiter(map(len, actions), dtype=np.int64, count=len(actions))
        flat = np.concatenate(actions) if len(actions) else np.zeros(0)
    except (TypeError, ValueError):  # a scalar, mixed dimensions, ...
        return None
    if flat.ndim != 1 or not np.array_equal(lens, n_act):
        return None
    return np.asarray(flat, dtype=np.float64)


def _interleave(order: np.ndarray, parts: int) -> np.ndarray:
    """Robots sorted by cost, dealt round-robin into `parts` contiguous blocks."""
    return np.concatenate([order[j::parts] for j in range(parts)])


def _bench_com(pts: np.ndarray) -> float:
    """COM x as evogym's Benchmark env computes it: mean over points of (x / 0.1) * 0.1."""
    s = 0.0
    for x in pts[:, 0]:
        s += (float(x) / VOXEL_SIZE) * VOXEL_SIZE
    return s / pts.shape[0]
