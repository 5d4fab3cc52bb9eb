"""The branch-free scalar math of :mod:`flotilla.vmath` against NumPy (libm) and exact
arithmetic: wide random ranges (log-uniform magnitudes, both signs) and the special values.

The functions are inlined into the engine's loops; here small compiled wrappers loop over an
array, built with the core's compile options (NumPy's error model: a division by zero gives
inf/NaN instead of raising, as inside the engine).

Errors are measured in ulps of the reference, ``|got - want| / spacing(|want|)``. The
reference itself is NumPy's libm, which is within 1 ulp (glibc's exp, log, log1p, tanh,
atanh, sin, cos are correctly rounded in nearly all cases), so every tolerance below is the
function's own error budget plus 1 ulp for the reference.
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext
from fractions import Fraction

import numpy as np
from numba import njit

from flotilla import vmath as vm

#: Unit roundoff of float64 (half an ulp at 1).
U = 2.0 ** -53
TINY = np.finfo(float).tiny  # smallest normal, 2.2e-308
DMAX = np.finfo(float).max
SUB = np.array([5e-324, 1e-320, 3.3e-310, 2.2250738585072009e-308])  # subnormals
NAN, INF = np.nan, np.inf

#: No cache=True: Numba's cache does not notice a change in an inlined callee (vmath), so a
#: cached wrapper could go on testing an old version of the functions.
cjit = njit(error_model="numpy")

# Rows of _unary's output.
EXP, EXPM1, LOG, LOG1P, ATANH, TANH, WRAP = range(7)


@cjit
def _unary(x):
    """Every one-argument function of vmath on every element of x: (7, len(x))."""
    out = np.empty((7, x.shape[0]))
    for i in range(x.shape[0]):
        v = x[i]
        out[0, i] = vm.exp(v)
        out[1, i] = vm.expm1(v)
        out[2, i] = vm.log(v)
        out[3, i] = vm.log1p(v)
        out[4, i] = vm.atanh(v)
        out[5, i] = vm.tanh(v)
        out[6, i] = vm.wrap_angle(v)
    return out


@cjit
def _sig(x, a):
    out = np.empty_like(x)
    for i in range(x.shape[0]):
        out[i] = vm.sig(x[i], a[i])
    return out


@cjit
def _fma(a, b, c):
    """(fma(a, b, c), a * b + c) element-wise (the second rounded twice)."""
    out = np.empty((2, a.shape[0]))
    for i in range(a.shape[0]):
        out[0, i] = vm.fma(a[i], b[i], c[i])
        out[1, i] = a[i] * b[i] + c[i]
    return out


def f(row, x):
    return _unary(np.atleast_1d(np.asarray(x, dtype=np.float64)))[row]


def ulps(got, want):
    """|got - want| in ulps of want; 0 where both are the same (incl. inf, NaN); inf where a
    special value differs."""
    got = np.asarray(got, float)
    want = np.asarray(want, float)
    same = (got == want) | (np.isnan(got) & np.isnan(want))
    with np.errstate(invalid="ignore"):
        e = np.abs(got - want) / np.spacing(np.abs(want))
    return np.where(same, 0.0, np.where(np.isfinite(e), e, np.inf))


def logu(rng, lo, hi, n, signed=True):
    """n magnitudes log-uniform in [10^lo, 10^hi], random signs if signed."""
    m = 10.0 ** rng.uniform(lo, hi, n)
    return m * rng.choice([-1.0, 1.0], n) if signed else m


def same_bits(a, b):
    """Equal including NaN == NaN and the sign of zero."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    return np.array_equal(a.view(np.int64), b.view(np.int64)) or (
        np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b)))


@cjit
def _conversions(k, n):
    """(int64(k) from vmath._int_bits's low bits, float64(n) by vmath._float_of)."""
    ki = np.empty(k.shape[0], np.int64)
    nf = np.empty(n.shape[0])
    for i in range(k.shape[0]):
        ki[i] = vm._int_bits(k[i])
    for i in range(n.shape[0]):
        nf[i] = vm._float_of(n[i])
    return ki, nf


