"""A small, explicit, seedable random generator that numba kernels can carry around.

Every random draw in mfswarm's kernels comes from one of these, never from numba's global
per-thread state, so that a simulation's result depends only on its seed, not on which thread
ran it or how many threads exist. The generator is SplitMix64 (Steele, Lea & Flood 2014; the
generator of Java's SplittableRandom): a 64-bit state advanced by a Weyl increment and mixed by
a strong finaliser. State: a (1,) uint64 array, mutated in place.

SplitMix64 is counter-based: the i-th next word (i = 0, 1, ...) of a state s is
mix64(s + (i + 1) * golden), independent of the words before it. :func:`rng_word_at` and
:func:`rng_advance` expose that, so that a vectorised loop can draw a block of words at once
(every lane computes its own word) and leave the generator exactly where the same number of
:func:`rng_u64` calls would.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from onboard.fastmath import bits_f64, fast_log, sincos_2pi

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_TWO53_INV = 1.0 / 9007199254740992.0
_M32 = np.uint64(0xFFFFFFFF)
_S32 = np.uint64(32)
_HI_BITS = np.uint64(0x4530000000000000)  # 2^84: hi word in the low mantissa bits
_LO_BITS = np.uint64(0x4330000000000000)  # 2^52
_TWO84_PLUS_TWO52 = 19342813118337666422669312.0  # 2^84 + 2^52


@njit(cache=True, inline="always")
def mix64(z: np.uint64) -> np.uint64:
    """SplitMix64's finaliser: a bijective avalanche of a 64-bit word."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True)
def rng_new(seed: np.uint64, stream_a: np.uint64, stream_b: np.uint64) -> np.ndarray:
    """A generator for stream (stream_a, stream_b) of ``seed``: independent streams per
    (seed, genome, evaluation) without any shared state. Returns a (1,) uint64 state."""
    s = np.empty(1, dtype=np.uint64)
    z = mix64(seed + _GOLDEN)
    z = mix64(z ^ (stream_a * _M1 + _GOLDEN))
    z = mix64(z ^ (stream_b * _M2 + _GOLDEN))
    s[0] = z
    return s


@njit(cache=True, inline="always")
def rng_u64(state: np.ndarray) -> np.uint64:
    """Next 64-bit word."""
    z = state[0] + _GOLDEN
    state[0] = z
    return mix64(z)


@njit(cache=True, inline="always")
def rng_word_at(s: np.uint64, i: np.uint64) -> np.uint64:
    """Word i (0-based) that a generator in state ``s`` will produce: what the (i + 1)-th call of
    :func:`rng_u64` from there returns. Pure, so a vectorised loop can compute many at once."""
    return mix64(s + (i + np.uint64(1)) * _GOLDEN)


@njit(cache=True, inline="always")
def rng_advance(state: np.ndarray, k: int) -> None:
    """Move the generator past k words, as k calls of :func:`rng_u64` would."""
    state[0] = state[0] + np.uint64(k) * _GOLDEN


@njit(cache=True, inline="always")
def unit_from_word(z: np.uint64) -> float:
    """Uniform float64 in [0, 1) from the top 53 bits of a word: (z >> 11) 2^-53, exactly.

    Formed from two exact 2^52 / 2^84-offset bit patterns instead of an integer -> float
    conversion, which AVX2 lacks for 64-bit lanes (so loops of it vectorise)."""
    v = z >> _S11
    h = bits_f64(np.int64(_HI_BITS | (v >> _S32)))  # 2^84 + hi 2^32
    lo = bits_f64(np.int64(_LO_BITS | (v & _M32)))  # 2^52 + lo
    return ((h - _TWO84_PLUS_TWO52) + lo) * _TWO53_INV


#: Multipliers of Wellons' "triple32" integer hash (hash-prospector; public domain): three
#: xorshift-multiply rounds, a bijection of the 32-bit words with a near-ideal avalanche.
_TRIPLE32 = ((17, 0xED5AD4BB), (11, 0xAC4C1B51), (15, 0x31848BAB), (14, None))


