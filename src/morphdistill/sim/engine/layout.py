"""Packing: one evogym mesh per robot, pruned exactly, padded into batch arrays for the kernels.

Exact pruning (see docs/engine.md): fixed points never move at the end of an update, and inside
the RK4 stages a fixed point's stage-3/4 position depends only on its own stage-1/2 acceleration.
So only free points and fixed points with a spring to a free point ("anchors") are integrated;
every other fixed point is static geometry. Springs with no integrated endpoint are dropped;
terrain voxels with no integrated corner only take part in contacts as colliders.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from morphdistill.sim.engine.builder import CELL, CELL_ACT_H, CELL_RIGID, Mesh


@dataclass
class Packed:
    """Batch arrays (first axis = robot). Index spaces are per robot: points as in evogym's global
    order, edges and voxels local. Padding is -1 / 0."""

    n_pts: np.ndarray
    n_robot_pts: np.ndarray
    pos0: np.ndarray
    fixed: np.ndarray
    dyn: np.ndarray
    n_dyn: np.ndarray
    e_a: np.ndarray
    e_b: np.ndarray
    e_l0: np.ndarray
    e_k: np.ndarray
    e_surf: np.ndarray
    n_springs: np.ndarray
    lo2: np.ndarray
    hi2: np.ndarray
    rlo2: np.ndarray
    rhi2: np.ndarray
    pa_ptr: np.ndarray
    pa_idx: np.ndarray
    pb_ptr: np.ndarray
    pb_idx: np.ndarray
    vox: np.ndarray
    v_gx: np.ndarray
    v_gy: np.ndarray
    rs: np.ndarray
    n_rs: np.ndarray
    n_surface: np.ndarray
    rigid: np.ndarray
    n_rigid: np.ndarray
    ts: np.ndarray
    n_ts: np.ndarray
    t_moving: np.ndarray
    t_relevant: np.ndarray
    col_start: np.ndarray
    col_len: np.ndarray
    col_vox: np.ndarray
    n_cols: np.ndarray
    col_origin: np.ndarray
    t_col: np.ndarray
    any_moving: np.ndarray
    ag_edge: np.ndarray
    ag_a0: np.ndarray
    ag_a1: np.ndarray
    ag_fac: np.ndarray
    n_ag: np.ndarray
    n_act: np.ndarray
    actuator_grid: list[np.ndarray]
    gid: np.ndarray
    vgid: np.ndarray


def _pad(rows: list[list], dtype, fill) -> np.ndarray:
    width = max(1, max((len(r) for r in rows), default=1))
    out = np.full((len(rows), width), fill, dtype=dtype)
    for i, r in enumerate(rows):
        if len(r):
            out[i, : len(r)] = r
    return out


def _pad3(rows: list[np.ndarray], width: int, fill, dtype) -> np.ndarray:
    n = max(1, max(len(r) for r in rows))
    out = np.full((len(rows), n, width), fill, dtype=dtype)
    for i, r in enumerate(rows):
        if len(r):
            out[i, : len(r)] = r
    return out


class _LocalEdges:
    """Local edge numbering: springs first (evogym order), then other edges voxels refer to."""

    def __init__(self, local: dict[int, int], order: list[int]) -> None:
        self.local = local
        self.order = order

    def __call__(self, e: int) -> int:
        if e not in self.local:
            self.local[e] = len(self.order)
            self.order.append(e)
        return self.local[e]


def _band(l0_rows: list[list], lo: float, hi: float, upper: bool = False) -> np.ndarray:
    """Squared-length bounds strictly inside the clamp band (relative margin 1e-9): a spring
    with lo2 < d^2 < hi2 has lo < d / L0 < hi whatever the rounding of sqrt and division."""
    l0 = _pad(l0_rows, np.float64, 1.0)
    if upper:
        return (l0 * hi) ** 2 * (1 - 1e-9)
    return (l0 * lo) ** 2 * (1 + 1e-9)


def pack_rows(mesh: Mesh) -> dict:
    """One robot's unpadded batch rows (the inputs of `pack_from_rows`), pruned exactly."""
    row: dict = {}
    robot = mesh.objects[0]
    nr = robot.max_point + 1
    n = mesh.pos.shape[0]
    free = ~mesh.fixed
    touches_free = np.zeros(n, dtype=bool)
    ea, eb = mesh.edge_a, mesh.edge_b
    for a, b in zip(ea, eb, strict=True):
        if free[a]:
            touches_free[b] = True
        if free[b]:
            touches_free[a] = True
    dyn_mask = free | (mesh.fixed & touches_free)
    dyn = np.flatnonzero(dyn_mask)
    springs = [e for e in range(len(ea)) if dyn_mask[ea[e]] or dyn_mask[eb[e]]]

    local = {e: i for i, e in enumerate(springs)}
    order = list(springs)
    ledge = _LocalEdges(local, order)

    v_pts, v_edges, v_gx, v_gy = [], [], [], []
    rs, rigid = [], []
    for i, bx in enumerate(robot.boxels):
        v_pts.append(bx.points)
        v_edges.append([ledge(e) for e in bx.edges])
        v_gx.append(bx.grid_index % robot.grid_w)
        v_gy.append(bx.grid_index // robot.grid_w)
        if bx.cell_type == CELL_RIGID:
            rigid.append(i)
    rs = list(robot.surface_boxels)

    ts, t_moving, t_relevant, t_col = [], [], [], []
    for obj in mesh.objects[1:]:
        for j in obj.surface_boxels:
            bx = obj.boxels[j]
            ts.append(len(v_pts))
            v_pts.append(bx.points)
            v_edges.append([ledge(e) for e in bx.edges])
            v_gx.append(0)
            v_gy.append(0)
            corners = list(bx.points)
            t_moving.append(bool(free[corners].any()))
            t_relevant.append(bool(dyn_mask[corners].any()))
            t_col.append(round(mesh.pos[bx.tl, 0] / CELL))
    # terrain surface voxels grouped by world column, in voxel order within a column
    if ts:
        c0 = min(t_col)
        ncols = max(t_col) - c0 + 1
        buckets: list[list[int]] = [[] for _ in range(ncols)]
        for k, c in enumerate(t_col):
            buckets[c - c0].append(k)
    else:
        ncols, buckets = 0, []
    col_start, col_len, col_vox = [], [], []
    for bucket in buckets:
        col_start.append(len(col_vox))
        col_len.append(len(bucket))
        col_vox.extend(bucket)

    # actuator goals: evogym's update_actuator_goals, per actuated edge
    act_boxels = [robot.boxels[j] for j in robot.actuators]
    edge_acts: dict[int, list[int]] = {}
    for ai, bx in enumerate(act_boxels):
        sides = (bx.e_top, bx.e_bot) if bx.cell_type == CELL_ACT_H else (bx.e_left, bx.e_right)
        for e in sides:
            edge_acts.setdefault(e, []).append(ai)
    ag_edge, ag_a0, ag_a1, ag_fac = [], [], [], []
    for e, acts in edge_acts.items():
        ag_edge.append(local[e])
        ag_a0.append(acts[0])
        ag_a1.append(acts[1] if len(acts) > 1 else -1)
        ag_fac.append(mesh.edge_l0[e] / len(acts))

    order_arr = np.array(order, dtype=np.int64)
    # per integrated point, its springs as endpoint a then as endpoint b, in spring order:
    # the order in which evogym's F[a] -= f, F[b] += f accumulate on that point
    sa_l, sb_l = ea[order_arr[: len(springs)]], eb[order_arr[: len(springs)]]
    pa_ptr, pa_idx, pb_ptr, pb_idx = [0], [], [0], []
    for pt in dyn:
        pa_idx.extend(np.flatnonzero(sa_l == pt).tolist())
        pb_idx.extend(np.flatnonzero(sb_l == pt).tolist())
        pa_ptr.append(len(pa_idx))
        pb_ptr.append(len(pb_idx))
    row["n_pts"] = n
    row["n_robot_pts"] = nr
    row["pos0"] = mesh.pos
    row["fixed"] = list(mesh.fixed)
    row["dyn"] = list(dyn)
    row["n_dyn"] = len(dyn)
    row["e_a"] = list(ea[order_arr])
    row["e_b"] = list(eb[order_arr])
    row["e_l0"] = list(mesh.edge_l0[order_arr])
    row["e_k"] = list(mesh.edge_k[order_arr])
    row["e_surf"] = list(mesh.edge_surface[order_arr])
    row["n_springs"] = len(springs)
    row["pa_ptr"] = pa_ptr
    row["pa_idx"] = pa_idx
    row["pb_ptr"] = pb_ptr
    row["pb_idx"] = pb_idx
    row["vox"] = np.concatenate([np.array(v_pts), np.array(v_edges)], axis=1).astype(np.int64)
    row["v_gx"] = v_gx
    row["v_gy"] = v_gy
    row["rs"] = rs
    row["n_rs"] = len(rs)
    row["n_surface"] = robot.n_surface
    row["rigid"] = rigid
    row["n_rigid"] = len(rigid)
    row["ts"] = ts
    row["n_ts"] = len(ts)
    row["t_moving"] = t_moving
    row["t_relevant"] = t_relevant
    row["col_start"] = col_start
    row["col_len"] = col_len
    row["col_vox"] = col_vox
    row["n_cols"] = ncols
    row["col_origin"] = min(t_col) if t_col else 0
    row["t_col"] = [c - min(t_col) for c in t_col]
    row["any_moving"] = bool(any(t_moving))
    row["ag_edge"] = ag_edge
    row["ag_a0"] = ag_a0
    row["ag_a1"] = ag_a1
    row["ag_fac"] = ag_fac
    row["n_ag"] = len(ag_edge)
    row["gid"], row["vgid"] = _groups(mesh, nr, dyn_mask, springs, v_pts, len(robot.boxels))
    row["n_act"] = len(act_boxels)
    row["actuator_grid"] = np.array([bx.grid_index for bx in act_boxels], dtype=np.int64)
    return {k: v if np.isscalar(v) else np.asarray(v) for k, v in row.items()}


MAX_GROUPS = 62  # terrain groups a robot's int64 bit masks can hold (bit 0 is the robot's)


def _groups(
    mesh: Mesh, nr: int, dyn_mask: np.ndarray, springs: list[int], v_pts: list, n_robot_vox: int
) -> tuple[np.ndarray, np.ndarray]:
    """The terrain's groups (docs/engine.md, "Undisturbed terrain"): the integrated terrain
    points joined by springs with a free endpoint, so that no spring couples two groups' stage
    states (a spring between two anchors only ever reads the other anchor at its fixed
    position in the stages that matter). Returns gid (points: 0 robot, 1.. a terrain group, -1
    static) and vgid (voxels: 0 robot, a moving terrain voxel's group, -1 a voxel with no free
    corner). More than MAX_GROUPS groups are merged into one."""
    n = mesh.pos.shape[0]
    parent = np.arange(n)

    def root(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    free = ~mesh.fixed
    for e in springs:
        a, b = int(mesh.edge_a[e]), int(mesh.edge_b[e])
        if a >= nr and b >= nr and (free[a] or free[b]):
            parent[root(a)] = root(b)
    gid = np.full(n, -1, dtype=np.int64)
    gid[:nr] = 0
    names: dict[int, int] = {}
    for i in np.flatnonzero(dyn_mask):
        if i >= nr:
            gid[i] = names.setdefault(root(int(i)), len(names) + 1)
    if len(names) > MAX_GROUPS:
        gid[nr:][gid[nr:] > 0] = 1
    vgid = np.full(len(v_pts), -1, dtype=np.int64)
    vgid[:n_robot_vox] = 0
    for v in range(n_robot_vox, len(v_pts)):
        g = {int(gid[q]) for q in v_pts[v] if free[q]}
        if len(g) > 1:
            raise AssertionError(f"terrain voxel {v} has free corners in groups {sorted(g)}")
        if g:
            vgid[v] = g.pop()
    return gid, vgid


def pack(meshes: list[Mesh]) -> Packed:
    """Prune and pad `meshes` (one per robot, robot object first)."""
    return pack_from_rows([pack_rows(m) for m in meshes])


def pack_from_rows(rows: list[dict]) -> Packed:
    """Pad the robots' `pack_rows` into batch arrays."""
    cols = {k: [r[k] for r in rows] for k in rows[0]}
    i64, f64 = np.int64, np.float64
    return Packed(
        n_pts=np.array(cols["n_pts"], dtype=i64),
        n_robot_pts=np.array(cols["n_robot_pts"], dtype=i64),
        pos0=_pad3(cols["pos0"], 2, 0.0, f64),
        fixed=_pad(cols["fixed"], np.bool_, True),
        dyn=_pad(cols["dyn"], i64, -1),
        n_dyn=np.array(cols["n_dyn"], dtype=i64),
        e_a=_pad(cols["e_a"], i64, 0),
        e_b=_pad(cols["e_b"], i64, 0),
        e_l0=_pad(cols["e_l0"], f64, 1.0),
        e_k=_pad(cols["e_k"], f64, 0.0),
        e_surf=_pad(cols["e_surf"], np.bool_, False),
        n_springs=np.array(cols["n_springs"], dtype=i64),
        lo2=_band(cols["e_l0"], 1 - 0.25, 1 + 0.25),
        hi2=_band(cols["e_l0"], 1 - 0.25, 1 + 0.25, upper=True),
        rlo2=_band(cols["e_l0"], 1 - 0.03, 1 + 0.03),
        rhi2=_band(cols["e_l0"], 1 - 0.03, 1 + 0.03, upper=True),
        pa_ptr=_pad(cols["pa_ptr"], i64, 0),
        pa_idx=_pad(cols["pa_idx"], i64, 0),
        pb_ptr=_pad(cols["pb_ptr"], i64, 0),
        pb_idx=_pad(cols["pb_idx"], i64, 0),
        vox=_pad3(cols["vox"], 8, 0, i64),
        v_gx=_pad(cols["v_gx"], i64, 0),
        v_gy=_pad(cols["v_gy"], i64, 0),
        rs=_pad(cols["rs"], i64, -1),
        n_rs=np.array(cols["n_rs"], dtype=i64),
        n_surface=np.array(cols["n_surface"], dtype=i64),
        rigid=_pad(cols["rigid"], i64, -1),
        n_rigid=np.array(cols["n_rigid"], dtype=i64),
        ts=_pad(cols["ts"], i64, -1),
        n_ts=np.array(cols["n_ts"], dtype=i64),
        t_moving=_pad(cols["t_moving"], np.bool_, False),
        t_relevant=_pad(cols["t_relevant"], np.bool_, False),
        col_start=_pad(cols["col_start"], i64, 0),
        col_len=_pad(cols["col_len"], i64, 0),
        col_vox=_pad(cols["col_vox"], i64, -1),
        n_cols=np.array(cols["n_cols"], dtype=i64),
        col_origin=np.array(cols["col_origin"], dtype=i64),
        t_col=_pad(cols["t_col"], i64, 0),
        any_moving=np.array(cols["any_moving"], dtype=np.bool_),
        ag_edge=_pad(cols["ag_edge"], i64, -1),
        ag_a0=_pad(cols["ag_a0"], i64, -1),
        ag_a1=_pad(cols["ag_a1"], i64, -1),
        ag_fac=_pad(cols["ag_fac"], f64, 0.0),
        n_ag=np.array(cols["n_ag"], dtype=i64),
        n_act=np.array(cols["n_act"], dtype=i64),
        actuator_grid=cols["actuator_grid"],
        gid=_pad(cols["gid"], i64, -1),
        vgid=_pad(cols["vgid"], i64, -1),
    )