def test_conversions_without_conversion_instructions_are_exact():
    """_int_bits keeps k's two's-complement low bits (what exp's exponent field, expm1's and
    cos_sin's quadrant use), _float_of is float(n): exact for every integer |k|, |n| < 2^51,
    checked at random and at the ends."""
    rng = np.random.default_rng(7)
    ints = np.concatenate([rng.integers(-2 ** 51 + 1, 2 ** 51, 100_000), np.arange(-3000, 3000),
                           [2 ** 51 - 1, -2 ** 51 + 1, 0]]).astype(np.int64)
    ki, nf = _conversions(ints.astype(np.float64), ints)
    low = np.int64(2 ** 51 - 1)
    assert np.array_equal(ki & low, ints & low)
    assert np.array_equal(nf, ints.astype(np.float64))
    assert np.array_equal(ki - ints, np.full(ints.shape, 0x4338000000000000))
    assert np.array_equal((ki[-6003:-3] + 1022) << 52, (ints[-6003:-3] + 1022) << 52)


# ---------------------------------------------------------------------------------------------
# exp, expm1
# ---------------------------------------------------------------------------------------------

def test_exp_wide_range():
    """Allowed 2 ulp. Budget: the Cody-Waite reduction r = (x - k ln2_hi) - k ln2_lo is exact
    in its first product and rounds once (< 0.5 ulp of r, i.e. < 2^-54 relative in e^r); the
    degree-13 Taylor tail is < 1e-17; 1 + (r + p) rounds once (0.5 ulp), the scaling by 2^k
    is exact: < 1 ulp, plus NumPy's < 1 ulp. Measured 1 ulp."""
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-707.7, 709.78, 100_000),
                        logu(rng, -300, math.log10(707.7), 50_000),
                        rng.uniform(709.0, 709.782712893384, 5_000),  # 2^k split, k = 1024
                        rng.uniform(-707.7, -700.0, 5_000)])
    err = ulps(f(EXP, x), np.exp(x))
    assert err.max() <= 2.0, (err.max(), x[err.argmax()])


def test_exp_special_values():
    got = f(EXP, [0.0, -0.0, 1.0, -1.0, INF, -INF, NAN, 1e-310, -1e-310])
    assert got[0] == 1.0 and got[1] == 1.0
    assert ulps(got[2], math.e) <= 1.0 and ulps(got[3], 1.0 / math.e) <= 1.0
    assert got[4] == INF and got[5] == 0.0 and math.isnan(got[6])
    assert got[7] == 1.0 and got[8] == 1.0  # subnormal arguments
    # overflow: exactly at ln(DBL_MAX) (rounded) finite as in libm, one ulp above it inf
    x_over = 709.782712893384
    assert np.exp(x_over) < INF  # precondition: libm's threshold is the same double
    assert ulps(f(EXP, x_over)[0], np.exp(x_over)) <= 2.0
    assert f(EXP, np.nextafter(x_over, INF))[0] == INF
    assert f(EXP, 710.0)[0] == INF and f(EXP, DMAX)[0] == INF
    # documented underflow: 0 below -707.7 (libm gives subnormals from -708.4 on)
    assert ulps(f(EXP, -707.7)[0], np.exp(-707.7)) <= 2.0
    assert f(EXP, -707.7)[0] > TINY
    below = np.array([np.nextafter(-707.7, -INF), -708.0, -708.5, -745.0, -1e300])
    np.testing.assert_array_equal(f(EXP, below), 0.0)
    assert np.exp(-708.5) > 0.0  # (where libm is subnormal, not 0)


