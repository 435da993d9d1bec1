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

from onboard.fastmath import fast_log, fdiv
from onboard.rng import rng_advance, rng_integer, rng_word_at, unit_pair_from_word


@njit(cache=True)
def pdoa_error(x: float, y: float, sx: np.ndarray, sy: np.ndarray, p: np.ndarray,
               alpha: float) -> float:
    """Q(x, y) over all pairs of the given samples. sx, sy: (m,) metres; p: (m,) dB. (The same
    log as the search, :func:`onboard.fastmath.fast_log`.)"""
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
def pdoa_candidate(s: np.uint64, i: int, width: float, height: float) -> tuple[float, float]:
    """Candidate i [m] of a search that starts with the generator in state ``s``: the two 32-bit
    halves of word i as uniform x in [0, width) and y in [0, height) (one word per candidate;
    the search then advances the generator by n_candidates words)."""
    u, v = unit_pair_from_word(rng_word_at(s, np.uint64(i)))
    return u * width, v * height


@njit(cache=True)
def pdoa_choose(n: int, n_use: int, rng: np.ndarray, idx: np.ndarray) -> None:
    """Choose ``n_use`` of ``n`` samples uniformly without replacement (partial Fisher-Yates);
    the chosen sample indices are written to idx[:n_use]. idx: (n,) int64 scratch."""
    for j in range(n):
        idx[j] = j
    for j in range(n_use):
        r = j + rng_integer(rng, n - j)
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
                            np.empty(max(n_candidates, ux.shape[0]), dtype=np.float64))


@njit(cache=True)
def pdoa_search_into(ux: np.ndarray, uy: np.ndarray, up: np.ndarray, n_candidates: int,
                     width: float, height: float, alpha: float, rng: np.ndarray,
                     scratch: np.ndarray) -> tuple[float, float]:
    """:func:`pdoa_search` with a caller-owned scratch array (the kernel's hot path: no
    allocation). scratch: (>= max(n_candidates, m),) float64, overwritten.

    Candidate i is :func:`pdoa_candidate` of the generator's next word i; the generator moves
    on by n_candidates words. Q is evaluated through differences to sample 0,
    A_j - A_0 = (P_j - P_0) + 5 alpha log10(d_j^2 / d_0^2), which needs m - 1 logarithms per
    candidate instead of m (and one division: d_j^2 times 1 / d_0^2). A
    candidate that coincides exactly with a sample (Q undefined) is skipped; if every one does,
    the first candidate is returned.
    """
    m = ux.shape[0]
    c = 5.0 * alpha / math.log(10.0)  # log10(v) = log(v) / log(10)
    if m == 3:
        return _search3(ux, uy, up, n_candidates, width, height, c, rng, scratch)
    diff = scratch[:m]
    best_q = np.inf
    bx = 0.0
    by = 0.0
    s = rng[0]
    rng_advance(rng, n_candidates)
    for cand in range(n_candidates):
        x, y = pdoa_candidate(s, cand, width, height)
        dx = x - ux[0]
        dy = y - uy[0]
        d0 = dx * dx + dy * dy
        if cand == 0:
            bx = x
            by = y
        if d0 == 0.0:
            continue
        inv0 = fdiv(1.0, d0)
        # Q = sum_{k<l} (diff_k - diff_l)^2 grows as samples are added; a candidate whose
        # partial sum already reaches the best Q cannot win, so its remaining logs are skipped.
        # This is exact: the returned point is the one the full evaluation returns.
        ok = True
        q = 0.0
        diff[0] = 0.0
        for j in range(1, m):
            dx = x - ux[j]
            dy = y - uy[j]
            d2 = dx * dx + dy * dy
            if d2 == 0.0:
                ok = False
                break
            dj = (up[j] - up[0]) + c * fast_log(d2 * inv0)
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
    return bx, by


@njit(cache=True)
def _search3(ux: np.ndarray, uy: np.ndarray, up: np.ndarray, n_candidates: int, width: float,
             height: float, c: float, rng: np.ndarray, qs: np.ndarray) -> tuple[float, float]:
    """:func:`pdoa_search_into` for the model's three samples (the hot path), in two passes:
    Q of every candidate in a loop without data-dependent branches, which LLVM vectorises (the
    candidates come from the counter-based generator, the logs from
    :func:`onboard.fastmath.fast_log`), then the first minimum. Same candidates, same Q
    arithmetic as the general path: Q = a1^2 + (a2^2 + (a1 - a2)^2). qs: (>= n_candidates,)."""
    x0, y0, x1, y1, x2, y2 = ux[0], uy[0], ux[1], uy[1], ux[2], uy[2]
    p1 = up[1] - up[0]
    p2 = up[2] - up[0]
    s = rng[0]
    for i in range(n_candidates):
        x, y = pdoa_candidate(s, i, width, height)
        d0 = (x - x0) * (x - x0) + (y - y0) * (y - y0)
        d1 = (x - x1) * (x - x1) + (y - y1) * (y - y1)
        d2 = (x - x2) * (x - x2) + (y - y2) * (y - y2)
        inv0 = fdiv(1.0, d0)  # one division for both ratios
        a1 = p1 + c * fast_log(d1 * inv0)
        a2 = p2 + c * fast_log(d2 * inv0)
        q = a1 * a1 + (a2 * a2 + (a1 - a2) * (a1 - a2))
        skip = (d0 == 0.0) | (d1 == 0.0) | (d2 == 0.0)
        qs[i] = np.inf if skip else q
    rng_advance(rng, n_candidates)
    best = 0
    best_q = qs[0]
    for i in range(1, n_candidates):
        if qs[i] < best_q:
            best_q = qs[i]
            best = i
    return pdoa_candidate(s, best, width, height)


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
