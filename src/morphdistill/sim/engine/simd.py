"""Explicit SIMD for the spring pass: numba intrinsics that emit LLVM vector IR.

The scalar spring loop is bound by the divider (one sqrt and one division per spring); LLVM does
not vectorise it (the scatter F[a] -= f may alias) and numba exposes no vector types. These
intrinsics compute four springs' forces in 4-lane vectors (vsqrtpd / vdivpd) and scatter them in
spring order with 2-lane (x, y) pair operations. Every lane performs exactly the scalar code's
IEEE operations in the same order (no fast-math flags, so no FMA contraction or reassociation):
the results are the scalar loop's, bit for bit (NaN payloads aside, which LLVM does not keep
even in scalar code). Arrays must be C-contiguous; point-indexed arrays (positions, forces) and
the force rows fs have shape (n, 2), so a point's (x, y) is one 16-byte pair.

numba's on-disk cache of the kernels (`cache=True`) is keyed on the contents of kernels.py alone
(a hash, so touching the file does nothing); kernels.py therefore drops its cached kernels when
this file's sha256 differs from the one they were built with (`kernels.drop_stale_cache`).

One intrinsic here is not SIMD: `ticks`, the CPU's time-stamp counter, with which the batched
kernel times each robot (a diagnostic; nothing is computed from it).
"""

from __future__ import annotations

import platform

from llvmlite import ir
from numba import types
from numba.core import errors
from numba.extending import intrinsic

CONVERGENCE = 0.006  # update_actuators' rate (kernels.CONVERGENCE)

_F64 = ir.DoubleType()
_I64 = ir.IntType(64)
_I32 = ir.IntType(32)
_V2 = ir.VectorType(_F64, 2)
_V4 = ir.VectorType(_F64, 4)
_TWO = ir.Constant(_I64, 2)


def _check(name, arrays):
    for what, ty, ndim, dtype in arrays:
        if not (
            isinstance(ty, types.Array)
            and ty.ndim == ndim
            and ty.layout == "C"
            and ty.dtype == dtype
        ):
            raise errors.TypingError(
                f"{name}: {what} must be a C-contiguous {ndim}-d {dtype} array; got {ty}"
            )


def _data(context, builder, ty, val):
    return context.make_array(ty)(context, builder, val).data


def _vload(builder, base, idx, vt):
    ptr = builder.bitcast(builder.gep(base, [idx]), vt.as_pointer())
    return builder.load(ptr, align=8)


def _vstore(builder, val, base, idx):
    ptr = builder.bitcast(builder.gep(base, [idx]), val.type.as_pointer())
    builder.store(val, ptr, align=8)


def _shuf(builder, a, b, mask):
    return builder.shuffle_vector(a, b, ir.Constant(ir.VectorType(_I32, len(mask)), mask))


def _sqrt(builder, v):
    mod = builder.module
    name = f"llvm.sqrt.v{v.type.count}f64"
    fn = mod.globals.get(name)
    if fn is None:
        fn = ir.Function(mod, ir.FunctionType(v.type, [v.type]), name=name)
    return builder.call(fn, [v])


def _differences4(builder, xd, ad, bd, s):
    """Springs s .. s + 3: their endpoint offsets a * 2 and the 4-lane x and y vectors of
    X[a] - X[b], each endpoint's (x, y) one 16-byte load."""
    ia, dv = [], []
    for j in range(4):
        sj = builder.add(s, ir.Constant(_I64, j))
        a = builder.mul(builder.load(builder.gep(ad, [sj])), _TWO)
        b = builder.mul(builder.load(builder.gep(bd, [sj])), _TWO)
        ia.append(a)
        # (X[a, 0] - X[b, 0], X[a, 1] - X[b, 1])
        dv.append(builder.fsub(_vload(builder, xd, a, _V2), _vload(builder, xd, b, _V2)))
    vx = _shuf(
        builder,
        _shuf(builder, dv[0], dv[1], [0, 2]),
        _shuf(builder, dv[2], dv[3], [0, 2]),
        [0, 1, 2, 3],
    )
    vy = _shuf(
        builder,
        _shuf(builder, dv[0], dv[1], [1, 3]),
        _shuf(builder, dv[2], dv[3], [1, 3]),
        [0, 1, 2, 3],
    )
    return ia, vx, vy


