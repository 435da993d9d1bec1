"""PDOA geolocation of an RF emitter from received-signal-strength samples (MODEL 4.3).

With RSS P_j [dB] measured at positions p_j under log-distance path loss with exponent alpha, the
power-difference error of a candidate emitter position x over the sample pairs k < l is

    Q(x) = sum_{k<l} [ (P_k - P_l) - 5 alpha log10( |x - p_l|^2 / |x - p_k|^2 ) ]^2
         = sum_{k<l} (A_k - A_l)^2,   A_j = P_j + 5 alpha log10 |x - p_j|^2,

which is independent of the unknown transmit power. The estimator picks ``n_use`` distinct
samples at random and returns the best of ``n_candidates`` uniform points in the area (the
original's Nelder-Mead refinement never runs).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from onboard.fastmath import f32_bits, fast_log, fast_logf, fdivf
from onboard.rng import hash_pair_f32, integer_from_word, rng_advance, rng_word_at

#: Generator words one search draws: the key of its candidates (:func:`pdoa_candidate32`).
SEARCH_WORDS = 1


@njit(cache=True)
def pdoa_error(x: float, y: float, sx: np.ndarray, sy: np.ndarray, p: np.ndarray,
               alpha: float) -> float:
    """Q(x, y) over all pairs of the given samples, in float64 (the reference the float32
    search is checked against). sx, sy: (m,) metres; p: (m,) dB."""
    m = sx.shape[0]
    a = np.empty(m, dtype=np.float64)
    c = 5.0 * alpha / math.log(10.0)
    for j in range(m):
        dx = x - sx[j]
        dy = y - sy[j]
        a[j] = p[j] + c * fast_log(dx * dx + dy * dy)
    q = 0.0
    for k in range(m):
        for l in range(k + 1, m):
            d = a[k] - a[l]
            q += d * d
    return q


@njit(cache=True, inline="always")
def pdoa_candidate32(key: np.uint64, i: int, width: np.float32,
                     height: np.float32) -> tuple[np.float32, np.float32]:
    """Candidate i [m] of a search whose key is ``key`` (the generator's next word when the
    search starts), as float32: the two 24-bit uniforms of counter i
    (:func:`onboard.rng.hash_pair_f32`) times the area's width and height (one float32 rounding
    each). The search draws :data:`SEARCH_WORDS` = 1 word however many candidates it has."""
    u, v = hash_pair_f32(key, i)
    return u * width, v * height


@njit(cache=True)
def pdoa_candidate(s: np.uint64, i: int, width: float, height: float) -> tuple[float, float]:
    """Candidate i [m] of a search that starts with the generator in state ``s``:
    :func:`pdoa_candidate32` of its key as float64 (exactly the float32 point the search
    evaluates and returns)."""
    x, y = pdoa_candidate32(rng_word_at(s, np.uint64(0)), i, np.float32(width),
                            np.float32(height))
    return float(x), float(y)


@njit(cache=True)
def pdoa_choose(n: int, n_use: int, rng: np.ndarray, idx: np.ndarray) -> None:
    """Choose ``n_use`` of ``n`` samples uniformly without replacement (partial Fisher-Yates);
    the chosen sample indices are written to idx[:n_use]. idx: (n,) int64 scratch. Draws the
    generator's next n_use words (:func:`pdoa_choose_at`)."""
    pdoa_choose_at(n, n_use, rng[0], 0, idx)
    rng_advance(rng, n_use)


@njit(cache=True, inline="always")
def pdoa_choose_at(n: int, n_use: int, s: np.uint64, first: int, idx: np.ndarray) -> None:
    """:func:`pdoa_choose` with choice j drawn from word first + j of a generator in state s
    (the kernel lays out all of a prediction step's draws in one block of words)."""
    for j in range(n):
        idx[j] = j
    for j in range(n_use):
        r = j + integer_from_word(rng_word_at(s, np.uint64(first + j)), n - j)
        t = idx[j]
        idx[j] = idx[r]
        idx[r] = t


