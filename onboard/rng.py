"""A small, explicit, seedable random generator that numba kernels can carry around.

Every random draw in mfswarm's kernels comes from one of these, never from numba's global
per-thread state, so that a simulation's result depends only on its seed, not on which thread
ran it or how many threads exist. The generator is SplitMix64 (Steele, Lea & Flood 2014; the
generator of Java's SplittableRandom): a 64-bit state advanced by a Weyl increment and mixed by
a strong finaliser. State: a (1,) uint64 array, mutated in place.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_TWO53_INV = 1.0 / 9007199254740992.0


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
def rng_uniform(state: np.ndarray) -> float:
    """Uniform float64 in [0, 1) with 53 random bits."""
    return float(rng_u64(state) >> _S11) * _TWO53_INV


@njit(cache=True, inline="always")
def rng_integer(state: np.ndarray, n: int) -> int:
    """Uniform integer in 0..n-1 (n >= 1)."""
    return min(int(rng_uniform(state) * n), n - 1)


@njit(cache=True, inline="always")
def rng_normal(state: np.ndarray) -> float:
    """Standard normal deviate (Box-Muller, one value per call)."""
    u1 = 1.0 - rng_uniform(state)  # (0, 1]
    u2 = rng_uniform(state)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


def rng_from_seed(seed: int, stream_a: int = 0, stream_b: int = 0) -> np.ndarray:
    """Python-side constructor: any non-negative int seed (reduced modulo 2**64)."""
    return rng_new(np.uint64(seed % 2**64), np.uint64(stream_a % 2**64),
                   np.uint64(stream_b % 2**64))