def _springs4_codegen(rest: bool):
    def codegen(context, builder, sig, args):
        X, F, fs, sa, sb, L, K, G, s = args
        tX, tF, tfs, tsa, tsb, tL, tK, tG, _ = sig.args
        xd = _data(context, builder, tX, X)
        fd = _data(context, builder, tF, F)
        sd = _data(context, builder, tfs, fs)
        ad = _data(context, builder, tsa, sa)
        bd = _data(context, builder, tsb, sb)
        ld = _data(context, builder, tL, L)
        kd = _data(context, builder, tK, K)
        gd = _data(context, builder, tG, G)
        ia, vx, vy = _differences4(builder, xd, ad, bd, s)
        # d = sqrt(vx * vx + vy * vy)
        d = _sqrt(builder, builder.fadd(builder.fmul(vx, vx), builder.fmul(vy, vy)))
        k4 = _vload(builder, kd, s, _V4)
        if rest:
            # L = d + (G - d) * CONVERGENCE
            g4 = _vload(builder, gd, s, _V4)
            conv = ir.Constant(_V4, [CONVERGENCE] * 4)
            l4 = builder.fadd(d, builder.fmul(builder.fsub(g4, d), conv))
            _vstore(builder, l4, ld, s)
        else:
            l4 = _vload(builder, ld, s, _V4)
        # m = (d - L) * K / d; f = (vx * m, vy * m)
        m = builder.fdiv(builder.fmul(builder.fsub(d, l4), k4), d)
        fx = builder.fmul(vx, m)
        fy = builder.fmul(vy, m)
        s2 = builder.mul(s, _TWO)
        for j in range(4):  # in spring order: fs[s + j] = f; F[a] -= f
            pair = _shuf(builder, fx, fy, [j, 4 + j])
            _vstore(builder, pair, sd, builder.add(s2, ir.Constant(_I64, 2 * j)))
            fa = _vload(builder, fd, ia[j], _V2)
            _vstore(builder, builder.fsub(fa, pair), fd, ia[j])
        return context.get_dummy_value()

    return codegen


def _springs4_typing(name, X, F, fs, sa, sb, L, K, G, s):
    _check(
        name,
        [
            ("X", X, 2, types.float64),
            ("F", F, 2, types.float64),
            ("fs", fs, 2, types.float64),
            ("sa", sa, 1, types.int64),
            ("sb", sb, 1, types.int64),
            ("L", L, 1, types.float64),
            ("K", K, 1, types.float64),
            ("G", G, 1, types.float64),
        ],
    )
    if not isinstance(s, types.Integer):
        raise errors.TypingError(f"{name}: s must be an integer; got {s}")
    return types.void(X, F, fs, sa, sb, L, K, G, types.int64)


@intrinsic
def springs4(typingctx, X, F, fs, sa, sb, L, K, G, s):
    """Springs s .. s + 3 (with rest lengths L): fs[s + j] = the spring force f, then
    F[sa[s + j]] -= f, in spring order (G unused). Shapes: X, F (n, 2), fs (>= s + 4, 2)."""
    sig = _springs4_typing("springs4", X, F, fs, sa, sb, L, K, G, s)
    return sig, _springs4_codegen(False)


@intrinsic
def springs4_rest(typingctx, X, F, fs, sa, sb, L, K, G, s):
    """`springs4` after update_actuators: L[s + j] = d + (G[s + j] - d) * 0.006 first, from the
    same d."""
    sig = _springs4_typing("springs4_rest", X, F, fs, sa, sb, L, K, G, s)
    return sig, _springs4_codegen(True)