def _triple32_ir(builder, x):
    """LLVM IR of triple32(x) on an i32 value (wraps modulo 2^32)."""
    i32 = ir.IntType(32)
    for shift, mul in _TRIPLE32:
        x = builder.xor(x, builder.lshr(x, ir.Constant(i32, shift)))
        if mul is not None:
            x = builder.mul(x, ir.Constant(i32, mul))
    return x


@intrinsic
def hash_pair_f32(typingctx, key, i):
    """Two uniform float32 in [0, 1) with 24 random bits each for counter ``i`` of a 64-bit
    ``key``: the top 24 bits of triple32(lo32(key) + i) and of triple32(hi32(key) + i), times
    2^-24, exactly. A counter-based generator on 32-bit lanes (8 per AVX2 vector, native 32-bit
    multiplies; SplitMix64's 64-bit multiplies have to be emulated there), for the PDOA search's
    candidates: one generator word (the key) per search, counters 0, 1, ... for its points.
    triple32 is a bijection, so a search's counters give distinct 32-bit outputs per axis."""
    if not (isinstance(key, types.Integer) and key.bitwidth == 64
            and isinstance(i, types.Integer)):
        return None
    sig = types.UniTuple(types.float32, 2)(key, i)

    def codegen(context, builder, signature, args):
        i64, i32, f32 = ir.IntType(64), ir.IntType(32), ir.FloatType()
        k, c = args
        c32 = builder.trunc(c, i32) if c.type.width > 32 else builder.zext(c, i32) \
            if c.type.width < 32 else c
        lo = builder.trunc(k, i32)
        hi = builder.trunc(builder.lshr(k, ir.Constant(i64, 32)), i32)
        scale = ir.Constant(f32, 2.0**-24)
        out = []
        for half in (lo, hi):
            h = _triple32_ir(builder, builder.add(half, c32))
            top = builder.lshr(h, ir.Constant(i32, 8))  # < 2^24: the signed conversion is exact
            out.append(builder.fmul(builder.sitofp(top, f32), scale))
        return context.make_tuple(builder, signature.return_type, out)

    return sig, codegen


@njit(cache=True, inline="always")
def rng_uniform(state: np.ndarray) -> float:
    """Uniform float64 in [0, 1) with 53 random bits."""
    return unit_from_word(rng_u64(state))


@njit(cache=True, inline="always")
def integer_from_word(z: np.uint64, n: int) -> int:
    """Uniform integer in 0..n-1 (n >= 1) from a word: floor(53-bit uniform * n)."""
    return min(int(unit_from_word(z) * n), n - 1)


@njit(cache=True, inline="always")
def rng_integer(state: np.ndarray, n: int) -> int:
    """Uniform integer in 0..n-1 (n >= 1)."""
    return integer_from_word(rng_u64(state), n)


@njit(cache=True, inline="always")
def normal_pair_from_words(w1: np.uint64, w2: np.uint64) -> tuple[float, float]:
    """Two independent standard normal deviates from two words (Box-Muller with both of its
    outputs): R = sqrt(-2 ln u1), u1 = 1 - (53-bit uniform of w1) in (0, 1], and the angle
    2 pi u2 of w2; returns (R cos, R sin). Vectorisable: the log is
    :func:`onboard.fastmath.fast_log`, sine and cosine :func:`onboard.fastmath.sincos_2pi`."""
    u1 = 1.0 - unit_from_word(w1)
    r = math.sqrt(-2.0 * fast_log(u1))
    s, c = sincos_2pi(unit_from_word(w2))
    return r * c, r * s


def rng_from_seed(seed: int, stream_a: int = 0, stream_b: int = 0) -> np.ndarray:
    """Python-side constructor: any non-negative int seed (reduced modulo 2**64)."""
    return rng_new(np.uint64(seed % 2**64), np.uint64(stream_a % 2**64),
                   np.uint64(stream_b % 2**64))