def test_expm1_documented_domain():
    """expm1 is documented for 0 <= x <= 44 (the 2|x| of tanh). Allowed 3 ulp. Budget:
    e^r - 1 = r + p within 1 ulp (as in exp); 2^k p + (2^k - 1) adds two roundings (2^k - 1
    is exact for k <= 53), about 1 ulp of the result; NumPy < 1 ulp. Measured 2 ulp."""
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.uniform(0.0, 44.0, 100_000), logu(rng, -300, math.log10(44.0),
                                                               50_000, signed=False)])
    err = ulps(f(EXPM1, x), np.expm1(x))
    assert err.max() <= 3.0, (err.max(), x[err.argmax()])
    assert f(EXPM1, 0.0)[0] == 0.0
    np.testing.assert_array_equal(f(EXPM1, SUB), SUB)  # e^x - 1 = x to the last bit
    assert ulps(f(EXPM1, 44.0)[0], np.expm1(44.0)) <= 3.0
    assert math.isnan(f(EXPM1, NAN)[0])


# ---------------------------------------------------------------------------------------------
# log, log1p
# ---------------------------------------------------------------------------------------------

def test_log_wide_range():
    """Allowed 3 ulp. Budget: s = (m - 1)/(m + 1) rounds once (m - 1 is exact), 0.5 ulp of the
    leading term 2s; the polynomial terms are <= s^2/3 < 0.01 of it (Horner without fma, a
    fraction of an ulp); the final two additions 1 ulp; NumPy < 1 ulp. Measured 2 ulp, on
    normal numbers over the whole range, near 1 (where log is small and only the relative
    error counts) and on subnormals (rescaled by 2^54)."""
    rng = np.random.default_rng(2)
    x = np.concatenate([10.0 ** rng.uniform(-307.6, 308.25, 100_000),
                        1.0 + logu(rng, -16, -0.3, 50_000),
                        rng.uniform(0.0, 1.0, 20_000) * TINY, SUB, [TINY, DMAX, 2.0, 0.5]])
    x = x[x > 0.0]
    err = ulps(f(LOG, x), np.log(x))
    assert err.max() <= 3.0, (err.max(), x[err.argmax()])


def test_log_special_values():
    got = f(LOG, [0.0, -0.0, -1.0, -TINY, -INF, INF, NAN, 1.0, 5e-324, 2.0])
    assert got[0] == -INF and got[1] == -INF
    assert np.isnan(got[2:5]).all()  # negative arguments
    assert got[5] == INF and math.isnan(got[6])
    assert got[7] == 0.0  # exactly
    assert ulps(got[8], np.log(5e-324)) <= 1.0  # -744.44, the smallest subnormal
    assert ulps(got[9], math.log(2.0)) <= 1.0


def test_log1p_wide_range():
    """Allowed 3 ulp: log's budget (above) on u = fl(1 + y), the correction (y - (u - 1))/u
    restores the rounding of u to within an ulp of the correction itself. Positive y over the
    whole range, negative y from -1e-300 to just above -1 (both log-uniform). Measured 2 ulp."""
    rng = np.random.default_rng(3)
    y = np.concatenate([logu(rng, -300, 300, 60_000, signed=False),
                        -logu(rng, -300, -1e-17, 60_000, signed=False),
                        -(1.0 - logu(rng, -16, -0.3, 30_000, signed=False))])
    y = y[y > -1.0]
    err = ulps(f(LOG1P, y), np.log1p(y))
    assert err.max() <= 3.0, (err.max(), y[err.argmax()])


def test_log1p_special_values():
    got = f(LOG1P, [0.0, -1.0, -2.0, -INF, INF, NAN, DMAX])
    assert got[0] == 0.0 and got[1] == -INF
    assert np.isnan(got[2]) and np.isnan(got[3])
    assert got[4] == INF and math.isnan(got[5])
    assert ulps(got[6], np.log1p(DMAX)) <= 3.0
    np.testing.assert_array_equal(f(LOG1P, SUB), SUB)  # log(1 + y) = y to the last bit
    np.testing.assert_array_equal(f(LOG1P, -SUB), -SUB)
    assert f(LOG1P, 1e-300)[0] == 1e-300


