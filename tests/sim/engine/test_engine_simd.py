"""The vector intrinsics of `sim.engine.simd` give the scalar kernel code's results bit for bit.

Each intrinsic is compared with the scalar loop it replaced (copied here from the kernel before
the change) on random inputs with repeated endpoints (consecutive springs sharing a point, as in
evogym's order), a spring count that is not a multiple of 4, and special values (zero-length
springs: 0 / 0, NaN and inf positions). Whole trajectories are pinned in test_engine_fast.py.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from numba import njit

from morphdistill.sim.engine import kernels
from morphdistill.sim.engine.simd import (
    CONVERGENCE,
    add_pair,
    moved2,
    outside_band4,
    pair_candidates,
    springs4,
    springs4_rest,
    true_vel2,
    voxel_aabb,
)

DRAG, GRAV, DT = kernels.VISCOUS_DRAG, kernels.GRAVITY, kernels.DT
HALF, FULL, COMBINE = kernels._point_half, kernels._point_full, kernels._point_combine


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit for bit, except that any NaN equals any NaN: which operand's NaN payload an
    operation propagates is not fixed by IEEE 754 and LLVM commutes additions and products
    freely, so NaN bits are not reproducible between two compilations of the same scalar code."""
    if a.shape != b.shape or a.dtype != b.dtype:
        return False
    if a.dtype.kind != "f":
        return a.tobytes() == b.tobytes()
    na, nb = np.isnan(a), np.isnan(b)
    return bool(np.array_equal(na, nb) and a[~na].tobytes() == b[~nb].tobytes())


@njit(cache=False, error_model="numpy")
def _springs_a(X, F, fs, sa, sb, L, K, G, lo, hi, rest):
    """The scalar spring loop (before simd), springs lo .. hi - 1: F[a] -= f in spring order."""
    for s in range(lo, hi):
        a = sa[s]
        b = sb[s]
        vx = X[a, 0] - X[b, 0]
        vy = X[a, 1] - X[b, 1]
        d = math.sqrt(vx * vx + vy * vy)
        if rest:
            L[s] = d + (G[s] - d) * 0.006
        m = (d - L[s]) * K[s] / d
        fx = vx * m
        fy = vy * m
        fs[s, 0] = fx
        fs[s, 1] = fy
        F[a, 0] -= fx
        F[a, 1] -= fy


@njit(cache=False, error_model="numpy")
def _springs_scalar(X, F, fs, sa, sb, L, K, G, ns, rest):
    _springs_a(X, F, fs, sa, sb, L, K, G, 0, ns, rest)
    for s in range(ns):
        b = sb[s]
        F[b, 0] += fs[s, 0]
        F[b, 1] += fs[s, 1]


@njit(cache=False, error_model="numpy")
def _springs_vector(X, F, fs, sa, sb, L, K, G, ns, rest):
    n4 = ns - ns % 4
    for s in range(0, n4, 4):
        if rest:
            springs4_rest(X, F, fs, sa, sb, L, K, G, s)
        else:
            springs4(X, F, fs, sa, sb, L, K, G, s)
    _springs_a(X, F, fs, sa, sb, L, K, G, n4, ns, rest)  # the last ns % 4 springs, scalar
    for s in range(ns):
        add_pair(F, fs, sb, s)


def _points(rng: np.random.Generator, n: int, special: bool) -> np.ndarray:
    X = rng.normal(0.0, 0.3, (n, 2))
    X[rng.random(n) < 0.2] = 0.0  # zero-length springs between coinciding points
    if special:
        X[3] = np.nan
        X[5, 0] = np.inf
        X[6, 1] = -0.0
    return X


def _springs(rng: np.random.Generator, n_pts: int, ns: int) -> tuple[np.ndarray, np.ndarray]:
    sa = rng.integers(0, n_pts, ns)
    sb = rng.integers(0, n_pts, ns)
    # runs sharing an endpoint in consecutive springs (the scatter's store-to-load chains)
    sa[1::3] = sa[0::3][: len(sa[1::3])]
    sb[2::5] = sa[2::5]
    return sa.astype(np.int64), sb.astype(np.int64)


