"""Bottom floor of the compiled core: jit options and scalar math that vectorises.

Every compiled function of flotilla is built with :data:`jit` (``cache=True``, float64, NumPy's
error model: a division by zero gives inf or NaN, as array arithmetic does, with no zero test
per division; no reference counting), with the same options and reference counting
(:data:`jit_alloc`, for what allocates or returns arrays), without a Python wrapper
(:data:`jit_inner`), or with Numba-level inlining (:data:`jit_stage`, and the scalar
functions here); the batch kernels in :mod:`flotilla.batch` state their own options.
:data:`jit_sum` adds reassociation and multiply-add contraction to the few reductions that
need them to vectorise (dot products over the RBF nodes, the record's weight norm); nothing
else is compiled with any fast-math flag.

The functions below replace libm calls inside the loops over agents: a call to the C library
stops LLVM from vectorising a loop (the pip llvmlite ships no vector math library), while
these are straight-line arithmetic with selects, which it vectorises (lanes = agents). Each is
accurate to a few units in the last place (tests/test_vmath.py measures it against NumPy over
wide ranges and at the special values), and each states its identity:

=================  ===============================================================================
function           identity
=================  ===============================================================================
:func:`exp`        e^x = 2^k e^r, k = round(x / ln 2), r = x - k ln 2 (Cody-Waite, |r| <= ln2/2),
                   e^r by its Taylor polynomial of degree 13 (truncation < 1e-17 relative)
:func:`expm1`      e^x - 1 = 2^k (e^r - 1) + (2^k - 1), e^r - 1 by its Taylor polynomial
:func:`log`        log x = e ln 2 + log m, x = 2^e m, m in [sqrt(1/2), sqrt(2)),
                   log m = 2 atanh(s) = 2 (s + s^3/3 + ... + s^21/21), s = (m - 1)/(m + 1)
:func:`log1p`      log(1 + y) = log u + (y - (u - 1))/u, u = fl(1 + y) (corrects the rounding of u)
:func:`atanh`      atanh x = sign(x) 0.5 log1p(2|x| / (1 - |x|))
:func:`tanh`       tanh x = sign(x) t, t = E/(E + 2), E = expm1(2|x|) (|x| capped at 22: tanh = 1)
:func:`sig`        sig(x)^a = sign(x) |x|^a = sign(x) exp(a log|x|), 0 at x = 0
:func:`wrap_angle` wrap into (-pi, pi]: pi - r, r = y - 2 pi floor(y / 2 pi), y = pi - x
:func:`cos_sin`    x = k pi/2 + r (three-part reduction), Taylor polynomials of sin r, cos r
=================  ===============================================================================

The polynomials of exp, expm1 and log are evaluated by Estrin's scheme (pairs of terms, then
pairs of pairs with the square, the fourth and the eighth power): the loops over agents are
bound by the latency of these chains, and Estrin's is four multiply-adds deep where Horner's
is ten or twelve (exp over 30 lanes 23 % faster on this project's machine; docs/engine.md).

Special values follow IEEE and libm (NaN in, NaN out; exp(inf) = inf, exp(-inf) = 0,
log(0) = -inf, log(x < 0) = NaN), except that :func:`exp` returns 0 below x = -707.7 (e^x <
1e-307) where libm returns subnormal numbers (no quantity of the closed loop is that small
and meaningful: an RBF feature that small is 0 for every purpose), and that -0 comes out as
+0 from tanh, log1p, atanh and the sine of :func:`cos_sin`. The scalar functions must be
called from functions compiled with :data:`jit` (NumPy's error model: log1p(-1) = -inf, not
ZeroDivisionError). Numba's on-disk cache does not notice a change to a function in another
file, so after editing this module delete the ``__pycache__/*.nbi``/``*.nbc`` files of the
package (a fresh install does this by itself).
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.core.imputils import impl_ret_borrowed
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array

#: The one set of compile options of the compiled core. Without Numba's runtime (``_nrt=False``):
#: no reference counting, so the step hands its tuples of dozens of arrays to its stages for
#: nothing (with it, two atomic operations per array and call took a third of the paper run:
#: 1.57 -> 0.96 s). Such a function allocates nothing and returns no array (Numba refuses a
#: new one; an argument returned would be released once too often by a caller that counts);
#: tests/test_compile_rules.py checks this and that nothing leaks.
jit = njit(cache=True, error_model="numpy", _nrt=False)
#: For the functions that allocate (a chunk's buffers and records, the initial state) or
#: return arrays: with reference counting, stated (unset, a function would take its first
#: caller's mode).
jit_alloc = njit(cache=True, error_model="numpy", _nrt=True)
#: :data:`jit_alloc` for the loop's chunk (engine.loop.run_chunk), which Python calls for
#: seconds at a time: the GIL is released while it runs, so runs in threads of one process
#: run in parallel (flotilla paper's methods).
jit_entry = njit(cache=True, error_model="numpy", _nrt=True, nogil=True)
#: :data:`jit` for functions only compiled code calls (the step's stages, the monitors): no
#: wrapper for calls from Python, whose unboxing of the parameter and work tuples (about a
#: hundred arrays) was about a second of compile time per function.
jit_inner = njit(cache=True, error_model="numpy", _nrt=False, no_cpython_wrapper=True,
                 no_cfunc_wrapper=True)
#: :data:`jit` plus reassociation and multiply-add contraction, for the dot products over the
#: RBF nodes (learning.composite.network_output) and the record's weight norm
#: (engine.loop.sum_of_squares) only.
jit_sum = njit(cache=True, error_model="numpy", _nrt=False, fastmath={"reassoc", "contract"})
#: For the stage functions of the engine's step (engine.step): inlined into the step at the
#: Numba level (a call would pass the dozens of arrays of the work and parameter tuples as
#: arguments); compiled in the mode of their caller. 500 s paper run 1.39 -> 1.29 s.
jit_stage = njit(cache=True, error_model="numpy", inline="always")
#: The scalar functions below are inlined where they are called (into the loops over agents):
#: left to LLVM's cost model, the larger ones stay calls, and a call stops vectorisation.
_inline = njit(cache=True, error_model="numpy", inline="always")


@intrinsic
def flat(typingctx, a):
    """The C-contiguous array a as one flat view (same data, no copy), for loops over the
    axis x agent lanes. ``a.reshape(a.size)`` does the same through a run-time helper that
    costs ~30 ns per call, as much as the loop it serves on a 10-agent fleet."""
    if not (isinstance(a, types.Array) and a.layout == "C"):
        return None
    ret = a.copy(ndim=1, layout="C")

    def codegen(context, builder, signature, args):
        src = make_array(signature.args[0])(context, builder, args[0])
        out = make_array(ret)(context, builder)
        size = context.get_constant(types.intp, 1)
        for extent in cgutils.unpack_tuple(builder, src.shape):
            size = builder.mul(size, extent)
        populate_array(out, data=src.data, shape=[size], strides=[src.itemsize],
                       itemsize=src.itemsize, meminfo=src.meminfo, parent=src.parent)
        return impl_ret_borrowed(context, builder, ret, out._getvalue())

    return ret(a), codegen


@intrinsic
def fma(typingctx, a, b, c):
    """a b + c with one rounding (IEEE fused multiply-add, the ``llvm.fma`` intrinsic): the
    same result on every machine, one instruction where the CPU has FMA. Used for the
    polynomial evaluations below; no fast-math flag is involved."""
    sig_ = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig_, codegen


@intrinsic
def view(typingctx, a, shape):
    """The C-contiguous array a seen with the C-contiguous ``shape`` (a tuple of ints whose
    product must be a.size; not checked): :func:`flat`'s zero-cost reshape, used by the state
    layout (engine.layout.unpack)."""
    if not (isinstance(a, types.Array) and a.layout == "C" and isinstance(shape, types.UniTuple)
            and isinstance(shape.dtype, types.Integer)):
        return None
    ret = a.copy(ndim=shape.count, layout="C")

    def codegen(context, builder, signature, args):
        src = make_array(signature.args[0])(context, builder, args[0])
        out = make_array(ret)(context, builder)
        dims = [context.cast(builder, d, signature.args[1].dtype, types.intp)
                for d in cgutils.unpack_tuple(builder, args[1])]
        strides = [src.itemsize]
        for d in reversed(dims[1:]):
            strides.insert(0, builder.mul(strides[0], d))
        populate_array(out, data=src.data, shape=dims, strides=strides, itemsize=src.itemsize,
                       meminfo=src.meminfo, parent=src.parent)
        return impl_ret_borrowed(context, builder, ret, out._getvalue())

    return ret(a, shape), codegen


@intrinsic
def _bits(typingctx, x):
    """The IEEE-754 bit pattern of a float64 as an int64 (a no-op in machine code)."""
    sig_ = types.int64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return sig_, codegen


@intrinsic
def _from_bits(typingctx, n):
    """The float64 whose bit pattern is the int64 n."""
    sig_ = types.float64(types.int64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig_, codegen


_LN2_HI = 6.93147180369123816490e-01  # ln 2 to 32 bits: k * _LN2_HI is exact for |k| < 2^20
_LN2_LO = 1.90821492927058770002e-10
_LOG2E = 1.4426950408889634
_SQRT2 = 1.4142135623730951
_ROUND = 6755399441055744.0  # 1.5 * 2^52: (x + _ROUND) - _ROUND rounds x to an integer
_MAGIC = 0x4338000000000000  # the bits of _ROUND
_EXP_HI = 709.0  # above: 2^k split in two factors (k = 1023, 1024) or inf
_EXP_OVER = 709.782712893384  # ln(DBL_MAX)
_EXP_UNDER = -707.7  # below: 0 (k would reach the subnormal range)


@_inline
def _int_bits(k):
    """The integer-valued float k (|k| < 2^51) as an int64 whose low 51 bits are those of k in
    two's complement: the bits of k + 1.5 2^52 (exact), _MAGIC + k.
    AVX2 has no vector conversion between float64 and int64; this is one addition."""
    return _bits(k + _ROUND)


@_inline
def _float_of(n):
    """The float64 of the int64 n (|n| < 2^51) without a conversion instruction:
    (1.5 2^52 + n) - 1.5 2^52, both exact."""
    return _from_bits(n + _MAGIC) - _ROUND


@_inline
def _exp_poly(r):
    """e^r - 1 - r, |r| <= ln2/2: r^2 (c_2 + c_3 r + ... + c_13 r^11), c_j = 1/j! (Taylor terms
    2..13), by Estrin's scheme: pairs c_j + c_(j+1) r, then pairs of those with r^2, r^4, r^8.
    Four fused multiply-adds deep instead of Horner's twelve: the loops over agents are bound
    by the latency of these chains (docs/engine.md, "Tried, measured")."""
    r2 = r * r
    r4 = r2 * r2
    a0 = fma(1.0 / 6.0, r, 0.5)
    a1 = fma(1.0 / 120.0, r, 1.0 / 24.0)
    a2 = fma(1.0 / 5040.0, r, 1.0 / 720.0)
    a3 = fma(1.0 / 362880.0, r, 1.0 / 40320.0)
    a4 = fma(1.0 / 39916800.0, r, 1.0 / 3628800.0)
    a5 = fma(1.0 / 6227020800.0, r, 1.0 / 479001600.0)
    b0 = fma(a1, r2, a0)
    b1 = fma(a3, r2, a2)
    b2 = fma(a5, r2, a4)
    c0 = fma(b1, r4, b0)
    return fma(b2, r4 * r4, c0) * r2


@_inline
def _reduce(x):
    """(k, r) with x = k ln 2 + r, k an integer (as a float), |r| <= ln2/2 + tiny."""
    k = (x * _LOG2E + _ROUND) - _ROUND
    return k, (x - k * _LN2_HI) - k * _LN2_LO


@_inline
def exp(x):
    """e^x (module table)."""
    xc = min(max(x, _EXP_UNDER), _EXP_OVER)  # NaN handled by the last select
    k, r = _reduce(xc)
    er = 1.0 + (r + _exp_poly(r))
    # 2^k as 2^(k - 1) * 2, so that k = 1024 (x in (709.09, 709.78]) stays finite. The shift
    # by 52 keeps the low 12 bits of k + 1022, in [1, 2046]: the exponent field of 2^(k - 1).
    y = (er * _from_bits((_int_bits(k) + 1022) << 52)) * 2.0
    y = y if x <= _EXP_OVER else np.inf
    y = y if x >= _EXP_UNDER else 0.0
    return y if x == x else x


@_inline
def expm1(x):
    """e^x - 1 for 0 <= x <= 44 (module table; used by :func:`tanh`)."""
    k, r = _reduce(x)
    p = r + _exp_poly(r)  # e^r - 1
    two_k = _from_bits((_int_bits(k) + 1023) << 52)
    return two_k * p + (two_k - 1.0)


@_inline
def _log_poly(t):
    """1/3 + t/5 + t^2/7 + ... + t^9/21 (t = s^2 <= 0.0295 in :func:`log`) by Estrin's scheme:
    pairs 1/(4j + 3) + t/(4j + 5), then pairs of those with t^2, t^4, and t^8."""
    t2 = t * t
    t4 = t2 * t2
    a0 = fma(1.0 / 5.0, t, 1.0 / 3.0)
    a1 = fma(1.0 / 9.0, t, 1.0 / 7.0)
    a2 = fma(1.0 / 13.0, t, 1.0 / 11.0)
    a3 = fma(1.0 / 17.0, t, 1.0 / 15.0)
    a4 = fma(1.0 / 21.0, t, 1.0 / 19.0)
    b0 = fma(a1, t2, a0)
    b1 = fma(a3, t2, a2)
    return fma(a4, t4 * t4, fma(b1, t4, b0))


@_inline
def log(x):
    """Natural logarithm (module table)."""
    tiny = x < 2.2250738585072014e-308  # subnormal (or 0, negative): rescale by 2^54
    xs = x * 18014398509481984.0 if tiny else x
    bits = _bits(xs)
    e = ((bits >> 52) & 0x7FF) - (1077 if tiny else 1023)
    m = _from_bits((bits & 0x000FFFFFFFFFFFFF) | 0x3FF0000000000000)  # [1, 2)
    big = m > _SQRT2
    m = m * 0.5 if big else m
    ef = _float_of(e + 1 if big else e)
    s = (m - 1.0) / (m + 1.0)
    s2 = s * s
    p = _log_poly(s2)
    two_s = 2.0 * s
    y = ef * _LN2_HI + (two_s + (two_s * s2 * p + ef * _LN2_LO))
    y = y if x < np.inf else x  # inf, NaN
    y = y if x > 0.0 else (-np.inf if x == 0.0 else np.nan)
    return y if x == x else x


@_inline
def log1p(y):
    """log(1 + y) (module table)."""
    u = 1.0 + y
    out = log(u) + (y - (u - 1.0)) / u
    out = out if u < np.inf else u
    return out if u != 0.0 else -np.inf


@_inline
def atanh(x):
    """atanh(x) = sign(x) 0.5 log1p(2|x|/(1-|x|)): the transformed error z1 = atanh(e1/m) of
    eq. 48; odd, accurate at both ends; +-inf at +-1, NaN beyond."""
    a = abs(x)
    r = 0.5 * log1p(2.0 * a / (1.0 - a))
    return r if x >= 0.0 else -r


@_inline
def tanh(x):
    """Hyperbolic tangent (module table)."""
    a = abs(x)
    a = a if not a > 22.0 else 22.0  # tanh(22) rounds to 1; NaN passes
    big_e = expm1(2.0 * a)
    t = big_e / (big_e + 2.0)
    t = t if a == a else a
    return t if x >= 0.0 else -t


@_inline
def sig(x, a):
    """sig(x)^a = sign(x) |x|^a of the finite-time terms (eqs. 49, 50, 53); 0 at x = 0."""
    r = exp(a * log(abs(x)))
    return r if x > 0.0 else (-r if x < 0.0 else x * 0.0)


_PIO2_1 = 1.57079632673412561417e+00  # pi/2 to 33 bits: k * _PIO2_1 exact for |k| < 2^20
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_TWO_OVER_PI = 0.6366197723675814
#: Largest |x| of the vectorised :func:`cos_sin`: the three-part reduction leaves an absolute
#: error below 1e-26 there (k * 8.5e-32, the omitted tail of pi/2).
TRIG_MAX = 1.0e5


@_inline
def _sin_poly(r, r2):
    """sin r by its Taylor polynomial to r^15, |r| <= pi/4."""
    p = -1.0 / 1307674368000.0
    p = fma(p, r2, 1.0 / 6227020800.0)
    p = fma(p, r2, -1.0 / 39916800.0)
    p = fma(p, r2, 1.0 / 362880.0)
    p = fma(p, r2, -1.0 / 5040.0)
    p = fma(p, r2, 1.0 / 120.0)
    p = fma(p, r2, -1.0 / 6.0)
    return r + r * r2 * p


@_inline
def _cos_poly(r2):
    """cos r by its Taylor polynomial to r^16, |r| <= pi/4."""
    p = 1.0 / 20922789888000.0
    p = fma(p, r2, -1.0 / 87178291200.0)
    p = fma(p, r2, 1.0 / 479001600.0)
    p = fma(p, r2, -1.0 / 3628800.0)
    p = fma(p, r2, 1.0 / 40320.0)
    p = fma(p, r2, -1.0 / 720.0)
    p = fma(p, r2, 1.0 / 24.0)
    return 1.0 - 0.5 * r2 + r2 * r2 * p


@jit
def cos_sin(x, c, s):
    """c = cos x, s = sin x for the array x (the headings psi of eq. 41). While every |x| <=
    TRIG_MAX: x = k pi/2 + r (three-part Cody-Waite reduction, |r| <= pi/4), the Taylor
    polynomials of sin r and cos r (to r^15, r^16; truncation < 1e-16 relative) and the
    quadrant k mod 4 by selects, in a loop that vectorises; otherwise (or with a NaN) libm.
    Accurate to a few ulp except beside the zeros of cos and sin, where the error is absolute
    (below 1e-26 up to TRIG_MAX, from the reduction)."""
    n = x.shape[0]
    ok = True
    for i in range(n):
        ok = ok and abs(x[i]) <= TRIG_MAX
    if not ok:
        for i in range(n):
            c[i] = np.cos(x[i])
            s[i] = np.sin(x[i])
        return
    for i in range(n):
        xi = x[i]
        k = (xi * _TWO_OVER_PI + _ROUND) - _ROUND
        r = ((xi - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
        r2 = r * r
        sr = _sin_poly(r, r2)
        cr = _cos_poly(r2)
        q = _int_bits(k) & 3  # k mod 4 (_MAGIC is a multiple of 4)
        swap = (q & 1) == 1
        sv = cr if swap else sr
        cv = sr if swap else cr
        s[i] = -sv if q >= 2 else sv
        c[i] = -cv if (q == 1 or q == 2) else cv


@_inline
def wrap_angle(x):
    """Wrap an angle into (-pi, pi] (the heading error of eq. 18; docs/reading.md)."""
    y = np.pi - x
    w = np.pi - (y - 2.0 * np.pi * np.floor(y / (2.0 * np.pi)))
    # y / 2 pi can round to an integer beside odd multiples of pi: bring w back into range.
    w = w - 2.0 * np.pi if w > np.pi else w
    return w + 2.0 * np.pi if w < -np.pi else w


__all__ = ["jit", "jit_alloc", "jit_entry", "jit_inner", "jit_sum", "exp", "expm1", "log", "log1p", "atanh", "tanh", "sig",
           "wrap_angle", "cos_sin", "flat", "view", "fma"]