@intrinsic
def add_pair(typingctx, F, fs, idx, s):
    """F[idx[s]] += fs[s] as one (x, y) pair operation (the same two scalar additions)."""
    _check(
        "add_pair",
        [("F", F, 2, types.float64), ("fs", fs, 2, types.float64), ("idx", idx, 1, types.int64)],
    )

    def codegen(context, builder, sig, args):
        F, fs, idx, s = args
        fd = _data(context, builder, sig.args[0], F)
        sd = _data(context, builder, sig.args[1], fs)
        bd = _data(context, builder, sig.args[2], idx)
        b = builder.mul(builder.load(builder.gep(bd, [s])), _TWO)
        f = _vload(builder, sd, builder.mul(s, _TWO), _V2)
        _vstore(builder, builder.fadd(_vload(builder, fd, b, _V2), f), fd, b)
        return context.get_dummy_value()

    return types.void(F, fs, idx, types.int64), codegen


def _point_codegen(mode: int, drag: float, gravity: float, dt: float):
    """mode 0: RK4 stages 0-1 (next X = X0 + c * 0.5), 1: stage 2 (X0 + c), 2: stage 3's combine
    of a point that is not fixed."""

    def codegen(context, builder, sig, args):
        pairs = zip(sig.args[:10], args[:10], strict=True)
        ptrs = [_data(context, builder, ty, val) for ty, val in pairs]
        X, V, F, cf, X0, V0, kc, k1, k2, k3 = ptrs
        p = args[10]
        p2 = builder.mul(p, _TWO)
        p4 = builder.mul(p, ir.Constant(_I64, 4))
        vp = _vload(builder, V, p2, _V2)
        # f = ((F + V * -drag) + (-0.0, -gravity)) + cf: x + -0.0 is x, bit for bit
        f = builder.fadd(
            _vload(builder, F, p2, _V2),
            builder.fmul(vp, ir.Constant(_V2, [-drag, -drag])),
        )
        _vstore(builder, ir.Constant(_V2, [0.0, 0.0]), F, p2)  # the next stage's F = 0
        f = builder.fadd(f, ir.Constant(_V2, [-0.0, -gravity]))
        f = builder.fadd(f, _vload(builder, cf, p2, _V2))
        dtv = ir.Constant(_V2, [dt, dt])
        c = _shuf(builder, builder.fmul(vp, dtv), builder.fmul(f, dtv), [0, 1, 2, 3])
        if mode == 2:
            two = ir.Constant(_V4, [2.0] * 4)
            u = builder.fadd(
                _vload(builder, k1, p4, _V4), builder.fmul(two, _vload(builder, k2, p4, _V4))
            )
            u = builder.fadd(u, builder.fmul(two, _vload(builder, k3, p4, _V4)))
            u = builder.fdiv(builder.fadd(u, c), ir.Constant(_V4, [6.0] * 4))
            x0 = builder.fadd(_vload(builder, X0, p2, _V2), _shuf(builder, u, u, [0, 1]))
            v0 = builder.fadd(_vload(builder, V0, p2, _V2), _shuf(builder, u, u, [2, 3]))
            _vstore(builder, x0, X0, p2)
            _vstore(builder, v0, V0, p2)
            _vstore(builder, x0, X, p2)
            _vstore(builder, v0, V, p2)  # the next update's stage state (X, V) = (X0, V0)
            _vstore(builder, ir.Constant(_V2, [0.0, 0.0]), cf, p2)  # and its cf = 0
            return context.get_dummy_value()
        _vstore(builder, c, kc, p4)
        if mode == 0:
            c = builder.fmul(c, ir.Constant(_V4, [0.5] * 4))
        x = builder.fadd(_vload(builder, X0, p2, _V2), _shuf(builder, c, c, [0, 1]))
        v = builder.fadd(_vload(builder, V0, p2, _V2), _shuf(builder, c, c, [2, 3]))
        _vstore(builder, x, X, p2)
        _vstore(builder, v, V, p2)
        return context.get_dummy_value()

    return codegen


def _point_typing(name, args):
    names = ("X", "V", "F", "cf", "X0", "V0", "kc", "k1", "k2", "k3")
    _check(name, [(n, t, 2, types.float64) for n, t in zip(names, args[:10], strict=True)])
    if not isinstance(args[10], types.Integer):
        raise errors.TypingError(f"{name}: p must be an integer; got {args[10]}")
    return types.void(*args[:10], types.int64)