@pytest.mark.parametrize("ns", [1, 4, 7, 97, 650])
@pytest.mark.parametrize("rest", [False, True])
@pytest.mark.parametrize("special", [False, True])
def test_springs_match_scalar(ns: int, rest: bool, special: bool) -> None:
    rng = np.random.default_rng(ns + 10 * rest + 100 * special)
    n_pts = max(12, ns // 3)
    X = _points(rng, n_pts, special)
    sa, sb = _springs(rng, n_pts, ns)
    L0 = rng.uniform(0.05, 0.15, ns)
    K = rng.uniform(1e4, 3e5, ns)
    G = rng.uniform(0.05, 0.15, ns)
    out = []
    for fn in (_springs_scalar, _springs_vector):
        F = np.zeros((n_pts, 2))
        F[::4] = -0.0
        fs = np.zeros((ns, 2))
        L = L0.copy()
        fn(X, F, fs, sa, sb, L, K, G, ns, rest)
        out.append((F, fs, L))
    for a, b in zip(*out, strict=True):
        assert _same(a, b)


@njit(cache=False, error_model="numpy")
def _band_both(X, sa, sb, lo2, hi2, ns, out):
    for s0 in range(0, ns - ns % 4, 4):
        m = outside_band4(X, sa, sb, lo2, hi2, s0)
        for j in range(4):
            s = s0 + j
            qx = X[sa[s], 0] - X[sb[s], 0]
            qy = X[sa[s], 1] - X[sb[s], 1]
            d2 = qx * qx + qy * qy
            inside = d2 > lo2[s] and d2 < hi2[s]
            out[s, 0] = (m >> j) & 1
            out[s, 1] = not inside


def test_outside_band_matches_scalar() -> None:
    rng = np.random.default_rng(1)
    n_pts, ns = 40, 400
    X = _points(rng, n_pts, special=True)
    sa, sb = _springs(rng, n_pts, ns)
    with np.errstate(invalid="ignore"):
        q = X[sa] - X[sb]
        d2 = q[:, 0] * q[:, 0] + q[:, 1] * q[:, 1]
    lo2 = d2 * rng.choice([0.5, 1.0, 1.5], ns)  # equal bounds: the boundary is outside
    hi2 = d2 * rng.choice([0.9, 1.0, 2.0], ns)
    out = np.zeros((ns, 2), dtype=np.int64)
    _band_both(X, sa, sb, lo2, hi2, ns, out)
    assert np.array_equal(out[:, 0], out[:, 1])
    assert 0 < out[:, 0].sum() < ns


@njit(cache=False, error_model="numpy")
def _stage_scalar(X, V, F, cf, X0, V0, kc, k1, k2, k3, fixed, n, stage):
    for p in range(n):
        fx = F[p, 0] + V[p, 0] * (-DRAG)
        fy = F[p, 1] + V[p, 1] * (-DRAG)
        F[p, 0] = 0.0  # the kernel resets F for the next stage
        F[p, 1] = 0.0
        fy = fy + 1.0 * (-GRAV)
        fx = fx + cf[p, 0]
        fy = fy + cf[p, 1]
        fx = fx / 1.0
        fy = fy / 1.0
        if stage == 3:
            cf[p, 0] = 0.0  # stage 3 leaves the next update's start: cf = 0, (X, V) = (X0, V0)
            cf[p, 1] = 0.0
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


@njit(cache=False, error_model="numpy")
def _stage_vector(X, V, F, cf, X0, V0, kc, k1, k2, k3, fixed, n, stage):
    for p in range(n):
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
                COMBINE(X, V, F, cf, X0, V0, kc, k1, k2, k3, p)
        elif stage == 2:
            FULL(X, V, F, cf, X0, V0, kc, k1, k2, k3, p)
        else:
            HALF(X, V, F, cf, X0, V0, kc, k1, k2, k3, p)


@pytest.mark.parametrize("stage", [0, 1, 2, 3])
def test_point_stages_match_scalar(stage: int) -> None:
    rng = np.random.default_rng(stage)
    n = 64
    arrays = [rng.normal(0, 10.0, (n, 2)) for _ in range(6)] + [
        rng.normal(0, 1e-3, (n, 4)) for _ in range(4)
    ]
    arrays[2][:8] = 0.0  # F = 0 and V = 0: signed zeros through the sums
    arrays[2][8:16] = -0.0
    arrays[1][:16] = -0.0
    arrays[3][:16] = -0.0
    arrays[0][20] = np.nan
    fixed = rng.random(n) < 0.3
    out = []
    for fn in (_stage_scalar, _stage_vector):
        arr = [a.copy() for a in arrays]
        fn(*arr, fixed, n, stage)
        out.append(arr)
    for a, b in zip(*out, strict=True):
        assert _same(a, b)


@njit(cache=False, error_model="numpy")
def _true_vel_scalar(X, PL, VT, Xs, lo, hi):
    """The scalar true-velocity loop (before simd) over points lo .. hi - 1."""
    for p in range(lo, hi):
        VT[p, 0] = (X[p, 0] - PL[p, 0]) / DT
        VT[p, 1] = (X[p, 1] - PL[p, 1]) / DT
        PL[p, 0] = X[p, 0]
        PL[p, 1] = X[p, 1]
        Xs[p, 0] = X[p, 0]
        Xs[p, 1] = X[p, 1]


@njit(cache=False, error_model="numpy")
def _true_vel_both(X, PL, VT, Xs, PL2, VT2, Xs2, n):
    for p in range(0, n - n % 2, 2):
        true_vel2(X, PL, VT, Xs, p, DT)
    _true_vel_scalar(X, PL, VT, Xs, n - n % 2, n)
    _true_vel_scalar(X, PL2, VT2, Xs2, 0, n)


def test_true_velocity_matches_scalar() -> None:
    rng = np.random.default_rng(2)
    n = 37
    X = rng.normal(size=(n, 2))
    PL = X + rng.normal(0, 1e-4, (n, 2))
    PL[:5] = X[:5]  # static points: 0.0
    X[7] = np.inf
    PL2 = PL.copy()
    VT, VT2, Xs, Xs2 = (np.zeros((n, 2)) for _ in range(4))
    _true_vel_both(X, PL, VT, Xs, PL2, VT2, Xs2, n)
    assert _same(VT, VT2) and _same(PL, PL2) and _same(Xs, Xs2)


@njit(cache=False, error_model="numpy")
def _candidates(cxy, box, pairs, out):
    for w in range(pairs.shape[0]):
        out[w] = pair_candidates(cxy, box, pairs[w, 0], pairs[w, 1])


def _scalar_accepts(pos, vox, box, mv, rv, k) -> bool:
    """The scalar test's first stage in kernels._resolve_pairs (before _point_in_boxel)."""
    px, py = pos[vox[mv, k]]
    r0, r2 = vox[rv, 0], vox[rv, 2]
    c = (pos[r2, 0] - px) * (pos[r0, 1] - py) - (pos[r2, 1] - py) * (pos[r0, 0] - px)
    if c == 0.0:
        return True
    if px < box[rv, 0] - 1e-9 or px > box[rv, 2] + 1e-9:
        return False
    return not (py < box[rv, 1] - 1e-9 or py > box[rv, 3] + 1e-9)


def test_pair_candidates_are_the_scalar_aabb_and_corner_tests() -> None:
    rng = np.random.default_rng(3)
    n_pts, n_vox = 60, 30
    pos = rng.uniform(0.0, 0.4, (n_pts, 2))
    pos[rng.random(n_pts) < 0.1] = np.nan
    vox = np.zeros((n_vox, 8), dtype=np.int64)
    vox[:, :4] = rng.integers(0, n_pts, (n_vox, 4))
    vox[0, :4] = [0, 1, 2, 3]
    pos[0:4] = [[0.0, 0.1], [0.1, 0.1], [0.1, 0.0], [0.0, 0.0]]
    vox[1, :4] = [4, 5, 6, 7]
    pos[4] = [0.05, 0.05]  # on voxel 0's diagonal (c == 0) and inside its AABB
    pos[5] = [0.3, 0.3]  # far outside, off the diagonal
    pos[6] = [0.2, -0.1]  # on the diagonal's line outside the AABB (c == 0)
    pos[7] = [0.1 + 5e-10, 0.03]  # inside the widened AABB
    box = np.empty((n_vox, 4))
    cxy = np.empty((n_vox, 12))  # the corner table voxel_aabb writes (tested below)
    for v in range(n_vox):
        c = pos[vox[v, :4]]
        box[v] = [c[:, 0].min(), c[:, 1].min(), c[:, 0].max(), c[:, 1].max()]
        cxy[v] = np.concatenate([c[:, 0], c[:, 1], box[v, :2] - 1e-9, box[v, 2:] + 1e-9])
    pairs = np.array([(i, j) for i in range(n_vox) for j in range(n_vox) if i != j])
    out = np.zeros(len(pairs), dtype=np.int64)
    _candidates(cxy, box, pairs, out)
    for w, (i, j) in enumerate(pairs):
        apart = box[i, 0] > box[j, 2] or box[i, 2] < box[j, 0]
        apart = apart or box[i, 1] > box[j, 3] or box[i, 3] < box[j, 1]
        assert bool(out[w] >> 8) == apart  # NaN: not apart
        for side, (mv, rv) in enumerate(((i, j), (j, i))):
            for k in range(4):
                bit = bool((out[w] >> (4 * side + k)) & 1)
                assert bit == _scalar_accepts(pos, vox, box, mv, rv, k)  # NaN: both accept
    assert out[0] & 0b1111 << 4 == 0b1101 << 4  # voxel 1 against voxel 0: corners 0, 2, 3
    assert 0 < (out >> 8).sum() < len(out)


@njit(cache=False, error_model="numpy")
def _aabbs_both(pos, vox, box, box2, cxy):
    for v in range(vox.shape[0]):
        voxel_aabb(pos, vox, box, cxy, v)
        p = vox[v, 0]
        x0 = pos[p, 0]
        x1 = x0
        y0 = pos[p, 1]
        y1 = y0
        for j in range(1, 4):
            p = vox[v, j]
            x = pos[p, 0]
            y = pos[p, 1]
            if x < x0:
                x0 = x
            if x > x1:
                x1 = x
            if y < y0:
                y0 = y
            if y > y1:
                y1 = y
        box2[v, 0] = x0
        box2[v, 1] = y0
        box2[v, 2] = x1
        box2[v, 3] = y1


def test_voxel_aabb_matches_scalar() -> None:
    rng = np.random.default_rng(4)
    n_pts, n_vox = 50, 200
    pos = rng.normal(size=(n_pts, 2))
    pos[:10] = rng.choice([0.0, -0.0, 1.0], (10, 2))  # ties: +0.0 / -0.0, equal values
    pos[10] = np.nan
    pos[11, 1] = -np.inf
    vox = np.zeros((n_vox, 8), dtype=np.int64)
    vox[:, :4] = rng.integers(0, 12, (n_vox, 4))  # mostly the special points
    vox[::3, :4] = rng.integers(0, n_pts, (len(vox[::3]), 4))
    box, box2 = np.zeros((n_vox, 4)), np.ones((n_vox, 4))
    cxy = np.zeros((n_vox, 12))
    _aabbs_both(pos, vox, box, box2, cxy)
    assert box.tobytes() == box2.tobytes()
    # the corner table: x of corners 0-3, then y (the positions themselves, bit for bit), then
    # the AABB widened by 1e-9
    ref = np.concatenate(
        [pos[vox[:, :4], 0], pos[vox[:, :4], 1], box2[:, :2] - 1e-9, box2[:, 2:] + 1e-9], axis=1
    )
    assert cxy.tobytes() == ref.tobytes()


def test_constants_agree_with_the_kernel() -> None:
    assert CONVERGENCE == kernels.CONVERGENCE


def test_cached_kernels_are_dropped_when_simd_changes(tmp_path):
    """numba keys the kernels' disk cache on kernels.py's contents; a changed simd.py (compiled
    into them) must drop them, an unchanged one must keep them."""
    from morphdistill.sim.engine.kernels import drop_stale_cache

    def fake_cache():
        for name in ("kernels.step_batch-1204.py311.nbi", "kernels.step_batch-1204.py311.1.nbc"):
            (tmp_path / name).write_bytes(b"x")

    other = tmp_path / "observe.global_views-38.py311.nbi"
    other.write_bytes(b"y")
    fake_cache()
    assert drop_stale_cache([tmp_path], "aaa")  # no stamp yet: dropped
    assert not list(tmp_path.glob("kernels.*.nb*")) and other.exists()
    assert (tmp_path / "kernels.simd-sha256").read_text() == "aaa"
    fake_cache()
    assert not drop_stale_cache([tmp_path], "aaa")  # built with this simd.py: kept
    assert len(list(tmp_path.glob("kernels.*.nb*"))) == 2
    assert drop_stale_cache([tmp_path, str(tmp_path)], "bbb")  # simd.py changed
    assert not list(tmp_path.glob("kernels.*.nb*")) and other.exists()
    assert (tmp_path / "kernels.simd-sha256").read_text() == "bbb"
    # the real module stamps its own cache folder with the simd.py it runs
    from morphdistill.sim.engine import kernels

    stamps = [Path(d) / "kernels.simd-sha256" for d in set(kernels._cache_dirs())]
    assert stamps and all(s.read_text() == kernels._simd_digest() for s in stamps)


@njit(cache=False, error_model="numpy")
def _moved_both(X, ref, tx, ty, margin, out):
    for i in range(0, X.shape[0] - 1, 2):
        out[i, 0] = moved2(X, ref, tx, ty, i, margin)
        m = 0
        for k in range(i, i + 2):  # the scalar check in kernels._robot_env
            dx = (X[k, 0] - ref[k, 0]) - tx
            dy = (X[k, 1] - ref[k, 1]) - ty
            if not (abs(dx) <= margin and abs(dy) <= margin):
                m = 1
        out[i, 1] = m


def test_moved_matches_scalar() -> None:
    rng = np.random.default_rng(6)
    n = 400
    ref = rng.normal(size=(n, 2))
    tx, ty = 0.3, -0.2
    X = ref + np.array([tx, ty]) + rng.choice([0.0, -0.0, 0.005, -0.01, 0.01, 0.0100001], (n, 2))
    X[5, 0] = np.nan
    X[9, 1] = np.inf
    ref[13, 0] = -np.inf
    X[13, 0] = -np.inf  # inf - inf: NaN, moved
    out = np.zeros((n, 2), dtype=np.int64)
    _moved_both(X, ref, tx, ty, 0.01, out)
    assert np.array_equal(out[::2, 0], out[::2, 1])
    assert 0 < out[::2, 0].sum() < n // 2
