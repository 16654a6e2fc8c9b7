"""Explicit SIMD for the spring pass: numba intrinsics that emit LLVM vector IR.

The scalar spring loop is bound by the divider (one sqrt and one division per spring); LLVM does
not vectorise it (the scatter F[a] -= f may alias) and numba exposes no vector types. These
intrinsics compute four springs' forces in 4-lane vectors (vsqrtpd / vdivpd) and scatter them in
spring order with 2-lane (x, y) pair operations. Every lane performs exactly the scalar code's
IEEE operations in the same order (no fast-math flags, so no FMA contraction or reassociation):
the results are the scalar loop's, bit for bit. Arrays must be C-contiguous; point-indexed arrays
(positions, forces) and the force rows fs have shape (n, 2), so a point's (x, y) is one 16-byte
pair.
"""

from __future__ import annotations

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
