"""Numba kernels: evogym's physics update (Environment::step), literal, batched over robots.

Ported from evogym 2.0.0 (`evogym/simulator/SimulatorCPP/PhysicsEngine.cpp`, `Boxel.cpp`,
`Environment.cpp`, `Sim.cpp`), Copyright (c) 2022 jagdeepsb (Jagdeep Bhatia et al.),
MIT License (see LICENSE-evogym in this package).

Every floating-point expression keeps Eigen's evaluation order (left to right, per component), so
that results are bit-identical where the summation order is the same. float64, no fastmath.
The one known difference: contact forces are summed in this kernel's pair order, not in the order
of evogym's bounding-box-tree traversal (last-bit differences on points with 3+ contacts).
"""

from __future__ import annotations

import math
import os

import numpy as np
from numba import njit, prange

from morphdistill.sim.engine.simd import (
    add_pair,
    moved2,
    outside_band4,
    pair_candidates,
    point_stages,
    springs4,
    springs4_rest,
    ticks,
    true_vel2,
    voxel_aabb,
)

DT = 0.0001
UPDATES_PER_STEP = 30
VISCOUS_DRAG = 0.1
GRAVITY = 110.0
K_GROUND = 2000000.0 * 7
K_OBJ = 300000.0 * 7
CONTACT_DAMPING = 140.0
CONTACT_BASE = 0.005
DYN_FRICTION = 0.2
FRICTION = 150.0 * 8
CONVERGENCE = 0.006
OVER = 1 + 0.25
UNDER = 1 - 0.25
OVER_RIGID = 1 + 0.03
UNDER_RIGID = 1 - 0.03
FLOOR_FRICTION = -10 * DYN_FRICTION
VOXEL = 0.1

# the per-point RK4 stage update in (x, y) pairs (simd.py), for points not below the world floor
_point_half, _point_full, _point_combine = point_stages(VISCOUS_DRAG, GRAVITY, DT)


@njit(cache=True, inline="always", error_model="numpy")
def _normalized(x, y):
    z = x * x + y * y
    if z > 0.0:
        s = math.sqrt(z)
        return x / s, y / s
    return x, y


@njit(cache=True, inline="always", error_model="numpy")
def _point_in_boxel(px, py, pos, vox, b, v):
    """Boxel::point_in_boxel: union of triangles TL-TR-BR and TL-BR-BL, zero tolerance."""
    i0 = vox[b, v, 0]
    i1 = vox[b, v, 1]
    i2 = vox[b, v, 2]
    i3 = vox[b, v, 3]
    tlx = pos[i0, 0] - px
    tly = pos[i0, 1] - py
    trx = pos[i1, 0] - px
    tr_y = pos[i1, 1] - py
    brx = pos[i2, 0] - px
    bry = pos[i2, 1] - py
    blx = pos[i3, 0] - px
    bly = pos[i3, 1] - py
    a = tlx * tr_y - tly * trx
    b = trx * bry - tr_y * brx
    c = brx * tly - bry * tlx
    if c * a >= 0.0 and c * b >= 0.0:
        return True
    d = tlx * bly - tly * blx
    e = blx * bry - bly * brx
    return c * d >= 0.0 and c * e >= 0.0


@njit(cache=True, inline="always", error_model="numpy")
def _intersecting(pos, e_a, e_b, e1, e2):
    """PhysicsEngine::get_intersecting (zero tolerance, |det| < 1e-4 rejected)."""
    a1 = e_a[e1]
    a2 = e_a[e2]
    d1x = pos[e_b[e1], 0] - pos[a1, 0]
    d1y = pos[e_b[e1], 1] - pos[a1, 1]
    d2x = pos[e_b[e2], 0] - pos[a2, 0]
    d2y = pos[e_b[e2], 1] - pos[a2, 1]
    det = -d1x * d2y + d2x * d1y
    if abs(det) < 0.0001:
        return False
    xd = pos[a2, 0] - pos[a1, 0]
    yd = pos[a2, 1] - pos[a1, 1]
    t = (-d2y * xd + d2x * yd) / det
    s = (-d1y * xd + d1x * yd) / det
    return 0.0 <= t and t <= 1.0 and 0.0 <= s and s <= 1.0


@njit(cache=True, inline="always", error_model="numpy")
def _dist_point_edge(pos, e_a, e_b, p, e):
    a = e_a[e]
    bx = pos[e_b[e], 0] - pos[a, 0]
    by = pos[e_b[e], 1] - pos[a, 1]
    base = math.sqrt(bx * bx + by * by)
    if base < 0.000001:
        return 1000.0
    sx = pos[p, 0] - pos[a, 0]
    sy = pos[p, 1] - pos[a, 1]
    return abs(bx * sy - sx * by) / base


@njit(cache=True, inline="always", error_model="numpy")
def _resolve_point(p, k, vox, b, mv, rv, pos, vt, e_a, e_b, e_surf, cf, times):
    """resolve_point_boxel_collisions for corner k (0 TL, 1 TR, 2 BR, 3 BL) of main voxel mv.

    vox[b, v] rows: [TL, TR, BR, BL, top, right, bottom, left]. Forces added `times` times.
    """
    # main edges at p: TL -> top, left; TR -> top, right; BR -> bottom, right; BL -> bottom, left
    if k == 0:
        m0 = vox[b, mv, 4]
        m1 = vox[b, mv, 7]
    elif k == 1:
        m0 = vox[b, mv, 4]
        m1 = vox[b, mv, 5]
    elif k == 2:
        m0 = vox[b, mv, 6]
        m1 = vox[b, mv, 5]
    else:
        m0 = vox[b, mv, 6]
        m1 = vox[b, mv, 7]
    best = -1
    best_d = 0.0
    for i in range(4):
        re = vox[b, rv, 4 + i]
        if not e_surf[re]:
            continue
        if _intersecting(pos, e_a, e_b, m0, re) or _intersecting(pos, e_a, e_b, m1, re):
            d = _dist_point_edge(pos, e_a, e_b, p, re)
            if best < 0 or d < best_d:
                best = re
                best_d = d
    if best < 0:
        return
    a = e_a[best]
    q = e_b[best]
    sx = pos[q, 0] - pos[a, 0]
    sy = pos[q, 1] - pos[a, 1]
    nx, ny = _normalized(-sy, sx)
    nfx = nx * K_OBJ * (CONTACT_BASE + best_d)
    nfy = ny * K_OBJ * (CONTACT_BASE + best_d)
    ux, uy = _normalized(nx, ny)
    dp = ux * vt[p, 0] + uy * vt[p, 1]
    da = ux * vt[a, 0] + uy * vt[a, 1]
    db = ux * vt[q, 0] + uy * vt[q, 1]
    v1x = -ux * dp * CONTACT_DAMPING
    v1y = -uy * dp * CONTACT_DAMPING
    v2x = ux * da * CONTACT_DAMPING
    v2y = uy * da * CONTACT_DAMPING
    v3x = ux * db * CONTACT_DAMPING
    v3y = uy * db * CONTACT_DAMPING
    tx = -uy
    ty = ux
    proj = tx * vt[p, 0] + ty * vt[p, 1]
    nfm = math.sqrt(nfx * nfx + nfy * nfy)
    if proj < 0:
        proj = -proj
        tx = -tx
        ty = -ty
    th = math.tanh(proj / (DYN_FRICTION * nfm))
    frx = FRICTION * tx * (-1.0) * DYN_FRICTION * nfm * th
    fry = FRICTION * ty * (-1.0) * DYN_FRICTION * nfm * th
    for _ in range(times):
        cf[p, 0] += nfx + v1x
        cf[p, 1] += nfy + v1y
        cf[a, 0] -= nfx / 2 + v2x / 2
        cf[a, 1] -= nfy / 2 + v2y / 2
        cf[q, 0] -= nfx / 2 + v3x / 2
        cf[q, 1] -= nfy / 2 + v3y / 2
        cf[p, 0] += frx
        cf[p, 1] += fry
        cf[a, 0] -= frx / 2
        cf[a, 1] -= fry / 2
        cf[q, 0] -= frx / 2
        cf[q, 1] -= fry / 2