def point_stages(drag: float, gravity: float, dt: float):
    """The per-point RK4 stage update (kernels._slope) as three intrinsics
    (half, full, combine), each `f(X, V, F, cf, X0, V0, kc, k1, k2, k3, p)` for one point p whose
    y is not below the world floor (the caller handles y < 0 in scalar code):

    f = ((F[p] + V[p] * -drag) + (-0.0, -gravity)) + cf[p] and c = (V[p] * dt, f * dt), then
    F[p] = 0 (the next stage's start); half: kc[p] = c, X[p] = X0[p] + c[:2] * 0.5,
    V[p] = V0[p] + c[2:] * 0.5; full: the same without * 0.5; combine:
    u = (((k1[p] + 2 k2[p]) + 2 k3[p]) + c) / 6, X0[p] += u[:2], V0[p] += u[2:], then
    X[p] = X0[p], V[p] = V0[p] and cf[p] = 0 (the next update's start).
    Shapes: (n, 2), kc and k1-k3 (n, 4).
    """

    @intrinsic
    def point_half(typingctx, X, V, F, cf, X0, V0, kc, k1, k2, k3, p):
        args = (X, V, F, cf, X0, V0, kc, k1, k2, k3, p)
        return _point_typing("point_half", args), _point_codegen(0, drag, gravity, dt)

    @intrinsic
    def point_full(typingctx, X, V, F, cf, X0, V0, kc, k1, k2, k3, p):
        args = (X, V, F, cf, X0, V0, kc, k1, k2, k3, p)
        return _point_typing("point_full", args), _point_codegen(1, drag, gravity, dt)

    @intrinsic
    def point_combine(typingctx, X, V, F, cf, X0, V0, kc, k1, k2, k3, p):
        args = (X, V, F, cf, X0, V0, kc, k1, k2, k3, p)
        return _point_typing("point_combine", args), _point_codegen(2, drag, gravity, dt)

    return point_half, point_full, point_combine


@intrinsic
def outside_band4(typingctx, X, sa, sb, lo2, hi2, s):
    """Bit j set (j < 4) unless lo2[s + j] < d^2 < hi2[s + j] for spring s + j, where
    d^2 = qx * qx + qy * qy and (qx, qy) = X[sa] - X[sb], as the scalar constraint test computes
    it (NaN is outside). Shapes: X (n, 2)."""
    _check(
        "outside_band4",
        [
            ("X", X, 2, types.float64),
            ("sa", sa, 1, types.int64),
            ("sb", sb, 1, types.int64),
            ("lo2", lo2, 1, types.float64),
            ("hi2", hi2, 1, types.float64),
        ],
    )

    def codegen(context, builder, sig, args):
        X, sa, sb, lo2, hi2, s = args
        xd = _data(context, builder, sig.args[0], X)
        ad = _data(context, builder, sig.args[1], sa)
        bd = _data(context, builder, sig.args[2], sb)
        lod = _data(context, builder, sig.args[3], lo2)
        hid = _data(context, builder, sig.args[4], hi2)
        _, qx, qy = _differences4(builder, xd, ad, bd, s)
        d2 = builder.fadd(builder.fmul(qx, qx), builder.fmul(qy, qy))
        inside = builder.and_(
            builder.fcmp_ordered(">", d2, _vload(builder, lod, s, _V4)),
            builder.fcmp_ordered("<", d2, _vload(builder, hid, s, _V4)),
        )
        bits = builder.bitcast(builder.not_(inside), ir.IntType(4))
        return builder.zext(bits, _I64)

    return types.int64(X, sa, sb, lo2, hi2, types.int64), codegen


