"""Vectorisable natural logarithm and exponential for the numba kernels (the one implementation
the batch simulator and the onboard node both use).

``math.log`` / ``math.exp`` compile to calls into the C library, which LLVM cannot vectorise
(this numba has no SVML), so every call costs a scalar libm call. The functions here are written
as plain IEEE float64 arithmetic and integer bit manipulation, without branches that depend on
the data (selects only), so that LLVM's loop vectoriser turns a loop over candidates or agents
into SIMD code. The same function called from scalar code and from a vectorised loop performs
the same IEEE operations in the same order (numba does not contract a * b + c into an FMA unless
fastmath is on, and nothing here uses fastmath), so its results are bit-identical either way: the
kernel and the onboard node get the same numbers.

Algorithms: Sun's fdlibm ``e_log.c`` and ``e_exp.c`` (Copyright (C) 1993 by Sun Microsystems,
Inc.; "Permission to use, copy, modify, and distribute this software is freely granted, provided
that this notice is preserved"), with their branches on the argument turned into selects. fdlibm
documents an error below 1 ulp for both. Measured bounds, asserted by ``tests/test_fastmath.py``
against ``math.log`` / ``math.exp`` on dense grids over the whole float64 range, on
hypothesis-drawn arguments and at the edge cases (0, subnormals, the largest and smallest
finite values, inf, nan):

* :func:`fast_log`: at most 1 ulp from the correctly rounded result (libm's), every finite
  x > 0 including subnormals; log(0) = -inf, log(x < 0) = nan, log(inf) = inf, log(nan) = nan.
* :func:`fast_exp`: at most 1 ulp for results in the normal range (x in [-708.39, 709.78]);
  exp(x > 709.78) = inf, exp(x < -745.13) = 0; results in the subnormal range (x in
  [-745.13, -708.39]) keep an absolute error below 2^-1074 * 2 (the last bits of a subnormal);
  exp(nan) = nan.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

# ---------------------------------------------------------------- bit casts (no-ops in machine
# code: they let integer bit tricks act on a float's representation inside vectorised loops)


@intrinsic
def f64_bits(typingctx, x):
    """The IEEE 754 bit pattern of a float64 as an int64 (a register reinterpretation)."""
    if not isinstance(x, types.Float) or x.bitwidth != 64:
        return None
    sig = types.int64(types.float64)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))

    return sig, codegen


@intrinsic
def bits_f64(typingctx, i):
    """The float64 whose IEEE 754 bit pattern is the int64 ``i`` (inverse of f64_bits)."""
    if not isinstance(i, types.Integer) or i.bitwidth != 64:
        return None
    sig = types.float64(i)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())

    return sig, codegen


@intrinsic
def fdiv(typingctx, a, b):
    """a / b for float64 as the bare IEEE division: numba's ``/`` tests for a zero divisor to
    raise ZeroDivisionError (unless the caller compiles with error_model="numpy"), and that test
    stops LLVM from vectorising the loop. Here b is never zero."""
    if not (isinstance(a, types.Float) and isinstance(b, types.Float)):
        return None
    sig = types.float64(types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fdiv(args[0], args[1])

    return sig, codegen


@intrinsic
def f32_bits(typingctx, x):
    """The IEEE 754 bit pattern of a float32 as an int32 (a register reinterpretation)."""
    if not isinstance(x, types.Float) or x.bitwidth != 32:
        return None
    sig = types.int32(types.float32)

    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(32))

    return sig, codegen


@intrinsic
def fdivf(typingctx, a, b):
    """a / b for float32 as the bare IEEE division (see :func:`fdiv`); a zero b gives +-inf or
    nan, as IEEE says."""
    if not (isinstance(a, types.Float) and isinstance(b, types.Float)):
        return None
    sig = types.float32(types.float32, types.float32)

    def codegen(context, builder, signature, args):
        return builder.fdiv(args[0], args[1])

    return sig, codegen


# ---------------------------------------------------------------- constants (fdlibm)
_LN2_HI = 6.93147180369123816490e-01  # 0x3fe62e42 fee00000
_LN2_LO = 1.90821492927058770002e-10  # 0x3dea39ef 35793c76
_LG1 = 6.666666666666735130e-01
_LG2 = 3.999999999940941908e-01
_LG3 = 2.857142874366239149e-01
_LG4 = 2.222219843214978396e-01
_LG5 = 1.818357216161805012e-01
_LG6 = 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_TWO54 = 1.80143985094819840000e16
_TWO52 = 4503599627370496.0
_TWO52_BITS = np.int64(0x4330000000000000)
_MANT = np.int64(0x000FFFFFFFFFFFFF)
_EXP_MASK = np.int64(0x7FF)
_SQRT2_BITS = np.int64(0x6A09E667F3BCD)  # mantissa bits of sqrt(2)
_INF = np.inf
_NAN = np.nan

_INVLN2 = 1.44269504088896338700e00
_P1 = 1.66666666666666019037e-01
_P2 = -2.77777777770155933842e-03
_P3 = 6.61375632143793436117e-05
_P4 = -1.65339022054652515390e-06
_P5 = 4.13813679705723846039e-08
_EXP_HI = 7.09782712893383973096e02  # above: overflow
_EXP_LO = -7.45133219101941108420e02  # below: underflow to 0
_ROUND = 6755399441055744.0  # 1.5 * 2^52: adding it rounds to an integer (round half even)
_ROUND_BITS = np.int64(0x4338000000000000)


@njit(cache=True, inline="always")
def fast_log(x: float) -> float:
    """Natural logarithm of a float64, vectorisable (fdlibm's e_log.c without branches).

    x = 2^k (1 + f) with sqrt(2)/2 <= 1 + f < sqrt(2); log(1 + f) = f - hfsq + s (hfsq + R(s^2))
    with s = f / (2 + f) and fdlibm's minimax R. Error <= 1 ulp (module docstring); log(0) =
    -inf, negative or nan -> nan, inf -> inf.
    """
    # subnormals: scale into the normal range first (a select, not a branch)
    sub = x < 2.2250738585072014e-308
    xs = x * _TWO54 if sub else x
    hx = f64_bits(xs)
    mant = hx & _MANT
    # normalise 1 + f into [sqrt(2)/2, sqrt(2)): mantissas above sqrt(2)'s take exponent -1
    big = mant > _SQRT2_BITS
    e = ((hx >> 52) & _EXP_MASK) + (np.int64(1) if big else np.int64(0))
    m = bits_f64(mant | (np.int64(0x3FE0000000000000) if big else np.int64(0x3FF0000000000000)))
    # k = e - 1023 (- 54) as a float, exactly, without an int64 -> float64 conversion (AVX2
    # has none for vectors): 2^52 + e has e in its low mantissa bits
    dk = (bits_f64(_TWO52_BITS | e) - _TWO52) - (1077.0 if sub else 1023.0)
    f = m - 1.0
    s = fdiv(f, 2.0 + f)
    z = s * s
    w = z * z
    t1 = w * (_LG2 + w * (_LG4 + w * _LG6))
    t2 = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7)))
    r = t2 + t1
    hfsq = 0.5 * f * f
    y = dk * _LN2_HI - ((hfsq - (s * (hfsq + r) + dk * _LN2_LO)) - f)
    # special arguments
    y = -_INF if x == 0.0 else y
    y = _NAN if not x >= 0.0 else y  # negative or nan
    return _INF if x == _INF else y


@njit(cache=True, inline="always")
def fast_exp(x: float) -> float:
    """e^x of a float64, vectorisable (fdlibm's e_exp.c without branches).

    x = k ln2 + r, |r| <= ln2 / 2, k = round(x / ln2); e^r = 1 + r + r c / (2 - c) with
    c = r - r^2 P(r^2) (fdlibm's minimax P); the result is e^r 2^k, scaled in two halves so that
    results in the subnormal range are formed too. Error <= 1 ulp in the normal range (module
    docstring); inf above 709.78, 0 below -745.13, nan for nan.
    """
    xc = min(max(x, -746.0), 710.0)  # keeps k and the scale factors in range; nan stays nan
    # k = round(x / ln2): adding 1.5 * 2^52 rounds and leaves k in the low mantissa bits, so the
    # integer k is a bit-pattern difference (AVX2 has no float64 -> int64 vector conversion)
    kr = xc * _INVLN2 + _ROUND
    kd = kr - _ROUND
    k = f64_bits(kr) - _ROUND_BITS
    hi = xc - kd * _LN2_HI
    lo = kd * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
    y = 1.0 - ((lo - fdiv(r * c, 2.0 - c)) - hi)
    k1 = k >> 1  # 2^k = 2^k1 * 2^(k - k1), each factor a normal number for |k| <= 1077
    k2 = k - k1
    y = y * bits_f64((k1 + np.int64(1023)) << 52) * bits_f64((k2 + np.int64(1023)) << 52)
    y = _INF if x > _EXP_HI else y
    return 0.0 if x < _EXP_LO else y


@njit(cache=True, inline="always")
def fast_exp_bounded(x: float) -> float:
    """:func:`fast_exp` for |x| <= 708 (the caller guarantees it, e.g. by clamping), with the
    same bits: the same reduction and polynomial, but 2^k applied in one factor (exact for
    |k| <= 1021, as fast_exp's two factors are) and none of the range handling. About a third
    fewer operations; the controller's clipped exponents ([-8, 8]) use it."""
    kr = x * _INVLN2 + _ROUND
    kd = kr - _ROUND
    k = f64_bits(kr) - _ROUND_BITS
    hi = x - kd * _LN2_HI
    lo = kd * _LN2_LO
    r = hi - lo
    t = r * r
    c = r - t * (_P1 + t * (_P2 + t * (_P3 + t * (_P4 + t * _P5))))
    y = 1.0 - ((lo - fdiv(r * c, 2.0 - c)) - hi)
    return y * bits_f64((k + np.int64(1023)) << 52)


# ---------------------------------------------------------------- float32 (8 AVX2 lanes)
@intrinsic
def _logf_split(typingctx, x):
    """(f, k) with x = 2^k (1 + f), sqrt(2)/2 <= 1 + f < sqrt(2), for a normal positive float32
    x, as float32: the range reduction of :func:`fast_logf` on 32-bit integer lanes (numba would
    widen int32 arithmetic to int64, which halves the vector width)."""
    if not isinstance(x, types.Float) or x.bitwidth != 32:
        return None
    sig = types.UniTuple(types.float32, 2)(types.float32)

    def codegen(context, builder, signature, args):
        i32 = ir.IntType(32)
        hx = builder.bitcast(args[0], i32)
        mant = builder.and_(hx, ir.Constant(i32, 0x007FFFFF))
        big = builder.icmp_unsigned(">", mant, ir.Constant(i32, 0x003504F3))  # sqrt(2)'s
        e = builder.and_(builder.lshr(hx, ir.Constant(i32, 23)), ir.Constant(i32, 0xFF))
        e = builder.add(e, builder.zext(big, i32))
        m = builder.or_(mant, builder.select(big, ir.Constant(i32, 0x3F000000),
                                             ir.Constant(i32, 0x3F800000)))
        f = builder.fsub(builder.bitcast(m, ir.FloatType()), ir.Constant(ir.FloatType(), 1.0))
        k = builder.sitofp(builder.sub(e, ir.Constant(i32, 127)), ir.FloatType())
        return context.make_tuple(builder, signature.return_type, [f, k])

    return sig, codegen


#: Largest error of :func:`fast_logf` in float32 ulps of the exact logarithm, measured over every
#: positive finite float32 (0.842, at x = 0.70623, with Estrin's evaluation of the polynomial;
#: Horner's gave 0.829); tests/test_fastmath.py asserts it on a dense subset.
FAST_LOGF_MAX_ULP = 0.85

_F32 = np.float32
_LOGF_P = tuple(_F32(v) for v in (7.0376836292e-2, -1.1514610310e-1, 1.1676998740e-1,
                                  -1.2420140846e-1, 1.4249322787e-1, -1.6668057665e-1,
                                  2.0000714765e-1, -2.4999993993e-1, 3.3333331174e-1))
_LOGF_C0, _LOGF_C1, _LOGF_C2, _LOGF_C3, _LOGF_C4, _LOGF_C5, _LOGF_C6, _LOGF_C7, _LOGF_C8 = _LOGF_P
_LOGF_LN2_LO = _F32(-2.12194440e-4)
_LOGF_LN2_HI = _F32(0.693359375)
_F32_HALF = _F32(0.5)
_F32_MIN_NORMAL = _F32(1.17549435e-38)
_F32_TWO25 = _F32(33554432.0)
_F32_25 = _F32(25.0)
_F32_ZERO = _F32(0.0)
_F32_INF = _F32(np.inf)
_F32_NAN = _F32(np.nan)


@njit(cache=True, inline="always")
def fast_logf(x: np.float32) -> np.float32:
    """Natural logarithm of a float32 in float32 arithmetic, vectorisable over 8 AVX2 lanes
    (Cephes ``logf.c``, S. L. Moshier, without branches; Cephes is freely usable).

    x = 2^k (1 + f), sqrt(2)/2 <= 1 + f < sqrt(2); log(1 + f) = f - f^2 / 2 + f^3 P(f) with
    Cephes' degree-8 minimax P (evaluated by Estrin's scheme), and k ln 2 added in two parts.
    No division. Error bound (measured over every positive finite float32):
    :data:`FAST_LOGF_MAX_ULP` = 0.85 float32 ulp of the exact logarithm. log(0) = -inf,
    negative or nan -> nan, inf -> inf.
    """
    sub = x < _F32_MIN_NORMAL
    xs = x * _F32_TWO25 if sub else x
    f, k = _logf_split(xs)
    k = k - _F32_25 if sub else k
    z = f * f
    # P(f) = C8 + C7 f + ... + C0 f^8 by Estrin's scheme: pairs, then f^2 and f^4 (a chain of 7
    # operations instead of Horner's 16; the search is latency-bound)
    z2 = z * z
    q0 = _LOGF_C7 * f + _LOGF_C8
    q1 = _LOGF_C5 * f + _LOGF_C6
    q2 = _LOGF_C3 * f + _LOGF_C4
    q3 = _LOGF_C1 * f + _LOGF_C2
    r0 = q1 * z + q0
    r1 = q3 * z + q2
    y = (_LOGF_C0 * (z2 * z2) + r1 * z2) + r0
    y = y * f * z
    y = y + k * _LOGF_LN2_LO
    y = y - _F32_HALF * z
    r = f + y
    r = r + k * _LOGF_LN2_HI
    r = -_F32_INF if x == _F32_ZERO else r
    r = _F32_NAN if not x >= _F32_ZERO else r
    return _F32_INF if x == _F32_INF else r


# ---------------------------------------------------------------- sin and cos of 2 pi u
_S1 = -1.66666666666666324348e-01  # fdlibm k_sin.c
_S2 = 8.33333333332248946124e-03
_S3 = -1.98412698298579493134e-04
_S4 = 2.75573137070700676789e-06
_S5 = -2.50507602534068634195e-08
_S6 = 1.58969099521155010221e-10
_C1 = 4.16666666666666019037e-02  # fdlibm k_cos.c
_C2 = -1.38888888888741095749e-03
_C3 = 2.48015872894767294178e-05
_C4 = -2.75573143513906633035e-07
_C5 = 2.08757232129817482790e-09
_C6 = -1.13596475577881948265e-11
_PIO2 = 1.57079632679489655800e00  # pi / 2 rounded to float64
#: Largest absolute error of :func:`sincos_2pi` against extended-precision sin / cos of 2 pi u
#: (measured 1.47e-16 = 1.33 * 2^-53 on 5 million u in [0, 1); asserted by tests/test_fastmath.py).
SINCOS_2PI_MAX_ERR = 1.5e-16
_HI_WORD = np.int64(-4294967296)  # 0xFFFFFFFF00000000: keeps a float64's high 32 bits
_QUARTER_EXP = np.int64(0x0020000000000000)  # 2 in the exponent field: x / 4 as a bit move


@njit(cache=True, inline="always")
def sincos_2pi(u: float) -> tuple[float, float]:
    """(sin(2 pi u), cos(2 pi u)) for u in [0, 1), vectorisable (no branches, no libm).

    The turn is reduced exactly: j = round(4 u), f = 4 u - j in [-1/2, 1/2] (both exact in
    float64), theta = f pi / 2 in [-pi/4, pi/4]; sin and cos of theta are fdlibm's ``k_sin.c`` /
    ``k_cos.c`` kernels (their branches as selects), and the quadrant j mod 4 swaps and negates
    them. Error: below :data:`SINCOS_2PI_MAX_ERR` = 1.5e-16 absolute (against extended-precision
    references; exact zeros at u = 0, 1/4, 1/2, 3/4). Used by the Box-Muller noise
    (:func:`onboard.rng.normal_pair_from_words`).
    """
    t = 4.0 * u
    tr = t + _ROUND  # round half even; j in the low mantissa bits
    jf = tr - _ROUND
    j = f64_bits(tr) - _ROUND_BITS
    x = (t - jf) * _PIO2
    z = x * x
    # sin: x + x^3 (S1 + z R(z))
    v = z * x
    r = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    s = x + v * (_S1 + z * r)
    # cos: 1 - z/2 + z^2 C(z), with fdlibm's split 1 - qx for |x| >= 0.3 (here |x| <= pi/4)
    rc = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    ax = abs(x)
    qx = bits_f64((f64_bits(ax) - _QUARTER_EXP) & _HI_WORD)  # |x| / 4, low word cleared
    qx = 0.28125 if ax > 0.78125 else qx
    qx = 0.0 if ax < 0.3 else qx
    c = (1.0 - qx) - ((0.5 * z - qx) - z * rc)
    q = j & np.int64(3)
    sin = s if q == 0 else (c if q == 1 else (-s if q == 2 else -c))
    cos = c if q == 0 else (-s if q == 1 else (-c if q == 2 else s))
    return sin, cos