@njit(cache=True, inline="always", error_model="numpy")
def _hit_groups(vox, b, p, mv, rv, gp, vg, acc):
    """The terrain groups a contact touches (docs/engine.md, "Undisturbed terrain"): acc[0] |=
    the groups of the points it can push (p and ref voxel rv's corners, a superset of p and the
    ref edge's ends); while recording (acc[-1] == 1), acc[g] |= every group involved (those and
    the moving voxels' own) for each group g involved. Bit g stands for group g; the robot (0)
    and static geometry (-1) are never set. Nothing to do without terrain groups."""
    n = acc.shape[0] - 1
    if n <= 1:
        return
    dst = 0
    g = gp[p]
    if g > 0:
        dst |= 1 << g
    for i in range(4):
        g = gp[vox[b, rv, i]]
        if g > 0:
            dst |= 1 << g
    acc[0] |= dst
    if acc[n] == 1:
        inv = dst
        g = vg[mv]
        if g > 0:
            inv |= 1 << g
        g = vg[rv]
        if g > 0:
            inv |= 1 << g
        for g in range(1, n):
            if (inv >> g) & 1:
                acc[g] |= inv


@njit(cache=True, error_model="numpy")
def _apply_hits(hits, nh, vox, b, pos, vt, e_a, e_b, e_surf, cf, gp, vg, acc):
    """Resolve the recorded (point, corner, main, ref, times) contacts, in the order found
    (each one's groups noted in acc first, `_hit_groups`)."""
    for h in range(nh):
        _hit_groups(vox, b, hits[h, 0], hits[h, 2], hits[h, 3], gp, vg, acc)
        _resolve_point(
            hits[h, 0],
            hits[h, 1],
            vox,
            b,
            hits[h, 2],
            hits[h, 3],
            pos,
            vt,
            e_a,
            e_b,
            e_surf,
            cf,
            hits[h, 4],
        )


@njit(cache=True, inline="always", error_model="numpy")
def _resolve_boxels(
    vox, b, mv, rv, box, pos, vt, e_a, e_b, e_surf, cf, times, hits, nh, gp, vg, acc
):
    """resolve_boxel_collisions(main, ref): main's corners (not shared with ref) inside ref.

    Hits are recorded and resolved in order by `_apply_hits` (one call per update instead of one
    per contact). Exact pre-filter before evogym's point-in-quad test: c = cross(BR - p, TL - p)
    == 0 makes the test true whatever p (the diagonal-line quirk), so that case is kept; otherwise
    a point more than 1e-9 m outside ref's AABB (this update's, same positions) cannot pass it.
    Returns the new number of recorded hits.
    """
    r0 = vox[b, rv, 0]
    r1 = vox[b, rv, 1]
    r2 = vox[b, rv, 2]
    r3 = vox[b, rv, 3]
    for k in range(4):
        p = vox[b, mv, k]
        if p == r0 or p == r1 or p == r2 or p == r3:
            continue
        px = pos[p, 0]
        py = pos[p, 1]
        c = (pos[r2, 0] - px) * (pos[r0, 1] - py) - (pos[r2, 1] - py) * (pos[r0, 0] - px)
        if c != 0.0:
            if px < box[rv, 0] - 1e-9 or px > box[rv, 2] + 1e-9:
                continue
            if py < box[rv, 1] - 1e-9 or py > box[rv, 3] + 1e-9:
                continue
            if not _point_in_boxel(px, py, pos, vox, b, rv):
                continue
        if nh == hits.shape[0]:
            _apply_hits(hits, nh, vox, b, pos, vt, e_a, e_b, e_surf, cf, gp, vg, acc)
            nh = 0
        hits[nh, 0] = p
        hits[nh, 1] = k
        hits[nh, 2] = mv
        hits[nh, 3] = rv
        hits[nh, 4] = times
        nh += 1
    return nh


@njit(cache=True, inline="always", error_model="numpy")
def _aabbs(pos, voxb, lst, n, box, cxy):
    """Boxel::get_bounding_box of the voxels lst[:n] (rows of voxb = vox[b]) into
    box[v] = (xmin, ymin, xmax, ymax), and their corner table rows cxy[v] (simd.voxel_aabb)."""
    for q in range(n):
        voxel_aabb(pos, voxb, box, cxy, lst[q])


@njit(cache=True, inline="always", error_model="numpy")
def _overlap(box, i, j):
    if box[i, 0] > box[j, 2] or box[i, 2] < box[j, 0]:
        return False
    if box[i, 1] > box[j, 3] or box[i, 3] < box[j, 1]:
        return False
    return True


@njit(cache=True, inline="always", error_model="numpy")
def _slope(X, V, F, fs, cf, dyn, nd, sa, sb, L, K, ns, G, stage, X0, V0, k1, k2, k3, kc, fixed):
    """One RK4 stage: get_pos_vel_slope's forces (mass 1) at (X, V) = the stage's positions and
    velocities (springs, drag, gravity, contacts, world floor), then the stage's update, per point.

    The springs are scattered in Eigen's order: F = 0, then F[a] -= f over all springs in order,
    then F[b] += f over all springs in order (each point gets the same operations in the same
    order as evogym's). F rows of points that are not integrated are scratch (never read); those
    of integrated points are 0 on entry (zeros when allocated, reset by each stage's point loop
    after reading them).
    Stage 0 (X = the update's start positions) also does update_actuators: every spring's rest
    length moves toward its goal G, L = d + (G - d) * 0.006, from the same vec and d. Stages 0-2
    write their k (kc, one of k1 / k2 / k3) and the next stage's X, V from (X0, V0) = the
    update's start; stage 3 combines ((k1 + 2 k2) + 2 k3 + k4) / 6 into (X0, V0), fixed points
    untouched. A point's update reads only its own stage values, all read before written: the
    same operations as evogym's separate loops. Stage 3 also leaves (X, V) = (X0, V0) and
    cf = 0 for the next update (the values the update's start would copy / zero).
    The spring tables (sa, sb, L, K, G) hold ns springs, ns % 4 == 0: the caller pads them with
    springs of zero force between two scratch rows of X and F (see `_robot_env`).
    """
    for s in range(0, ns, 4):  # four springs at a time (simd.py); ns % 4 == 0 (padded)
        if stage == 0:
            springs4_rest(X, F, fs, sa, sb, L, K, G, s)
        else:
            springs4(X, F, fs, sa, sb, L, K, G, s)
    for s in range(ns):
        add_pair(F, fs, sb, s)  # F[sb[s]] += fs[s]
    for i in range(nd):
        p = np.uint64(dyn[i])  # unsigned: no negative-index wraparound code
        if not X[p, 1] < 0:  # not below the world floor (NaN included): pair operations
            if stage == 3:
                if fixed[p]:
                    X[p, 0] = X0[p, 0]
                    X[p, 1] = X0[p, 1]
                    V[p, 0] = V0[p, 0]
                    V[p, 1] = V0[p, 1]
                    F[p, 0] = 0.0
                    F[p, 1] = 0.0
                    cf[p, 0] = 0.0
                    cf[p, 1] = 0.0
                else:
                    _point_combine(X, V, F, cf, X0, V0, kc, k1, k2, k3, p)
            elif stage == 2:
                _point_full(X, V, F, cf, X0, V0, kc, k1, k2, k3, p)
            else:
                _point_half(X, V, F, cf, X0, V0, kc, k1, k2, k3, p)
            continue
        fx = F[p, 0] + V[p, 0] * (-VISCOUS_DRAG)
        fy = F[p, 1] + V[p, 1] * (-VISCOUS_DRAG)
        F[p, 0] = 0.0  # the next stage's F = 0
        F[p, 1] = 0.0
        fy = fy + 1.0 * (-GRAVITY)
        fx = fx + cf[p, 0]
        fy = fy + cf[p, 1]
        if stage == 3:
            cf[p, 0] = 0.0  # the next update's contact forces start from 0
            cf[p, 1] = 0.0
        y = X[p, 1]
        if y < 0:
            n = y * (-K_GROUND)
            fy = fy + n
            fx = fx + FLOOR_FRICTION * (n * math.tanh(V[p, 0] * n * DYN_FRICTION))
        fx = fx / 1.0
        fy = fy / 1.0
        if stage == 3:
            if fixed[p]:
                X[p, 0] = X0[p, 0]
                X[p, 1] = X0[p, 1]
                V[p, 0] = V0[p, 0]
                V[p, 1] = V0[p, 1]
                continue
            u0 = (((k1[p, 0] + 2 * k2[p, 0]) + 2 * k3[p, 0]) + V[p, 0] * DT) / 6
            u1 = (((k1[p, 1] + 2 * k2[p, 1]) + 2 * k3[p, 1]) + V[p, 1] * DT) / 6
            u2 = (((k1[p, 2] + 2 * k2[p, 2]) + 2 * k3[p, 2]) + fx * DT) / 6
            u3 = (((k1[p, 3] + 2 * k2[p, 3]) + 2 * k3[p, 3]) + fy * DT) / 6
            X0[p, 0] += u0
            X0[p, 1] += u1
            V0[p, 0] += u2
            V0[p, 1] += u3
            X[p, 0] = X0[p, 0]
            X[p, 1] = X0[p, 1]
            V[p, 0] = V0[p, 0]
            V[p, 1] = V0[p, 1]
            continue
        c0 = V[p, 0] * DT
        c1 = V[p, 1] * DT
        c2 = fx * DT
        c3 = fy * DT
        kc[p, 0] = c0
        kc[p, 1] = c1
        kc[p, 2] = c2
        kc[p, 3] = c3
        if stage == 2:
            X[p, 0] = X0[p, 0] + c0
            X[p, 1] = X0[p, 1] + c1
            V[p, 0] = V0[p, 0] + c2
            V[p, 1] = V0[p, 1] + c3
        else:
            X[p, 0] = X0[p, 0] + c0 * 0.5
            X[p, 1] = X0[p, 1] + c1 * 0.5
            V[p, 0] = V0[p, 0] + c2 * 0.5
            V[p, 1] = V0[p, 1] + c3 * 0.5