@intrinsic
def true_vel2(typingctx, X, PL, VT, Xs, p, dt):
    """Points p and p + 1: VT = (X - PL) / dt, then PL = X and Xs = X (rows of (n, 2) arrays)."""
    _check(
        "true_vel2",
        [(n, t, 2, types.float64) for n, t in (("X", X), ("PL", PL), ("VT", VT), ("Xs", Xs))],
    )

    def codegen(context, builder, sig, args):
        xd, pd, vd, sd = (_data(context, builder, sig.args[i], args[i]) for i in range(4))
        p2 = builder.mul(args[4], _TWO)
        dt4 = _shuf(builder, _splat2(builder, args[5]), _splat2(builder, args[5]), [0, 1, 2, 3])
        x = _vload(builder, xd, p2, _V4)
        _vstore(builder, builder.fdiv(builder.fsub(x, _vload(builder, pd, p2, _V4)), dt4), vd, p2)
        _vstore(builder, x, pd, p2)
        _vstore(builder, x, sd, p2)
        return context.get_dummy_value()

    return types.void(X, PL, VT, Xs, types.int64, types.float64), codegen


def _splat2(builder, x):
    v = builder.insert_element(ir.Constant(_V2, ir.Undefined), x, ir.Constant(_I32, 0))
    return builder.insert_element(v, x, ir.Constant(_I32, 1))


def _check_voxel_args(name, X, vox, box):
    _check(
        name,
        [("X", X, 2, types.float64), ("vox", vox, 2, types.int64), ("box", box, 2, types.float64)],
    )


def _voxel_args(context, builder, sig, args):
    """Data pointers of (X, vox, box) = args[:3], and vox's row width."""
    xd = _data(context, builder, sig.args[0], args[0])
    vd = _data(context, builder, sig.args[1], args[1])
    bd = _data(context, builder, sig.args[2], args[2])
    vox_arr = context.make_array(sig.args[1])(context, builder, args[1])
    return xd, vd, bd, builder.extract_value(vox_arr.shape, 1)


TABLE_WIDTH = 12  # corner table row: x of corners 0-3, y of corners 0-3, the widened AABB
WIDEN = 1e-9  # the corner pre-test's slack (kernels._resolve_pairs)


def _bcast(builder, base, idx):
    """The double base[idx] in all 4 lanes (one broadcast load)."""
    x = builder.load(builder.gep(base, [idx]), align=8)
    v = builder.insert_element(ir.Constant(_V4, ir.Undefined), x, ir.Constant(_I32, 0))
    return _shuf(builder, v, v, [0, 0, 0, 0])


def _corner_side(builder, td, mv, rv):
    """<4 x i1>: the candidate corners of voxel mv against voxel rv (see `pair_candidates`)."""
    w = ir.Constant(_I64, TABLE_WIDTH)
    m = builder.mul(mv, w)
    r = builder.mul(rv, w)

    def at(row, j):
        return builder.add(row, ir.Constant(_I64, j))

    px = _vload(builder, td, m, _V4)
    py = _vload(builder, td, at(m, 4), _V4)
    # c = (r2 - p).x * (r0 - p).y - (r2 - p).y * (r0 - p).x
    c = builder.fsub(
        builder.fmul(
            builder.fsub(_bcast(builder, td, at(r, 2)), px),
            builder.fsub(_bcast(builder, td, at(r, 4)), py),
        ),
        builder.fmul(
            builder.fsub(_bcast(builder, td, at(r, 6)), py),
            builder.fsub(_bcast(builder, td, r), px),
        ),
    )
    out = builder.or_(
        builder.or_(
            builder.fcmp_ordered("<", px, _bcast(builder, td, at(r, 8))),
            builder.fcmp_ordered(">", px, _bcast(builder, td, at(r, 10))),
        ),
        builder.or_(
            builder.fcmp_ordered("<", py, _bcast(builder, td, at(r, 9))),
            builder.fcmp_ordered(">", py, _bcast(builder, td, at(r, 11))),
        ),
    )
    zero = builder.fcmp_ordered("==", c, ir.Constant(_V4, [0.0] * 4))
    return builder.or_(zero, builder.not_(out))


def _opaque(builder, x):
    """x (i64) through an empty inline asm: LLVM cannot see where it came from, so it does not
    merge the two sides' 4-lane tests into 8-lane vectors assembled by lane shuffles (which the
    x86 backend does otherwise, and which is slower: the shuffles all run on one port)."""
    fnty = ir.FunctionType(_I64, [_I64])
    return builder.asm(fnty, "", "=r,0", [x], side_effect=False)


