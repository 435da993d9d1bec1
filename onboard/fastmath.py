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