@njit(cache=True, error_model="numpy")
def _column_bounds(
    box, ts, col_start, col_len, col_vox, ncols, lcols, nlc, cymin, cymax, cmin, cmax, pmax, smin,
    ty,
):  # fmt: skip
    """Per terrain column: x-bounds of its voxels' AABBs (cmin, cmax), their running prefix max
    / suffix min (pmax, smin); ty = (min, max) y over all terrain surface voxels. Only the
    columns lcols[:nlc] are measured again (the others' x-bounds and y-bounds, cymin / cymax,
    stand from an earlier call: a column whose AABBs have not changed); each bound is the first
    of its extreme values in column order, then voxel order."""
    for k in range(nlc):
        c = lcols[k]
        lo = np.inf
        hi = -np.inf
        ylo = np.inf
        yhi = -np.inf
        for q in range(col_start[c], col_start[c] + col_len[c]):
            v = ts[col_vox[q]]
            if box[v, 0] < lo:
                lo = box[v, 0]
            if box[v, 2] > hi:
                hi = box[v, 2]
            if box[v, 1] < ylo:
                ylo = box[v, 1]
            if box[v, 3] > yhi:
                yhi = box[v, 3]
        cmin[c] = lo
        cmax[c] = hi
        cymin[c] = ylo
        cymax[c] = yhi
    ylo = np.inf
    yhi = -np.inf
    for c in range(ncols):
        if cymin[c] < ylo:
            ylo = cymin[c]
        if cymax[c] > yhi:
            yhi = cymax[c]
    ty[0] = ylo
    ty[1] = yhi
    run = -np.inf
    for c in range(ncols):
        if cmax[c] > run:
            run = cmax[c]
        pmax[c] = run
    run = np.inf
    for c in range(ncols - 1, -1, -1):
        if cmin[c] < run:
            run = cmin[c]
        smin[c] = run


# Verlet list of the terrain's (soft bridge's) self-contact pairs: rebuilt from the current AABBs
# when a terrain point has moved more than VL_MARGIN (per axis) since the last build. Two AABBs
# that overlap now were at most 2 * VL_MARGIN apart at the build, so the list (pairs at most that
# far apart, in the column scan's visiting order) holds every pair the scan would find, in the
# same order: exactly the same contacts, without the per-update scan. 2 cm: the bridge voxels that
# share no corner are a voxel (10 cm) apart, so the list is as short as with 4 mm (288 pairs on
# sampled bodies; 300 at 3 cm) while the sagging bridge's early updates rebuild it far less often.
VL_MARGIN = 0.02


@njit(cache=True, inline="always", error_model="numpy")
def _gap_ok(box, i, j, m):
    if box[i, 0] - box[j, 2] > m or box[j, 0] - box[i, 2] > m:
        return False
    if box[i, 1] - box[j, 3] > m or box[j, 1] - box[i, 3] > m:
        return False
    return True


@njit(cache=True, inline="always", error_model="numpy")
def _corner_mask(vox, b, vi, vj):
    """Bits 0-3: corners of vi that are not corners of vj; bits 4-7: the converse."""
    mask = 0
    for k in range(4):
        p = vox[b, vi, k]
        if not (p == vox[b, vj, 0] or p == vox[b, vj, 1] or p == vox[b, vj, 2]
                or p == vox[b, vj, 3]):  # fmt: skip
            mask |= 1 << k
        p = vox[b, vj, k]
        if not (p == vox[b, vi, 0] or p == vox[b, vi, 1] or p == vox[b, vi, 2]
                or p == vox[b, vi, 3]):  # fmt: skip
            mask |= 1 << (4 + k)
    return mask


@njit(cache=True, error_model="numpy")
def _verlet_build(
    b, X, box, vox, ts, nts, t_relevant, t_col, col_start, col_len, col_vox, ncols,
    vl_ref, vl_meta, vl_pts, vl_pv, vl_pm,
):  # fmt: skip
    """Candidate pairs (ts[q], ts[r]) of every relevant terrain voxel q in `_scan_columns` order
    (columns from q's own leftward, then rightward; voxel order within a column; the same skip
    rule), with their corner masks; their number in vl_meta[b, 2]. False if the list does not
    fit (the caller then scans)."""
    m = 2.0 * VL_MARGIN + 1e-9
    cap = vl_pm.shape[1]
    n = 0
    for q in range(nts):
        if not t_relevant[b, q]:
            continue
        vi = ts[b, q]
        s0 = t_col[b, q]
        if s0 < 0:
            s0 = 0
        if s0 > ncols - 1:
            s0 = ncols - 1
        for side in range(2):
            c = s0 if side == 0 else s0 + 1
            while 0 <= c < ncols:
                for w in range(col_start[b, c], col_start[b, c] + col_len[b, c]):
                    r = col_vox[b, w]
                    if r == q or (t_relevant[b, r] and r < q):
                        continue
                    vj = ts[b, r]
                    if _gap_ok(box, vi, vj, m):
                        if n == cap:
                            vl_meta[b, 0] = 0
                            return False
                        vl_pv[b, n, 0] = vi
                        vl_pv[b, n, 1] = vj
                        vl_pm[b, n] = _corner_mask(vox, b, vi, vj)
                        n += 1
                c = c - 1 if side == 0 else c + 1
    vl_meta[b, 2] = n
    for i in range(vl_meta[b, 1]):
        p = vl_pts[b, i]
        vl_ref[b, i, 0] = X[p, 0]
        vl_ref[b, i, 1] = X[p, 1]
    vl_meta[b, 0] = 1
    return True


@njit(cache=True, error_model="numpy")
def _candidate_hits(cand, nc, vox, b, box, pos, vt, e_a, e_b, e_surf, cf, hits, nh, gp, vg, acc):
    """The scalar corner tests of the candidate pairs cand[:nc] = (vi, vj, mk, times) that
    `_resolve_pairs` recorded, in order: main vi / ref vj for the corners in mk bits 0-3, then
    the converse for bits 4-7; hits recorded in order (applied by `_apply_hits` when the buffer
    is full and by the caller after the last list). The tests read positions and AABBs only,
    which the contact passes do not change, so deferring them changes nothing. Returns nh."""
    for w in range(nc):
        vi = np.uint64(cand[w, 0])
        vj = np.uint64(cand[w, 1])
        mk = cand[w, 2]
        times = cand[w, 3]
        for side in range(2):
            if side == 0:
                mv = vi
                rv = vj
                mask = mk & 15
            else:
                mv = vj
                rv = vi
                mask = (mk >> 4) & 15
            r0 = np.uint64(vox[b, rv, 0])
            r2 = np.uint64(vox[b, rv, 2])
            for k in range(4):
                if not (mask >> k) & 1:
                    continue
                p = np.uint64(vox[b, mv, k])
                px = pos[p, 0]
                py = pos[p, 1]
                c = (pos[r2, 0] - px) * (pos[r0, 1] - py) - (pos[r2, 1] - py) * (pos[r0, 0] - px)
                if c != 0.0:
                    if px < box[rv, 0] - 1e-9 or px > box[rv, 2] + 1e-9:
                        continue
                    if py < box[rv, 1] - 1e-9 or py > box[rv, 3] + 1e-9:
                        continue
                    if not _point_in_boxel(px, py, pos, vox, b, rv):
                        continue
                if nh == hits.shape[0]:
                    _apply_hits(hits, nh, vox, b, pos, vt, e_a, e_b, e_surf, cf, gp, vg, acc)
                    nh = 0
                hits[nh, 0] = p
                hits[nh, 1] = k
                hits[nh, 2] = mv
                hits[nh, 3] = rv
                hits[nh, 4] = times
                nh += 1
    return nh