@intrinsic
def pair_candidates(typingctx, cxy, box, vi, vj):
    """Bit 8: the AABBs box[vi], box[vj] are apart (kernels._resolve_pairs' test, NaN is not
    apart). Bits 0-3: the corners k of voxel vi that might collide with voxel vj, bits 4-7: the
    converse. A corner p of mv might collide with rv if the cross product
    c = (r2 - p).x * (r0 - p).y - (r2 - p).y * (r0 - p).x (r0, r2: rv's corners 0 and 2) is 0,
    or p is not outside rv's AABB box[rv] widened by 1e-9 (NaN included): a superset of the
    corners the scalar test in kernels._resolve_pairs accepts, which re-tests each candidate
    itself. Corners and widened AABBs come from the corner table cxy that `voxel_aabb` writes.
    Shapes: cxy (m, 12), box (m, 4).
    """
    _check("pair_candidates", [("cxy", cxy, 2, types.float64), ("box", box, 2, types.float64)])

    def codegen(context, builder, sig, args):
        td = _data(context, builder, sig.args[0], args[0])
        bd = _data(context, builder, sig.args[1], args[1])
        vi, vj = args[2], args[3]
        # the two sides' masks joined as integers (a vector shuffle of the masks lets LLVM merge
        # the sides into 8-lane vectors built by lane shuffles, which is slower)
        lo = _corner_side(builder, td, vi, vj)
        hi = _corner_side(builder, td, vj, vi)
        bits = builder.or_(
            _opaque(builder, builder.zext(builder.bitcast(lo, ir.IntType(4)), _I64)),
            builder.shl(
                builder.zext(builder.bitcast(hi, ir.IntType(4)), _I64), ir.Constant(_I64, 4)
            ),
        )
        # bit 8: the AABBs are apart, box[vi].x0 > box[vj].x2 or box[vi].x2 < box[vj].x0 or the
        # same in y (NaN: not apart), the scalar code's test
        four = ir.Constant(_I64, 4)
        i4 = builder.mul(vi, four)
        j4 = builder.mul(vj, four)
        gt = builder.fcmp_ordered(
            ">", _vload(builder, bd, i4, _V2), _vload(builder, bd, builder.add(j4, _TWO), _V2)
        )  # x0 > x2', y0 > y3'
        lt = builder.fcmp_ordered(
            "<", _vload(builder, bd, builder.add(i4, _TWO), _V2), _vload(builder, bd, j4, _V2)
        )  # x2 < x0', y3 < y1'
        apart = builder.bitcast(builder.or_(gt, lt), ir.IntType(2))
        apart = builder.icmp_unsigned("!=", apart, ir.Constant(ir.IntType(2), 0))
        return builder.or_(bits, builder.shl(builder.zext(apart, _I64), ir.Constant(_I64, 8)))

    return types.int64(cxy, box, types.int64, types.int64), codegen


@intrinsic
def voxel_aabb(typingctx, X, vox, box, cxy, v):
    """box[v] = (xmin, ymin, xmax, ymax) over the corners X[vox[v, 0..3]], in the scalar code's
    order (start from corner 0, then `if x < xmin: xmin = x` etc. for corners 1-3: the first of
    equal values is kept, NaN never replaces), x and y as one pair; and the corner table row
    cxy[v] = (x of corners 0-3, y of corners 0-3, xmin - 1e-9, ymin - 1e-9, xmax + 1e-9,
    ymax + 1e-9) (`pair_candidates`). Shapes: X (n, 2), vox (m, >= 4), box (m, 4), cxy (m, 12).
    """
    _check_voxel_args("voxel_aabb", X, vox, box)
    _check("voxel_aabb", [("cxy", cxy, 2, types.float64)])

    def codegen(context, builder, sig, args):
        xd, vd, bd, width = _voxel_args(context, builder, sig, args)
        td = _data(context, builder, sig.args[3], args[3])
        v = args[4]
        row = builder.mul(v, width)
        lo = hi = None
        qs = []
        for k in range(4):
            p = builder.load(builder.gep(vd, [builder.add(row, ir.Constant(_I64, k))]))
            q = _vload(builder, xd, builder.mul(p, _TWO), _V2)
            qs.append(q)
            if k == 0:
                lo = hi = q
                continue
            lo = builder.select(builder.fcmp_ordered("<", q, lo), q, lo)
            hi = builder.select(builder.fcmp_ordered(">", q, hi), q, hi)
        out = _shuf(builder, lo, hi, [0, 1, 2, 3])
        _vstore(builder, out, bd, builder.mul(v, ir.Constant(_I64, 4)))
        row = builder.mul(v, ir.Constant(_I64, TABLE_WIDTH))
        for half, lanes in ((0, [0, 2]), (4, [1, 3])):  # x of the 4 corners, then y
            c4 = _shuf(
                builder,
                _shuf(builder, qs[0], qs[1], lanes),
                _shuf(builder, qs[2], qs[3], lanes),
                [0, 1, 2, 3],
            )
            _vstore(builder, c4, td, builder.add(row, ir.Constant(_I64, half)))
        eps = ir.Constant(_V2, [WIDEN, WIDEN])
        wide = _shuf(builder, builder.fsub(lo, eps), builder.fadd(hi, eps), [0, 1, 2, 3])
        _vstore(builder, wide, td, builder.add(row, ir.Constant(_I64, 8)))
        return context.get_dummy_value()

    return types.void(X, vox, box, cxy, types.int64), codegen