# ---------------------------------------------------------------------------------------------
# atanh, tanh
# ---------------------------------------------------------------------------------------------

def test_atanh_accurate_and_odd():
    """atanh x = sign(x) 0.5 log1p(2|x|/(1 - |x|)): allowed 3 ulp of libm's atanh over
    |x| < 0.5 and near both ends. Budget: 2|x| is exact and 1 - |x| too for |x| >= 0.5
    (Sterbenz; for |x| < 0.5 its rounding moves w by u while w/(1 + w) <= 2); the division
    rounds once; log1p damps a relative change of w by its condition number
    w/((1 + w) log1p w) <= 1 (w >= 0) and adds its own <= 2 ulp; NumPy < 1 ulp. Measured
    2 ulp (|x| < 0.5) and 1 ulp (near +-1). Odd to the last bit (the sign is applied last)."""
    rng = np.random.default_rng(4)
    small = logu(rng, -300, math.log10(0.5), 100_000)
    near_one = 1.0 - logu(rng, -16, math.log10(0.5), 50_000, signed=False)
    x = np.concatenate([small, near_one, -near_one, SUB, -SUB, [0.5, -0.4999999999999999]])
    got = f(ATANH, x)
    err = ulps(got, np.arctanh(x))
    assert err.max() <= 3.0, (err.max(), x[err.argmax()])
    np.testing.assert_array_equal(f(ATANH, -x), -got)
    np.testing.assert_array_equal(f(ATANH, SUB), SUB)  # atanh x = x to the last bit


def test_atanh_special_values():
    got = f(ATANH, [0.0, 1.0, -1.0, 1.5, -1.5, np.nextafter(1.0, 2.0), INF, -INF, NAN])
    assert got[0] == 0.0
    assert got[1] == INF and got[2] == -INF  # on the funnel wall
    assert np.isnan(got[3:]).all()  # outside the funnel, and NaN in NaN out
    # the largest double below 1 (z1 of an error one ulp inside the funnel)
    x = np.nextafter(1.0, 0.0)
    assert ulps(f(ATANH, x)[0], np.arctanh(x)) <= 3.0