@njit(cache=True, inline="always", error_model="numpy")
def _resolve_pairs(pv, pm, n, times, box, cxy, cand, nc):
    """resolve_boxel_collisions both ways for the listed voxel pairs whose AABBs overlap, in
    list order: main pv[w, 0] / ref pv[w, 1], then the converse (`_resolve_boxels` twice).

    pm[w] bits 0-3 / 4-7: the corners of the first / second voxel that are not corners of the
    other (the corners `_resolve_boxels` tests, in its order); bit 8 marks a pair whose overlap
    counts for instability. The pairs with a candidate corner (rare) are appended to
    cand[nc:] as (vi, vj, candidate mask, times) for `_candidate_hits`. Branch-free per pair
    and without calls: a call (or a slice) in an inlined helper keeps numba's reference counts
    of its array arguments (atomic, ~100 ns per helper call), which LLVM prunes otherwise.
    Returns (nc, number of overlapping pairs with bit 8).
    """
    count = 0
    for w in range(n):
        vi = pv[w, 0]
        vj = pv[w, 1]
        # the AABB test and the corners that can pass the scalar test, in one (simd.py)
        c = pair_candidates(cxy, box, np.uint64(vi), np.uint64(vj))
        ov = 1 - (c >> 8)  # 1: the AABBs overlap
        mk = pm[w]
        count += ov & (mk >> 8)
        mk &= c & -ov  # candidate corners among those tested; none if apart
        if mk & 255:
            cand[nc, 0] = vi
            cand[nc, 1] = vj
            cand[nc, 2] = mk
            cand[nc, 3] = times
            nc += 1
    return nc, count


@njit(cache=True, inline="always", error_model="numpy")
def _terrain_pairs(
    b, box, rs, nrs, ts, ty, col_origin, col_start, col_len, col_vox, ncols, cmin, cmax, pmax,
    smin, tp, tm, cxy, cand, nc,
):  # fmt: skip
    """Robot-terrain contacts: every (robot surface voxel, terrain surface voxel) pair whose AABBs
    overlap, found by `_scan_columns`' exact column scan in its order, collected in tp and
    resolved in that order by `_resolve_pairs` (robot and terrain share no points: all corners
    tested, tm = 255), candidates appended to cand[nc:]. Returns nc."""
    n = 0
    cap = tp.shape[0]
    for q in range(nrs):
        vi = rs[b, q]
        if box[vi, 1] > ty[1] or box[vi, 3] < ty[0]:
            continue  # above (or below) every terrain voxel: no AABB can overlap
        s0 = math.floor((box[vi, 0] + box[vi, 2]) * 0.5 / VOXEL) - col_origin[b]
        x0 = box[vi, 0]
        x1 = box[vi, 2]
        y0 = box[vi, 1]
        y1 = box[vi, 3]
        if s0 < 0:
            s0 = 0
        if s0 > ncols - 1:
            s0 = ncols - 1
        for side in range(2):
            c = s0 if side == 0 else s0 + 1
            while (side == 0 and c >= 0 and pmax[c] >= x0) or (
                side == 1 and c < ncols and smin[c] <= x1
            ):
                if cmax[c] >= x0 and cmin[c] <= x1:
                    for w in range(col_start[b, c], col_start[b, c] + col_len[b, c]):
                        vj = ts[b, col_vox[b, w]]
                        if x0 > box[vj, 2] or x1 < box[vj, 0]:
                            continue
                        if y0 > box[vj, 3] or y1 < box[vj, 1]:
                            continue
                        if n == cap:
                            nc, _ = _resolve_pairs(tp, tm, n, 1, box, cxy, cand, nc)
                            n = 0
                        tp[n, 0] = vi
                        tp[n, 1] = vj
                        n += 1
                c = c - 1 if side == 0 else c + 1
    if n > 0:
        nc, _ = _resolve_pairs(tp, tm, n, 1, box, cxy, cand, nc)
    return nc


# Robot self-contact pairs: the table of every unordered pair of robot surface voxels (in the
# order of the old double loop q < r over `rs`), with the corners each side tests and whether an
# overlap counts for instability, is built once (`init_self_pairs`). A Verlet list of the pairs
# whose AABBs were at most 2 * SELF_MARGIN apart at its build is reused until some robot point
# has moved more than SELF_MARGIN (per axis) relative to robot point 0 (AABB overlap does not
# change under a common translation). Two AABBs that overlap now were at most 2 * SELF_MARGIN
# (+ rounding, far below the 1e-9 slack) apart at the build, so the list holds every pair the full
# loop finds, in the same order. NaN or inf positions fail the movement test: rebuilt each update.
SELF_MARGIN = 0.01


@njit(cache=True, error_model="numpy")
def init_self_pairs(vox, v_gx, v_gy, rs, n_rs, sp_v, sp_mask, n_sp):
    """Per robot: sp_v[b, m] = (rs[q], rs[r]) for q < r in loop order; sp_mask[b, m] bits 0-3:
    corners of the first not shared with the second, bits 4-7 the converse, bit 8: an overlap is
    evogym's non-adjacent self-collision (|dgx| >= 1.001 or |dgy| >= 1.001)."""
    for b in range(rs.shape[0]):
        m = 0
        nrs = n_rs[b]
        for q in range(nrs):
            vi = rs[b, q]
            for r in range(q + 1, nrs):
                vj = rs[b, r]
                mask = _corner_mask(vox, b, vi, vj)
                if (
                    abs(v_gx[b, vi] - v_gx[b, vj]) >= 1.001
                    or abs(v_gy[b, vi] - v_gy[b, vj]) >= 1.001
                ):
                    mask |= 1 << 8
                sp_v[b, m, 0] = vi
                sp_v[b, m, 1] = vj
                sp_mask[b, m] = mask
                m += 1
        n_sp[b] = m


@njit(cache=True, inline="always", error_model="numpy")
def _grow(out, g, box, v):
    """out[g] = the AABB of out[g] and box[v] (both (xmin, ymin, xmax, ymax))."""
    if box[v, 0] < out[g, 0] or not box[v, 0] == box[v, 0]:
        out[g, 0] = box[v, 0]
    if box[v, 1] < out[g, 1] or not box[v, 1] == box[v, 1]:
        out[g, 1] = box[v, 1]
    if box[v, 2] > out[g, 2] or not box[v, 2] == box[v, 2]:
        out[g, 2] = box[v, 2]
    if box[v, 3] > out[g, 3] or not box[v, 3] == box[v, 3]:
        out[g, 3] = box[v, 3]


@njit(cache=True, inline="always", error_model="numpy")
def _apart(a, i, c, s, j):
    """a[i] and c[s, j] do not overlap (touching overlaps; any NaN overlaps)."""
    return (
        a[i, 0] > c[s, j, 2] or a[i, 2] < c[s, j, 0] or a[i, 1] > c[s, j, 3] or a[i, 3] < c[s, j, 1]
    )


@njit(cache=True, error_model="numpy")
def _materialize(need, s_abs, P, nr, gp, X, V, PL, VT, Xs, Vs, F, cf, tab_state, lv):
    """The terrain groups in bit mask `need` join robot b's world (rows of its arrays) where the
    robot-free run has them at the start of step s_abs (terrain point j = point nr + j)."""
    for p in range(nr, P):
        g = gp[p]
        if g > 0 and (need >> g) & 1:
            j = p - nr
            X[p, 0] = tab_state[s_abs, j, 0]
            X[p, 1] = tab_state[s_abs, j, 1]
            V[p, 0] = tab_state[s_abs, j, 2]
            V[p, 1] = tab_state[s_abs, j, 3]
            VT[p, 0] = tab_state[s_abs, j, 4]
            VT[p, 1] = tab_state[s_abs, j, 5]
            PL[p, 0] = X[p, 0]
            PL[p, 1] = X[p, 1]
            Xs[p, 0] = X[p, 0]
            Xs[p, 1] = X[p, 1]
            Vs[p, 0] = V[p, 0]
            Vs[p, 1] = V[p, 1]
            F[p, 0] = 0.0
            F[p, 1] = 0.0
            cf[p, 0] = 0.0
            cf[p, 1] = 0.0
    for g in range(1, lv.shape[0]):
        if (need >> g) & 1:
            lv[g] = 1