@intrinsic
def moved2(typingctx, X, ref, tx, ty, i, margin):
    """1 if point i or i + 1 moved more than margin on an axis relative to a common shift:
    not (|(X[k, 0] - ref[k, 0]) - tx| <= margin and |(X[k, 1] - ref[k, 1]) - ty| <= margin)
    for k = i or i + 1 (NaN: moved), else 0; the scalar check of kernels' self-pair Verlet
    list, two points at a time. Shapes: X, ref (n, 2)."""
    _check("moved2", [("X", X, 2, types.float64), ("ref", ref, 2, types.float64)])

    def codegen(context, builder, sig, args):
        xd = _data(context, builder, sig.args[0], args[0])
        rd = _data(context, builder, sig.args[1], args[1])
        tx, ty, i, margin = args[2], args[3], args[4], args[5]
        i2 = builder.mul(i, _TWO)
        t = builder.insert_element(ir.Constant(_V4, ir.Undefined), tx, ir.Constant(_I32, 0))
        t = builder.insert_element(t, ty, ir.Constant(_I32, 1))
        t = _shuf(builder, t, t, [0, 1, 0, 1])
        d = builder.fsub(
            builder.fsub(_vload(builder, xd, i2, _V4), _vload(builder, rd, i2, _V4)), t
        )
        mod = builder.module
        fn = mod.globals.get("llvm.fabs.v4f64")
        if fn is None:
            fn = ir.Function(mod, ir.FunctionType(_V4, [_V4]), name="llvm.fabs.v4f64")
        m = builder.insert_element(ir.Constant(_V4, ir.Undefined), margin, ir.Constant(_I32, 0))
        m = _shuf(builder, m, m, [0, 0, 0, 0])
        ok = builder.fcmp_ordered("<=", builder.call(fn, [d]), m)
        bits = builder.bitcast(builder.not_(ok), ir.IntType(4))
        moved = builder.icmp_unsigned("!=", bits, ir.Constant(ir.IntType(4), 0))
        return builder.zext(moved, _I64)

    return types.int64(X, ref, types.float64, types.float64, types.int64, types.float64), codegen


# llvm.readcyclecounter is rdtsc on x86 (readable in user mode); on AArch64 LLVM reads the PMU
# cycle counter, which Linux and macOS deny to user code (SIGILL), so there ticks() is 0
_HAS_TSC = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686", "x86")


@intrinsic
def ticks(typingctx):
    """The time-stamp counter (constant rate, counting while the thread is descheduled too);
    0 where there is none to read from user code."""

    def codegen(context, builder, signature, args):
        if not _HAS_TSC:
            return ir.Constant(_I64, 0)
        fn = builder.module.declare_intrinsic(
            "llvm.readcyclecounter", fnty=ir.FunctionType(_I64, [])
        )
        return builder.call(fn, [])

    return types.int64(), codegen