@njit(cache=True)
def pdoa_search(ux: np.ndarray, uy: np.ndarray, up: np.ndarray, n_candidates: int,
                width: float, height: float, alpha: float,
                rng: np.ndarray) -> tuple[float, float]:
    """Best of ``n_candidates`` uniform points in [0, width] x [0, height] for the samples
    (ux, uy, up): (m,) metres, metres, dB. Returns (x, y) [m], the first minimum of Q.

    Allocates its scratch; :func:`pdoa_search_into` is the same search with the caller's.
    """
    return pdoa_search_into(ux, uy, up, n_candidates, width, height, alpha, rng,
                            np.empty(search_scratch_len(n_candidates, ux.shape[0]),
                                     dtype=np.float32))


@njit(cache=True, inline="always")
def search_scratch_len(n_candidates: int, m: int) -> int:
    """Length of the float32 scratch :func:`pdoa_search_into` needs: the candidates rounded up
    to a whole number of 8-lane vectors (:func:`_search3` evaluates the padding lanes and
    ignores them), or m."""
    return max(_padded(n_candidates), m)


@njit(cache=True, inline="always")
def _padded(n: int) -> int:
    """n rounded up to a multiple of 8 (AVX2's float32 lanes): a loop of that many iterations has
    no scalar remainder, which for 60 candidates would cost as much as the vector part."""
    return (n + 7) & ~7


_F32_INF = np.float32(np.inf)
_KEY_MAX = np.int64(0x7FFFFFFFFFFFFFFF)


@njit(cache=True)
def pdoa_search_into(ux: np.ndarray, uy: np.ndarray, up: np.ndarray, n_candidates: int,
                     width: float, height: float, alpha: float, rng: np.ndarray,
                     scratch: np.ndarray) -> tuple[float, float]:
    """:func:`pdoa_search` with a caller-owned scratch array (the kernel's hot path: no
    allocation). scratch: (>= :func:`search_scratch_len`,) float32, overwritten.

    Candidate i is :func:`pdoa_candidate32` i of the key (the generator's next word); the
    generator moves on by :data:`SEARCH_WORDS` = 1 word. **Q is evaluated in float32** (8 AVX2
    lanes, the logarithm :func:`onboard.fastmath.fast_logf`): the search only ranks 60 random
    points, and the float32 ranking picks the float64 one's candidate except at near-ties of Q
    (tests/test_coverage_pdoa.py; the fidelity check bench/kernel_fidelity.py finds the model
    unchanged). Q is formed through differences to sample 0,
    A_j - A_0 = (P_j - P_0) + 5 alpha log10(d_j^2 / d_0^2), which needs m - 1 logarithms per
    candidate instead of m. A candidate that coincides exactly with a sample (Q undefined) is
    skipped; if every one does, the first candidate is returned.
    """
    m = ux.shape[0]
    c = np.float32(5.0 * alpha / math.log(10.0))  # log10(v) = log(v) / log(10)
    w32 = np.float32(width)
    h32 = np.float32(height)
    if m == 3:
        return _search3(ux, uy, up, n_candidates, w32, h32, c, rng, scratch)
    diff = scratch[:m]
    best_q = _F32_INF
    s = rng_word_at(rng[0], np.uint64(0))
    rng_advance(rng, SEARCH_WORDS)
    bx, by = pdoa_candidate32(s, 0, w32, h32)
    x0 = np.float32(ux[0])
    y0 = np.float32(uy[0])
    for cand in range(n_candidates):
        x, y = pdoa_candidate32(s, cand, w32, h32)
        dx = x - x0
        dy = y - y0
        d0 = dx * dx + dy * dy
        if d0 == 0.0:
            continue
        # Q = sum_{k<l} (diff_k - diff_l)^2 grows as samples are added; a candidate whose
        # partial sum already reaches the best Q cannot win, so its remaining logs are skipped.
        # This is exact: the returned point is the one the full evaluation returns.
        ok = True
        q = np.float32(0.0)
        diff[0] = 0.0
        for j in range(1, m):
            dx = x - np.float32(ux[j])
            dy = y - np.float32(uy[j])
            d2 = dx * dx + dy * dy
            if d2 == 0.0:
                ok = False
                break
            dj = np.float32(up[j] - up[0]) + c * fast_logf(fdivf(d2, d0))
            diff[j] = dj
            for k in range(j):
                d = diff[k] - dj
                q += d * d
            if q >= best_q:
                ok = False
                break
        if not ok:
            continue
        best_q = q
        bx = x
        by = y
    return float(bx), float(by)