@njit(cache=True, error_model="numpy")
def _robot_env(
    b,
    n_updates,
    pos,
    vel,
    pos_last,
    vel_true,
    goal,
    snap_pos,
    snap_vel,
    com_out,
    unstable_out,
    n_pts,
    n_robot_pts,
    fixed,
    dyn,
    n_dyn,
    e_a,
    e_b,
    e_l0,
    e_k,
    e_surf,
    n_springs,
    lo2,
    hi2,
    rlo2,
    rhi2,
    pa_ptr,
    pa_idx,
    pb_ptr,
    pb_idx,
    vox,
    v_gx,
    v_gy,
    rs,
    n_rs,
    n_surface,
    rigid,
    n_rigid,
    ts,
    n_ts,
    t_moving,
    t_relevant,
    col_start,
    col_len,
    col_vox,
    n_cols,
    col_origin,
    t_col,
    any_moving,
    boxes,
    colb,
    goal_x,
    vl_ref,
    vl_meta,
    vl_pts,
    vl_pv,
    vl_pm,
    sp_v,
    sp_mask,
    n_sp,
    sl_pv,
    sl_pm,
    sl_n,
    sl_ref,
    sl_valid,
    corners,
    t_start,
    gid,
    vgid,
    live,
    tab_state,
    tab_env,
    tab_couple,
    record,
    reruns,
):
    """Advance robot b by n_updates // 30 env steps (stopping at instability, and after the
    step whose centre of mass passes goal_x; np.inf never stops).

    boxes[b] (voxel AABBs) and colb[b] (terrain column bounds) persist between calls: the static
    terrain's entries are computed once, by `init_static`.

    Undisturbed terrain (docs/engine.md): only the groups with live[b, g] == 1 are simulated
    (g = 0 the robot, 1.. the terrain groups of `gid` / `vgid`); a group no robot has disturbed
    is where the robot-free run of the terrain (`lazy.TerrainTable`) has it at the start of
    step t_start[b] + k, tab_state[t_start[b] + k]. A group joins (from that table) before the
    step in which anything live can reach it: tab_couple (the groups a group's contacts touched
    in that step of the robot-free run) names a live one; a live AABB overlaps tab_env (its
    voxels' AABBs over the step's updates); or a live contact can push one of its points. The
    last two are found inside the step, which is then run again from its start with the group
    live: the same operations as simulating every group all along. An instability with groups
    left out runs its step again with all of them. `record` == 1 runs the robot-free terrain
    itself (live[b, 0] == 0) and writes the three tables. reruns[b] counts the steps run again.
    """
    P = n_pts[b]
    nd = n_dyn[b]
    ns = n_springs[b]
    nrs = n_rs[b]
    nts = n_ts[b]
    ncols = n_cols[b]
    nr = n_robot_pts[b]
    X = pos[b]
    Vv = vel[b]
    PL = pos_last[b]
    VT = vel_true[b]
    dy = dyn[b]
    sa = e_a[b]
    sb = e_b[b]
    L0 = e_l0[b]
    K = e_k[b]
    surf = e_surf[b]
    G = goal[b]

    gp = gid[b]
    vg = vgid[b]
    lv = live[b]
    ng1 = live.shape[1]
    robot_on = lv[0] == 1
    # the force pass's spring tables (the live springs, in spring order), padded to a multiple
    # of 4 with springs of zero force between the scratch rows P, P + 1 of Xs and F (at (0, 0)
    # and (1, 0), rest length 1, K = 0: d = 1, L = 1 + (1 - 1) * 0.006 = 1, f = 0; rows never
    # read), and the constraints' bounds of the same springs (built in the step loop)
    cap4 = max((ns + 3) // 4 * 4, 4)
    sa4 = np.empty(cap4, dtype=np.int64)
    sb4 = np.empty(cap4, dtype=np.int64)
    K4 = np.empty(cap4)
    G4 = np.empty(cap4)
    jlo2 = np.empty(cap4)
    jhi2 = np.empty(cap4)
    jl0 = np.empty(cap4)
    L = np.empty(cap4)
    ns4 = 0
    nls = 0
    dyl = np.empty(max(nd, 1), dtype=np.int64)  # the live integrated points
    ndl = 0
    active_corr = np.empty(max(ns, 1), dtype=np.int64)
    fs = np.empty((cap4, 2))
    cf = np.zeros((P, 2))
    F = np.zeros((P + 2, 2))
    Xs = np.zeros((P + 2, 2))
    Vs = np.zeros((P, 2))
    for p in range(P):
        Xs[p, 0] = X[p, 0]
        Xs[p, 1] = X[p, 1]
        Vs[p, 0] = Vv[p, 0]
        Vs[p, 1] = Vv[p, 1]
    Xs[P + 1, 0] = 1.0
    k1 = np.zeros((P, 4))
    k2 = np.zeros((P, 4))
    k3 = np.zeros((P, 4))
    box = boxes[b]
    cxy = corners[b]
    corr = np.zeros((max(ns, 1), 2))
    hits = np.empty((1024, 5), dtype=np.int64)
    tp = np.empty((256, 2), dtype=np.int64)
    tmov = np.empty(max(nts, 1), dtype=np.int64)  # the live moving terrain voxels
    ntmov = 0
    vmask = 0  # the terrain groups left out (bits)
    lmask = 0  # the live terrain groups (bits)
    acc = np.zeros(ng1 + 1, dtype=np.int64)  # `_hit_groups`; acc[ng1]: recording
    acc[ng1] = record
    gbox = np.empty((ng1, 4))  # per group: the AABB of its live voxels this update
    snap_x = np.empty((P, 2))  # the live points at the step's start (to run it again)
    snap_v = np.empty((P, 2))
    snap_t = np.empty((P, 2))
    # the columns that hold a live moving terrain voxel (their bounds change), every column's
    # y-bounds; the Verlet list's live points (the others do not move)
    lcols = np.empty(max(ncols, 1), dtype=np.int64)
    nlc = 0
    all_cols = np.arange(max(ncols, 1))
    cymin = np.empty(max(ncols, 1))
    cymax = np.empty(max(ncols, 1))
    vlx = np.empty(max(vl_pts.shape[1], 1), dtype=np.int64)
    nvlx = 0
    rebuild = True
    tm = np.full(256, 255, dtype=np.int64)
    cmin = colb[b, 0]
    cmax = colb[b, 1]
    pmax = colb[b, 2]
    smin = colb[b, 3]
    ty = colb[b, 4]
    # candidate pairs of one update (`_resolve_pairs`): at most every self pair, every
    # (robot, terrain) surface voxel pair and the whole terrain list
    cand = np.empty((n_sp[b] + nrs * nts + vl_pv.shape[1] + 1, 4), dtype=np.int64)
    # the views the update loop uses, made once (a view made in the loop costs reference counts)
    voxb = vox[b]
    rsb = rs[b]
    tsb = ts[b]
    csb = col_start[b]
    clb = col_len[b]
    cvb = col_vox[b]
    slpv = sl_pv[b]
    slref = sl_ref[b]
    slpm = sl_pm[b]
    vlpv = vl_pv[b]
    vlpm = vl_pm[b]
    fx_ = fixed[b]
    lo2b = lo2[b]
    hi2b = hi2[b]

    n_steps = n_updates // UPDATES_PER_STEP
    step = 0
    while step < n_steps:
        if rebuild:
            # the live lists: springs with a live integrated endpoint, live integrated points,
            # live moving terrain voxels; the voxels left out get empty AABBs (no overlap)
            vmask = 0
            lmask = 0
            for g in range(1, ng1):
                if lv[g] == 1:
                    lmask |= 1 << g
                else:
                    vmask |= 1 << g
            nls = 0
            for s in range(ns):
                ga = gp[sa[s]]
                gb = gp[sb[s]]
                if (ga >= 0 and lv[ga] == 1) or (gb >= 0 and lv[gb] == 1):
                    sa4[nls] = sa[s]
                    sb4[nls] = sb[s]
                    K4[nls] = K[s]
                    G4[nls] = G[s]
                    jlo2[nls] = lo2b[s]
                    jhi2[nls] = hi2b[s]
                    jl0[nls] = L0[s]
                    nls += 1
            ns4 = max((nls + 3) // 4 * 4, 4)
            for s in range(nls, ns4):
                sa4[s] = P
                sb4[s] = P + 1
                K4[s] = 0.0
                G4[s] = 1.0
            ndl = 0
            for i in range(nd):
                if lv[gp[dy[i]]] == 1:
                    dyl[ndl] = dy[i]
                    ndl += 1
            # (and mark the columns that hold one of the live ones: lcols[c] = 1)
            for c in range(ncols):
                lcols[c] = 0
            ntmov = 0
            for q in range(nts):
                if t_moving[b, q]:
                    v = ts[b, q]
                    if lv[vg[v]] == 1:
                        tmov[ntmov] = v
                        ntmov += 1
                        lcols[t_col[b, q]] = 1
                    else:
                        box[v, 0] = np.inf
                        box[v, 1] = np.inf
                        box[v, 2] = -np.inf
                        box[v, 3] = -np.inf
            nlc = 0
            if any_moving[b]:
                for c in range(ncols):
                    if lcols[c] == 1:
                        lcols[nlc] = c
                        nlc += 1
                # every column once, from the AABBs as they stand
                _column_bounds(
                    box, tsb, csb, clb, cvb, ncols, all_cols, ncols, cymin, cymax,
                    cmin, cmax, pmax, smin, ty,
                )  # fmt: skip
            nvlx = 0
            for i0 in range(vl_meta[b, 1]):
                if lv[gp[vl_pts[b, i0]]] == 1:
                    vlx[nvlx] = i0
                    nvlx += 1
            rebuild = False
        s_abs = t_start[b] + step
        if vmask != 0:
            # a group that touched a live one in this step of the robot-free run joins now
            need = 0
            for g in range(1, ng1):
                if (vmask >> g) & 1 and tab_couple[s_abs, g] & lmask:
                    need |= 1 << g
            if need != 0:
                _materialize(need, s_abs, P, nr, gp, X, Vv, PL, VT, Xs, Vs, F, cf, tab_state, lv)
                vl_meta[b, 0] = 0
                rebuild = True
                continue
            for i in range(ndl):
                p = dyl[i]
                snap_x[p, 0] = X[p, 0]
                snap_x[p, 1] = X[p, 1]
                snap_v[p, 0] = Vv[p, 0]
                snap_v[p, 1] = Vv[p, 1]
                snap_t[p, 0] = VT[p, 0]
                snap_t[p, 1] = VT[p, 1]
        if record == 1:
            for p in range(nr, P):
                j = p - nr
                tab_state[s_abs, j, 0] = X[p, 0]
                tab_state[s_abs, j, 1] = X[p, 1]
                tab_state[s_abs, j, 2] = Vv[p, 0]
                tab_state[s_abs, j, 3] = Vv[p, 1]
                tab_state[s_abs, j, 4] = VT[p, 0]
                tab_state[s_abs, j, 5] = VT[p, 1]
            for g in range(ng1):
                tab_env[s_abs, g, 0] = np.inf
                tab_env[s_abs, g, 1] = np.inf
                tab_env[s_abs, g, 2] = -np.inf
                tab_env[s_abs, g, 3] = -np.inf
                tab_couple[s_abs, g] = 0
        need = 0
        for _update in range(UPDATES_PER_STEP):
            # ---- resolve_collisions: AABBs, then contact forces from pos and vel_true
            if robot_on:
                _aabbs(X, voxb, rsb, nrs, box, cxy)
            if any_moving[b]:
                _aabbs(X, voxb, tmov, ntmov, box, cxy)
                _column_bounds(
                    box, tsb, csb, clb, cvb, ncols, lcols, nlc, cymin, cymax,
                    cmin, cmax, pmax, smin, ty,
                )  # fmt: skip
            if vmask != 0 or record == 1:
                # each group's AABB of its live voxels (the robot's: its surface voxels)
                for g in range(ng1):
                    gbox[g, 0] = np.inf
                    gbox[g, 1] = np.inf
                    gbox[g, 2] = -np.inf
                    gbox[g, 3] = -np.inf
                if robot_on:
                    for q in range(nrs):
                        _grow(gbox, 0, box, rsb[q])
                for q in range(ntmov):
                    _grow(gbox, vg[tmov[q]], box, tmov[q])
                if record == 1:
                    for g in range(1, ng1):
                        _grow(tab_env[s_abs], g, gbox, g)
                else:
                    for g in range(ng1):
                        if lv[g] == 1:
                            for h in range(1, ng1):
                                if (vmask >> h) & 1 and not _apart(gbox, g, tab_env, s_abs, h):
                                    need |= 1 << h
                    if need != 0:
                        break
            acc[0] = 0
            # cf rows of integrated points are 0 here (zeros, then each update's stage 3); the
            # other rows are scratch (never read). The pair passes record the pairs with a
            # candidate corner (rare) in cand, in order; `_candidate_hits` tests them after the
            # last list and records the hits, `_apply_hits` resolves them in that order.
            nh = 0
            ncand = 0
            # robot self-contacts: each unordered overlapping pair is visited twice by evogym's
            # tree traversal, each visit testing both directions -> every force counted twice.
            # The same pass counts evogym's instability test (is_any_robot_self_colliding):
            # ordered pairs of overlapping surface voxels that are not grid neighbours.
            # Pairs from the Verlet list (every pair the full q < r loop finds, in its order).
            # the Verlet list of robot b's self pairs, rebuilt if a robot point moved too far
            # (see above; written out here: as a helper it kept reference counts)
            count = 0
            if robot_on and sl_valid[b] == 1:
                sl_tx = X[0, 0] - sl_ref[b, 0, 0]
                sl_ty = X[0, 1] - sl_ref[b, 0, 1]
                for i0 in range(0, nr - nr % 2, 2):  # two points at a time (simd.py)
                    if moved2(X, slref, sl_tx, sl_ty, i0, SELF_MARGIN):
                        sl_valid[b] = 0
                        break
                for i0 in range(nr - nr % 2, nr):
                    si = np.uint64(i0)
                    sdx = (X[si, 0] - sl_ref[b, si, 0]) - sl_tx
                    sdy = (X[si, 1] - sl_ref[b, si, 1]) - sl_ty
                    if not (abs(sdx) <= SELF_MARGIN and abs(sdy) <= SELF_MARGIN):
                        sl_valid[b] = 0
            if robot_on and sl_valid[b] == 0:
                sg = 2.0 * SELF_MARGIN + 1e-9
                sn = 0
                for sm in range(n_sp[b]):
                    svi = sp_v[b, sm, 0]  # _gap_ok written out
                    svj = sp_v[b, sm, 1]
                    if not (
                        box[svi, 0] - box[svj, 2] > sg
                        or box[svj, 0] - box[svi, 2] > sg
                        or box[svi, 1] - box[svj, 3] > sg
                        or box[svj, 1] - box[svi, 3] > sg
                    ):
                        sl_pv[b, sn, 0] = svi
                        sl_pv[b, sn, 1] = svj
                        sl_pm[b, sn] = sp_mask[b, sm]
                        sn += 1
                sl_n[b] = sn
                for i0 in range(nr):
                    sl_ref[b, i0, 0] = X[i0, 0]
                    sl_ref[b, i0, 1] = X[i0, 1]
                sl_valid[b] = 1
            if robot_on:
                ncand, cnt = _resolve_pairs(slpv, slpm, sl_n[b], 2, box, cxy, cand, ncand)
                count = 2 * cnt
            # robot-terrain: column broadphase, exact (same AABB test as evogym)
            if robot_on and ncols > 0:
                ncand = _terrain_pairs(
                    b, box, rs, nrs, ts, ty, col_origin, col_start, col_len, col_vox, ncols,
                    cmin, cmax, pmax, smin, tp, tm, cxy, cand, ncand,
                )  # fmt: skip
            # terrain self-contacts that can move an integrated point (doubled, as the robot's)
            if any_moving[b]:
                # the candidate list valid for this update? Rebuilt if a point moved too far
                # (written out here: as an inlined helper around the build call, its array
                # arguments kept reference counts)
                if vl_meta[b, 0] == 1:
                    for k0 in range(nvlx):  # the live points: the others do not move
                        vi0 = np.uint64(vlx[k0])
                        vp0 = np.uint64(vl_pts[b, vi0])
                        if (
                            abs(X[vp0, 0] - vl_ref[b, vi0, 0]) > VL_MARGIN
                            or abs(X[vp0, 1] - vl_ref[b, vi0, 1]) > VL_MARGIN
                        ):
                            vl_meta[b, 0] = 0
                            break
                vl_ok = vl_meta[b, 0] == 1
                if not vl_ok:
                    vl_ok = _verlet_build(
                        b, X, box, vox, ts, nts, t_relevant, t_col, col_start, col_len, col_vox,
                        ncols, vl_ref, vl_meta, vl_pts, vl_pv, vl_pm,
                    )  # fmt: skip
                if vl_ok:
                    # the candidate list holds every pair the column scan can find, in its order
                    ncand, _ = _resolve_pairs(vlpv, vlpm, vl_meta[b, 2], 2, box, cxy, cand, ncand)
                else:
                    # the column scan records hits directly: the earlier lists' first
                    nh = _candidate_hits(
                        cand, ncand, vox, b, box, X, VT, sa, sb, surf, cf, hits, nh, gp, vg, acc
                    )
                    ncand = 0
                    for q in range(nts):
                        if t_relevant[b, q]:
                            nh = _scan_columns(
                                ts[b, q],
                                q,
                                t_col[b, q],
                                b,
                                box,
                                vox,
                                ts,
                                t_relevant,
                                col_start,
                                col_len,
                                col_vox,
                                ncols,
                                cmin,
                                cmax,
                                pmax,
                                smin,
                                X,
                                VT,
                                sa,
                                sb,
                                surf,
                                cf,
                                2,
                                hits,
                                nh,
                                gp,
                                vg,
                                acc,
                            )

            if ncand > 0:
                nh = _candidate_hits(
                    cand, ncand, vox, b, box, X, VT, sa, sb, surf, cf, hits, nh, gp, vg, acc
                )
            if nh > 0:
                _apply_hits(hits, nh, vox, b, X, VT, sa, sb, surf, cf, gp, vg, acc)
            if acc[0] & vmask:  # a live contact pushed a point of a group left out
                need |= acc[0] & vmask
                break
            if record == 1:
                for g in range(1, ng1):
                    tab_couple[s_abs, g] |= acc[g]
                    acc[g] = 0

            # ---- update_actuators (rest lengths toward the goals): in RK4 stage 1's spring loop
            # ---- step_rk4 (contacts frozen; fixed points move inside the stages). The stage
            # state (Xs, Vs) of integrated points is (X, Vv) here: copied at the start, then
            # left so by the last update's stage 3 and `update_true_vel` (Xs = X).
            # four stages written out: constant stages, no array chosen per stage (which
            # costs reference counts)
            _slope(
                Xs, Vs, F, fs, cf, dyl, ndl, sa4, sb4, L, K4, ns4, G4, 0, X, Vv, k1, k2, k3, k1, fx_
            )
            _slope(
                Xs, Vs, F, fs, cf, dyl, ndl, sa4, sb4, L, K4, ns4, G4, 1, X, Vv, k1, k2, k3, k2, fx_
            )
            _slope(
                Xs, Vs, F, fs, cf, dyl, ndl, sa4, sb4, L, K4, ns4, G4, 2, X, Vv, k1, k2, k3, k3, fx_
            )
            _slope(
                Xs, Vs, F, fs, cf, dyl, ndl, sa4, sb4, L, K4, ns4, G4, 3, X, Vv, k1, k2, k3, k3, fx_
            )

            # ---- resolve_edge_constraints: Jacobi +-25 % on all springs, then rigid +-3 %
            # (exact shortcut: d^2 well inside the band cannot give a stress past a threshold;
            # zero corrections are skipped, x - 0.0 == x)
            nc = 0
            for s0 in range(0, nls, 4):
                # four springs' d^2 band test at a time (simd.py); the rest as before
                outside = 15
                if s0 + 4 <= nls:
                    outside = outside_band4(X, sa4, sb4, jlo2, jhi2, s0)
                if outside == 0:
                    continue
                for s in range(s0, min(s0 + 4, nls)):
                    if not (outside >> (s - s0)) & 1:
                        continue
                    a = np.uint64(sa4[s])
                    c = np.uint64(sb4[s])
                    qx = X[a, 0] - X[c, 0]
                    qy = X[a, 1] - X[c, 1]
                    d2 = qx * qx + qy * qy
                    if d2 > jlo2[s] and d2 < jhi2[s]:
                        continue
                    d = math.sqrt(d2)
                    stress = d / jl0[s]
                    if stress > OVER:
                        m = (d - jl0[s] * OVER) / (d * 2)
                        corr[s, 0] = (qx * m + 0.0) * 0.8
                        corr[s, 1] = (qy * m + 0.0) * 0.8
                    elif stress < UNDER:
                        m = (d - jl0[s] * UNDER) / (d * 2)
                        corr[s, 0] = (0.0 + qx * m) * 0.8
                        corr[s, 1] = (0.0 + qy * m) * 0.8
                    else:
                        continue
                    active_corr[nc] = s
                    nc += 1
            for j in range(nc):
                s = active_corr[j]
                a = sa4[s]
                if not fx_[a]:
                    X[a, 0] -= corr[s, 0]
                    X[a, 1] -= corr[s, 1]
            for j in range(nc):
                s = active_corr[j]
                c = sb4[s]
                if not fx_[c]:
                    X[c, 0] += corr[s, 0]
                    X[c, 1] += corr[s, 1]
            for q in range(n_rigid[b] if robot_on else 0):
                v = np.uint64(rigid[b, q])
                for j in range(4):
                    s = np.uint64(vox[b, v, 4 + j])
                    a = np.uint64(sa[s])
                    c = np.uint64(sb[s])
                    qx = X[a, 0] - X[c, 0]
                    qy = X[a, 1] - X[c, 1]
                    d2 = qx * qx + qy * qy
                    if d2 > rlo2[b, s] and d2 < rhi2[b, s]:
                        continue
                    d = math.sqrt(d2)
                    stress = d / L0[s]
                    if not (stress < OVER_RIGID):
                        m = (d - L0[s] * OVER_RIGID) / (d * 2)
                        cx = (qx * m + 0.0) * 0.5
                        cy = (qy * m + 0.0) * 0.5
                    elif not (stress > UNDER_RIGID):
                        m = (d - L0[s] * UNDER_RIGID) / (d * 2)
                        cx = (0.0 + qx * m) * 0.5
                        cy = (0.0 + qy * m) * 0.5
                    else:
                        continue
                    X[a, 0] -= cx
                    X[a, 1] -= cy
                    X[c, 0] += cx
                    X[c, 1] += cy

            # ---- update_true_vel, on the live integrated points (the robot's, 0 .. nr - 1, two
            # at a time (simd.py); the static points never move: their VT stays 0.0)
            hr = nr if robot_on else 0
            for p in range(0, hr - hr % 2, 2):
                true_vel2(X, PL, VT, Xs, p, DT)
            for i in range(ndl):
                p = dyl[i]
                if p < hr - hr % 2:
                    continue
                VT[p, 0] = (X[p, 0] - PL[p, 0]) / DT
                VT[p, 1] = (X[p, 1] - PL[p, 1]) / DT
                PL[p, 0] = X[p, 0]
                PL[p, 1] = X[p, 1]
                Xs[p, 0] = X[p, 0]
                Xs[p, 1] = X[p, 1]

            # ---- is_any_robot_self_colliding: stop at once, no snapshot
            if robot_on and count * 1.0 > n_surface[b]:
                if vmask != 0:  # the step again with every group: the state evogym leaves
                    need = vmask
                    break
                unstable_out[b] = True
                return step
        if need != 0:
            # a group left out is reached in this step: run it again from its start with it
            for i in range(ndl):
                p = dyl[i]
                X[p, 0] = snap_x[p, 0]
                X[p, 1] = snap_x[p, 1]
                Vv[p, 0] = snap_v[p, 0]
                Vv[p, 1] = snap_v[p, 1]
                VT[p, 0] = snap_t[p, 0]
                VT[p, 1] = snap_t[p, 1]
                PL[p, 0] = X[p, 0]
                PL[p, 1] = X[p, 1]
                Xs[p, 0] = X[p, 0]
                Xs[p, 1] = X[p, 1]
                Vs[p, 0] = Vv[p, 0]
                Vs[p, 1] = Vv[p, 1]
            for p in range(P):
                cf[p, 0] = 0.0
                cf[p, 1] = 0.0
            _materialize(need, s_abs, P, nr, gp, X, Vv, PL, VT, Xs, Vs, F, cf, tab_state, lv)
            vl_meta[b, 0] = 0
            reruns[b] += 1
            rebuild = True
            continue
        # ---- Sim::step end: snapshot
        for i in range(nr):
            snap_pos[b, i, 0] = X[i, 0]
            snap_pos[b, i, 1] = X[i, 1]
            snap_vel[b, i, 0] = Vv[i, 0]
            snap_vel[b, i, 1] = Vv[i, 1]
        sx = 0.0
        for i in range(nr):
            sx += (X[i, 0] / VOXEL) * VOXEL
        com_out[b, step] = sx / nr
        step += 1
        if com_out[b, step - 1] > goal_x:
            return step
    return n_steps


@njit(cache=True, inline="always", error_model="numpy")
def _scan_columns(
    vi,
    q,
    s0,
    b,
    box,
    vox,
    ts,
    t_relevant,
    col_start,
    col_len,
    col_vox,
    ncols,
    cmin,
    cmax,
    pmax,
    smin,
    X,
    VT,
    sa,
    sb,
    surf,
    cf,
    times,
    hits,
    nh,
    gp,
    vg,
    acc,
):
    """Contacts of voxel vi with the terrain surface voxels whose AABBs overlap its own.

    Columns are scanned outward from s0 and the scan stops where the running column bounds
    prove that no further column can overlap, so exactly evogym's leaf pairs are found.
    q >= 0: vi is terrain voxel q itself (terrain self-contact, skip q and pairs done from the
    other side); q < 0: vi is a robot voxel.
    """
    x0 = box[vi, 0]
    x1 = box[vi, 2]
    if s0 < 0:
        s0 = 0
    if s0 > ncols - 1:
        s0 = ncols - 1
    c = s0
    while c >= 0 and pmax[c] >= x0:
        if cmax[c] >= x0 and cmin[c] <= x1:
            nh = _column_pairs(
                c,
                vi,
                q,
                b,
                box,
                vox,
                ts,
                t_relevant,
                col_start,
                col_len,
                col_vox,
                X,
                VT,
                sa,
                sb,
                surf,
                cf,
                times,
                hits,
                nh,
                gp,
                vg,
                acc,
            )
        c -= 1
    c = s0 + 1
    while c < ncols and smin[c] <= x1:
        if cmax[c] >= x0 and cmin[c] <= x1:
            nh = _column_pairs(
                c,
                vi,
                q,
                b,
                box,
                vox,
                ts,
                t_relevant,
                col_start,
                col_len,
                col_vox,
                X,
                VT,
                sa,
                sb,
                surf,
                cf,
                times,
                hits,
                nh,
                gp,
                vg,
                acc,
            )
        c += 1
    return nh


@njit(cache=True, inline="always", error_model="numpy")
def _column_pairs(
    c,
    vi,
    q,
    b,
    box,
    vox,
    ts,
    t_relevant,
    col_start,
    col_len,
    col_vox,
    X,
    VT,
    sa,
    sb,
    surf,
    cf,
    times,
    hits,
    nh,
    gp,
    vg,
    acc,
):
    for w in range(col_start[b, c], col_start[b, c] + col_len[b, c]):
        r = col_vox[b, w]
        if q >= 0 and (r == q or (t_relevant[b, r] and r < q)):
            continue
        vj = ts[b, r]
        if _overlap(box, vi, vj):
            nh = _resolve_boxels(
                vox, b, vi, vj, box, X, VT, sa, sb, surf, cf, times, hits, nh, gp, vg, acc
            )
            nh = _resolve_boxels(
                vox, b, vj, vi, box, X, VT, sa, sb, surf, cf, times, hits, nh, gp, vg, acc
            )
    return nh


@njit(cache=True, parallel=True, error_model="numpy")
def step_batch(
    active,
    n_updates,
    pos,
    vel,
    pos_last,
    vel_true,
    goal,
    snap_pos,
    snap_vel,
    com_out,
    unstable_out,
    steps_done,
    n_pts,
    n_robot_pts,
    fixed,
    dyn,
    n_dyn,
    e_a,
    e_b,
    e_l0,
    e_k,
    e_surf,
    n_springs,
    lo2,
    hi2,
    rlo2,
    rhi2,
    pa_ptr,
    pa_idx,
    pb_ptr,
    pb_idx,
    vox,
    v_gx,
    v_gy,
    rs,
    n_rs,
    n_surface,
    rigid,
    n_rigid,
    ts,
    n_ts,
    t_moving,
    t_relevant,
    col_start,
    col_len,
    col_vox,
    n_cols,
    col_origin,
    t_col,
    any_moving,
    boxes,
    colb,
    goal_x,
    vl_ref,
    vl_meta,
    vl_pts,
    vl_pv,
    vl_pm,
    sp_v,
    sp_mask,
    n_sp,
    sl_pv,
    sl_pm,
    sl_n,
    sl_ref,
    sl_valid,
    corners,
    robot_ticks,
    t_start,
    gid,
    vgid,
    live,
    tab_state,
    tab_env,
    tab_couple,
    record,
    reruns,
):
    """Advance the robots listed in `active` by n_updates / 30 env steps each, in parallel
    (a robot stops at instability and after the step that takes its COM past goal_x).

    robot_ticks[b]: time-stamp counter ticks robot b took in this call (`simd.ticks`; 0 where
    the CPU has no readable counter), to tell the machine's share of a 2-thread figure from
    ours; nothing is computed from it.
    """
    for j in prange(active.shape[0]):
        b = active[j]
        t0 = ticks()
        steps_done[b] = _robot_env(
            b,
            n_updates,
            pos,
            vel,
            pos_last,
            vel_true,
            goal,
            snap_pos,
            snap_vel,
            com_out,
            unstable_out,
            n_pts,
            n_robot_pts,
            fixed,
            dyn,
            n_dyn,
            e_a,
            e_b,
            e_l0,
            e_k,
            e_surf,
            n_springs,
            lo2,
            hi2,
            rlo2,
            rhi2,
            pa_ptr,
            pa_idx,
            pb_ptr,
            pb_idx,
            vox,
            v_gx,
            v_gy,
            rs,
            n_rs,
            n_surface,
            rigid,
            n_rigid,
            ts,
            n_ts,
            t_moving,
            t_relevant,
            col_start,
            col_len,
            col_vox,
            n_cols,
            col_origin,
            t_col,
            any_moving,
            boxes,
            colb,
            goal_x,
            vl_ref,
            vl_meta,
            vl_pts,
            vl_pv,
            vl_pm,
            sp_v,
            sp_mask,
            n_sp,
            sl_pv,
            sl_pm,
            sl_n,
            sl_ref,
            sl_valid,
            corners,
            t_start,
            gid,
            vgid,
            live,
            tab_state,
            tab_env,
            tab_couple,
            record,
            reruns,
        )
        robot_ticks[b] = ticks() - t0


@njit(cache=True, error_model="numpy")
def init_static(pos, vox, ts, n_ts, col_start, col_len, col_vox, n_cols, boxes, corners, colb):
    """Terrain voxel AABBs, corner table rows and column bounds from the current positions
    (after reset)."""
    for b in range(pos.shape[0]):
        _aabbs(pos[b], vox[b], ts[b], n_ts[b], boxes[b], corners[b])
        nc = n_cols[b]
        _column_bounds(
            boxes[b], ts[b], col_start[b], col_len[b], col_vox[b], nc, np.arange(max(nc, 1)), nc,
            np.empty(max(nc, 1)), np.empty(max(nc, 1)), colb[b, 0], colb[b, 1], colb[b, 2],
            colb[b, 3], colb[b, 4],
        )  # fmt: skip


def drop_stale_cache(cache_dirs, digest: str) -> bool:
    """Delete this module's cached kernels in `cache_dirs` unless they were compiled with the
    simd.py whose sha256 is `digest`; True if anything was dropped.

    numba keys a disk cache on the contents of the file that defines the kernel (kernels.py)
    alone, but simd.py's intrinsics are compiled into the kernels: after an edit or an upgrade
    that changes simd.py only, numba would load kernels built from the old simd.py. A stamp file
    beside the cache records the simd.py they were built from. Unwritable folders are left alone
    (numba then compiles in memory or uses its own user-wide folder, covered by the same call).
    """
    from pathlib import Path

    dropped = False
    for folder in {Path(d) for d in cache_dirs}:
        stamp = folder / "kernels.simd-sha256"
        try:
            if stamp.read_text() == digest:
                continue
        except OSError:
            pass
        try:
            for f in folder.glob("kernels.*.nb[ci]"):
                f.unlink(missing_ok=True)
                dropped = True
            folder.mkdir(parents=True, exist_ok=True)
            tmp = folder / f"kernels.simd-sha256.{os.getpid()}"
            tmp.write_text(digest)
            os.replace(tmp, stamp)
        except OSError:
            pass
    return dropped


def _cache_dirs() -> list[str]:
    out = []
    for obj in list(globals().values()):
        cache = getattr(obj, "_cache", None)
        path = getattr(cache, "_cache_path", None)
        if path:
            out.append(path)
    return out


def _simd_digest() -> str:
    import hashlib
    from pathlib import Path

    return hashlib.sha256((Path(__file__).with_name("simd.py")).read_bytes()).hexdigest()


# Before any kernel is first called (numba loads its cache at the first call).
drop_stale_cache(_cache_dirs(), _simd_digest())