def test_tanh_wide_range_and_cap():
    """Allowed 3 ulp. Budget: E = expm1(2|x|) within 3 ulp (its own budget above) enters
    t = E/(E + 2) damped by 2/(E + 2) <= 1; the addition and the division 1 ulp; NumPy 1 ulp.
    Measured 2 ulp. Includes the cap: |x| > 22 returns 1 exactly, where tanh rounds to 1
    (1 - tanh 22 = 1.6e-19 < u)."""
    rng = np.random.default_rng(6)
    x = np.concatenate([logu(rng, -300, math.log10(30.0), 100_000),
                        rng.uniform(-25.0, 25.0, 50_000), rng.uniform(18.0, 23.0, 20_000),
                        SUB, -SUB])
    got = f(TANH, x)
    err = ulps(got, np.tanh(x))
    assert err.max() <= 3.0, (err.max(), x[err.argmax()])
    np.testing.assert_array_equal(f(TANH, -x), -got)  # odd, exactly (sign(x) t)
    np.testing.assert_array_equal(f(TANH, SUB), SUB)
    cap = f(TANH, [22.0, np.nextafter(22.0, 30.0), -22.0, 1e300, -DMAX, INF, -INF, NAN])
    np.testing.assert_array_equal(cap[:7], [1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
    assert math.isnan(cap[7])
    assert f(TANH, 0.0)[0] == 0.0


# ---------------------------------------------------------------------------------------------
# sig
# ---------------------------------------------------------------------------------------------

def test_sig_wide_range():
    """sig(x)^a = sign(x) exp(a log|x|) against sign(x) |x|^a (NumPy's pow, < 1 ulp).
    exp(a log|x|) turns the absolute error of a log|x| into a relative error: log's <= 3 ulp
    (<= 6u relative) and the product's rounding amplified by L = |a log|x||, plus exp's and
    pow's ulp. Allowed: u (4 + 4L) relative; measured 0.45 of it (1.8 u (1 + L)). Random a in
    (0.05, 2) and the paper's kr = 0.6, |x| log-uniform over 1e-300..1e300 (where the result
    is a normal number), both signs."""
    rng = np.random.default_rng(7)
    x = logu(rng, -300, 300, 150_000)
    a = np.where(rng.random(x.size) < 0.5, 0.6, rng.uniform(0.05, 2.0, x.size))
    keep = np.abs(a * np.log(np.abs(x))) < 700.0
    x, a = x[keep], a[keep]
    got = _sig(x, a)
    want = np.sign(x) * np.abs(x) ** a
    big_l = np.abs(a * np.log(np.abs(x)))
    rel = np.abs(got - want) / np.abs(want)
    ratio = rel / (U * (4.0 + 4.0 * big_l))
    assert ratio.max() <= 1.0, (ratio.max(), x[ratio.argmax()], a[ratio.argmax()])
    assert (rel / U).max() > 100.0  # the amplification is real (up to ~1e3 u at L ~ 600)
    np.testing.assert_array_equal(_sig(-x, a), -got)  # odd, exactly


def test_sig_special_values():
    x = np.array([0.0, -0.0, 1.0, -1.0, INF, -INF, NAN, 5e-324, -5e-324])
    got = _sig(x, np.full(x.size, 0.6))
    assert got[0] == 0.0 and got[1] == 0.0  # 0 at x = 0 (sig is continuous there)
    assert got[2] == 1.0 and got[3] == -1.0  # exactly: log 1 = 0
    assert got[4] == INF and got[5] == -INF and math.isnan(got[6])
    # the smallest subnormal: L = 0.6 * 744.4 = 446.7, same relative bound as above
    sub_l = 0.6 * -math.log(5e-324)
    assert abs(got[7] / 5e-324 ** 0.6 - 1.0) <= U * (4.0 + 4.0 * sub_l) and got[8] == -got[7]
    # a = 1 gives x back to the amplified log error (L = |log x| <= 16 here)
    y = np.array([3.7, -0.02, 1e7])
    np.testing.assert_allclose(_sig(y, np.ones(3)), y, rtol=U * (4 + 4 * 16.2))


# ---------------------------------------------------------------------------------------------
# wrap_angle
# ---------------------------------------------------------------------------------------------

with localcontext() as _ctx:
    _ctx.prec = 60
    _PI = Fraction(Decimal("3.14159265358979323846264338327950288419716939937510582097494"))


def _wrap_exact(x):
    """The exact wrap of the double x into (-pi, pi] with the true pi (to 60 digits)."""
    y = _PI - Fraction(x)
    k = math.floor(y / (2 * _PI))
    return float(_PI - (y - 2 * _PI * k))


def test_wrap_angle_accuracy():
    """pi - (y - 2 pi floor(y / 2 pi)), y = pi - x, against the exact wrap with the true pi.
    Budget (absolute): the roundings of y, of 2 pi floor(..) and of the two subtractions,
    each <= u max(|x|, pi), plus |k| |fl(2 pi) - 2 pi| = |k| 2.4e-16 ~ 0.35 u |x| for
    k = floor(y / 2 pi): allowed 4 u max(|x|, pi) (measured 2.5 u max(|x|, pi)); over
    |x| <= 1e5 (the headings' range, TRIG_MAX) and a few turns."""
    rng = np.random.default_rng(8)
    x = np.concatenate([rng.uniform(-20.0, 20.0, 1500), logu(rng, -10, 5, 1500)])
    got = f(WRAP, x)
    want = np.array([_wrap_exact(v) for v in x])
    scale = U * np.maximum(np.abs(x), math.pi)
    assert (np.abs(got - want) / scale).max() <= 4.0
    assert np.all((got > -math.pi) & (got <= math.pi))  # random values keep the range
    # the documented half-open range at the two ends, exactly
    np.testing.assert_array_equal(f(WRAP, [math.pi, -math.pi, 3 * math.pi, 0.0]),
                                  [math.pi, math.pi, math.pi, 0.0])
    # one ulp above fl(pi) the exact wrap, -pi + 5.7e-16, rounds to -fl(pi) (> -pi itself)
    above = np.nextafter(math.pi, 4.0)
    assert f(WRAP, above)[0] == _wrap_exact(above) == -math.pi
    assert math.isnan(f(WRAP, NAN)[0]) and math.isnan(f(WRAP, INF)[0])


def test_wrap_angle_stays_in_range_beside_odd_multiples_of_pi():
    """Just above an odd multiple of pi, y / 2 pi rounds to an integer and r = y - 2 pi
    floor(..) comes out slightly negative, so pi - r = pi + 1.4e-14 here, outside the range
    and 2 pi away from the exact wrap (-pi + 1.4e-14; cos and sin are right, the heading
    error of eq. 18 is at the wrong end) unless wrap_angle brings it back into range, as it
    does."""
    x = np.array([122.52211349000194, -103.67255756846316])
    want = np.array([_wrap_exact(v) for v in x])
    assert np.all(want < -3.14159265358)  # the exact wraps are just above -pi
    got = f(WRAP, x)
    assert np.all((got > -math.pi) & (got <= math.pi)), got
    assert np.all(np.abs(got - want) <= 4 * U * np.abs(x)), (got, want)


# ---------------------------------------------------------------------------------------------
# cos_sin
# ---------------------------------------------------------------------------------------------

#: pi/2 - (PIO2_1 + PIO2_2 + PIO2_3): the tail the three-part reduction leaves out (fdlibm's
#: pio2_3t), so r carries an absolute error of |k| 8.5e-32.
_PIO2_TAIL = 8.47842766036889956997e-32


def _cos_sin(x):
    x = np.ascontiguousarray(x, dtype=np.float64)
    c = np.empty_like(x)
    s = np.empty_like(x)
    vm.cos_sin(x, c, s)
    return c, s


def test_cos_sin_vectorised_range():
    """|x| <= TRIG_MAX: x = k pi/2 + r, the Taylor polynomials of sin r, cos r. Allowed:
    3 ulp of the value + (|k| + 1) 1e-31 absolute. Budget: the polynomials (truncation
    < 1e-16 relative), their fma Horner steps and the final sum within 2 ulp, NumPy 1 ulp;
    the reduction's left-out tail |k| 8.5e-32 is absolute, so near the zeros of cos and sin
    (x beside k pi/2, values down to ~1e-17) it is many ulps (measured up to 1e5 ulps) yet
    below 6.5e-27. Measured: 2 ulp on random x, 0.85 of the bound at most (at the zeros)."""
    rng = np.random.default_rng(9)
    k_grid = np.arange(-63_661, 63_662, 7)
    x = np.concatenate([rng.uniform(-vm.TRIG_MAX, vm.TRIG_MAX, 100_000),
                        logu(rng, -300, 5, 50_000), k_grid * (math.pi / 2),
                        np.nextafter(k_grid * (math.pi / 2), INF), SUB,
                        [vm.TRIG_MAX, -vm.TRIG_MAX, 0.0, -0.0]])
    x = x[np.abs(x) <= vm.TRIG_MAX]
    c, s = _cos_sin(x)
    k = np.abs(np.round(x / (math.pi / 2)))
    for got, want in ((c, np.cos(x)), (s, np.sin(x))):
        bound = 3.0 * np.spacing(np.abs(want)) + (k + 1.0) * 1e-31
        ratio = np.abs(got - want) / bound
        assert ratio.max() <= 1.0, (ratio.max(), x[ratio.argmax()])
    assert ulps(c, np.cos(x)).max() > 100.0  # the tail is visible (why the bound has it)
    np.testing.assert_array_equal([c[-2:], s[-2:]], [[1.0, 1.0], [0.0, 0.0]])
    np.testing.assert_array_equal(_cos_sin(SUB)[1], SUB)  # sin x = x to the last bit


def test_cos_sin_falls_back_to_libm_exactly():
    """Any |x| > TRIG_MAX (or a NaN, or inf) anywhere in the array sends the whole array to
    libm: every element then equals math.cos / math.sin bit for bit. The same finite
    elements without the outlier take the polynomial path, which differs from libm in some
    of them (else this test could not tell the paths apart)."""
    rng = np.random.default_rng(10)
    finite = np.concatenate([rng.uniform(-vm.TRIG_MAX, vm.TRIG_MAX, 300),
                             rng.uniform(-4.0, 4.0, 100)])
    c_vec, s_vec = _cos_sin(finite)
    libm_c = np.array([math.cos(v) for v in finite])
    libm_s = np.array([math.sin(v) for v in finite])
    assert not (np.array_equal(c_vec, libm_c) and np.array_equal(s_vec, libm_s))
    for outlier in (np.nextafter(vm.TRIG_MAX, INF), -1.5e5, 1e300, INF, NAN):
        x = np.concatenate([finite, [outlier]])
        c, s = _cos_sin(x)
        assert same_bits(c[:-1], libm_c) and same_bits(s[:-1], libm_s), outlier
        if math.isfinite(outlier):
            assert c[-1] == math.cos(outlier) and s[-1] == math.sin(outlier)
        else:
            assert math.isnan(c[-1]) and math.isnan(s[-1])  # cos(inf), cos(NaN)


# ---------------------------------------------------------------------------------------------
# fma
# ---------------------------------------------------------------------------------------------

def test_fma_is_fused():
    """One rounding of the exact a b + c: (1 + 2^-52)(1 - 2^-52) - 1 = -2^-104 exactly, which
    a * b + c (product rounded to 1 first) gives as 0; and on random triples the exact
    rational a b + c rounded once (Fraction -> float is correctly rounded), bit for bit."""
    a = np.array([1.0 + 2.0 ** -52])
    b = np.array([1.0 - 2.0 ** -52])
    fused, plain = _fma(a, b, np.array([-1.0]))
    assert fused[0] == -(2.0 ** -104) and plain[0] == 0.0
    rng = np.random.default_rng(11)
    n = 2000
    a = logu(rng, -100, 100, n)
    b = logu(rng, -100, 100, n)
    c = -a * b * (1.0 + rng.normal(0.0, 1e-8, n))  # near-cancelling: the hard case
    c[::4] = logu(rng, -200, 200, n // 4 + (n % 4 > 0))
    fused, plain = _fma(a, b, c)
    exact = np.array([float(Fraction(ai) * Fraction(bi) + Fraction(ci))
                      for ai, bi, ci in zip(a, b, c)])
    np.testing.assert_array_equal(fused, exact)
    assert np.any(plain != exact)  # double rounding differs somewhere (the check can fail)
    special = _fma(np.array([INF, NAN, 1.0, 0.0]), np.array([0.0, 1.0, NAN, INF]),
                   np.array([1.0, 1.0, 1.0, 1.0]))[0]
    assert np.isnan(special).all()


# ---------------------------------------------------------------------------------------------
# NaN in, NaN out
# ---------------------------------------------------------------------------------------------

def test_nan_in_nan_out():
    """Every function returns NaN for a NaN argument (the loop's divergence check relies on
    non-finite values propagating), including NaNs with a sign bit or a payload."""
    nans = np.array([NAN, -NAN, np.frombuffer(np.int64(0x7FF0000000000001).tobytes())[0]])
    assert np.isnan(nans).all()
    assert np.isnan(_unary(nans)).all()
    assert np.isnan(_sig(nans, np.full(3, 0.6))).all()
    assert np.isnan(_sig(np.array([2.0]), np.array([NAN]))).all()
    assert np.isnan(np.concatenate(_cos_sin(nans))).all()