@njit(cache=True)
def _search3(ux: np.ndarray, uy: np.ndarray, up: np.ndarray, n_candidates: int,
             width: np.float32, height: np.float32, c: np.float32, rng: np.ndarray,
             qs: np.ndarray) -> tuple[float, float]:
    """:func:`pdoa_search_into` for the model's three samples (the hot path), in two passes:
    Q of every candidate in a float32 loop without data-dependent branches, which LLVM
    vectorises 8 lanes wide (the candidates come from the counter-based generator, the logs
    from :func:`onboard.fastmath.fast_logf`), then the first minimum. Q = a1^2 + (a2^2 +
    (a1 - a2)^2) with a_j = (P_j - P_0) + c log(d_j^2 / d_0^2). qs: (>= n_candidates,)
    float32, padded (:func:`search_scratch_len`)."""
    x0, y0 = np.float32(ux[0]), np.float32(uy[0])
    x1, y1 = np.float32(ux[1]), np.float32(uy[1])
    x2, y2 = np.float32(ux[2]), np.float32(uy[2])
    p1 = np.float32(up[1] - up[0])
    p2 = np.float32(up[2] - up[0])
    s = rng_word_at(rng[0], np.uint64(0))  # the candidates' key
    n_pad = _padded(n_candidates)
    # lanes n_candidates.. of the last vector are evaluated (counters past the search's: they
    # draw nothing) and never read
    for i in range(n_pad):
        x, y = pdoa_candidate32(s, i, width, height)
        d0 = (x - x0) * (x - x0) + (y - y0) * (y - y0)
        d1 = (x - x1) * (x - x1) + (y - y1) * (y - y1)
        d2 = (x - x2) * (x - x2) + (y - y2) * (y - y2)
        # two true divisions: a sample that coincides with sample 0 gives a ratio of exactly 1
        # (d * (1 / d) need not be 1 in float32), so Q's exact ties stay exact
        a1 = p1 + c * fast_logf(fdivf(d1, d0))
        a2 = p2 + c * fast_logf(fdivf(d2, d0))
        q = a1 * a1 + (a2 * a2 + (a1 - a2) * (a1 - a2))
        skip = (d0 == 0.0) | (d1 == 0.0) | (d2 == 0.0)
        qs[i] = _F32_INF if skip else q
    rng_advance(rng, SEARCH_WORDS)
    # the first minimum, as the minimum of the keys bits(Q) 2^32 + i: the bit patterns of
    # non-negative float32 (+inf included) order as their values, so the smallest key is the
    # smallest Q and, among equal Q, the smallest i; integer minima vectorise, a float argmin
    # with its first-index rule does not
    best = _KEY_MAX
    for i in range(n_candidates):
        best = min(best, (np.int64(f32_bits(qs[i])) << 32) | i)
    x, y = pdoa_candidate32(s, best & 0xFFFFFFFF, width, height)
    return float(x), float(y)


@njit(cache=True)
def pdoa_predict(sx: np.ndarray, sy: np.ndarray, p: np.ndarray, n_use: int, n_candidates: int,
                 width: float, height: float, alpha: float,
                 rng: np.ndarray) -> tuple[float, float]:
    """One emitter prediction from n samples.

    Args:
        sx, sy: (n,) sample positions [m], area frame; p: (n,) RSS [dB]; n >= n_use >= 2.
        n_use: samples to use (3 in the model), chosen uniformly without replacement.
        n_candidates: uniform candidate points in [0, width] x [0, height] (60 in the model).
        alpha: path-loss exponent. rng: (1,) uint64 generator state.
    Returns:
        (x, y) [m], the candidate with the smallest Q (the first on ties).
    """
    idx = np.empty(sx.shape[0], dtype=np.int64)
    pdoa_choose(sx.shape[0], n_use, rng, idx)
    ux = np.empty(n_use, dtype=np.float64)
    uy = np.empty(n_use, dtype=np.float64)
    up = np.empty(n_use, dtype=np.float64)
    for j in range(n_use):
        ux[j] = sx[idx[j]]
        uy[j] = sy[idx[j]]
        up[j] = p[idx[j]]
    return pdoa_search(ux, uy, up, n_candidates, width, height, alpha, rng)
