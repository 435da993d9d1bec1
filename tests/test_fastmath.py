"""onboard.fastmath's log and exp against the C library over the whole float64 range, their
edge cases, the float32 log, sin/cos of a turn, the Box-Muller normals and the counter-based view
of the generator (onboard.rng)."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from onboard.fastmath import (
    FAST_LOGF_MAX_ULP,
    SINCOS_2PI_MAX_ERR,
    fast_exp,
    fast_exp_bounded,
    fast_log,
    fast_logf,
    sincos_2pi,
)
from onboard.rng import (
    hash_pair_f32,
    normal_pair_from_words,
    rng_advance,
    rng_from_seed,
    rng_u64,
    rng_uniform,
    rng_word_at,
    unit_from_word,
)

TINY = 2.2250738585072014e-308  # smallest normal


@njit(cache=True)
def _vlog(x, out):  # vectorised by LLVM (the kernel's form)
    for i in range(x.shape[0]):
        out[i] = fast_log(x[i])


@njit(cache=True)
def _vexp(x, out):
    for i in range(x.shape[0]):
        out[i] = fast_exp(x[i])


@njit(cache=True)
def _vexpb(x, out):
    for i in range(x.shape[0]):
        out[i] = fast_exp_bounded(x[i])


@njit(cache=True)
def _libm_log(x, out):
    for i in range(x.shape[0]):
        out[i] = math.log(x[i])


@njit(cache=True)
def _libm_exp(x, out):
    for i in range(x.shape[0]):
        out[i] = math.exp(x[i])


@njit(cache=True)
def _slog(x):  # one scalar call (the onboard node's form)
    return fast_log(x)


@njit(cache=True)
def _sexp(x):
    return fast_exp(x)


def _apply(f, x):
    out = np.empty_like(x)
    f(x, out)
    return out


def _ulps(got, ref):
    """|got - ref| in units of ref's last place (both finite)."""
    return np.abs(got - ref) / np.spacing(np.abs(ref))


def _log_args(n, seed=0):
    """Every binade of float64 (subnormals included) with random mantissas, plus values around
    1 where log is near 0 and the relative error is hardest to keep."""
    rs = np.random.default_rng(seed)
    e = rs.uniform(-1074.0, 1024.0, n)
    x = np.ldexp(rs.uniform(1.0, 2.0, n), np.floor(e).astype(np.int64))
    x = x[np.isfinite(x) & (x > 0)]
    near1 = 1.0 + rs.uniform(-0.3, 0.42, n // 4) * 10.0 ** rs.uniform(-16, 0, n // 4)
    return np.concatenate([x, near1])


def test_log_within_one_ulp_everywhere():
    x = _log_args(2_000_000)
    got = _apply(_vlog, x)
    ref = _apply(_libm_log, x)
    nz = ref != 0.0
    assert np.all(got[~nz] == 0.0)
    assert _ulps(got[nz], ref[nz]).max() <= 1.0
    assert (got != ref).mean() < 0.01  # almost always the correctly rounded value


def test_log_model_range_dense():
    """The kernel's arguments: squared distances and their ratios on a 1 km map (1e-30..1e40)
    and Box-Muller's u in (0, 1]."""
    x = np.geomspace(1e-30, 1e40, 1_000_001)
    got = _apply(_vlog, x)
    ref = _apply(_libm_log, x)
    nz = ref != 0.0
    assert _ulps(got[nz], ref[nz]).max() <= 1.0
    u = (np.arange(1, 200_001) * 2.0**-53)[::-1] + np.linspace(0, 1 - 2**-36, 200_000)
    assert _ulps(_apply(_vlog, u)[u != 1], _apply(_libm_log, u)[u != 1]).max() <= 1.0


def test_log_edge_cases():
    cases = ((0.0, -np.inf), (-0.0, -np.inf), (1.0, 0.0), (np.inf, np.inf))
    for x, want in cases:
        assert _slog(x) == want
    for x in (-1.0, -5e-324, -np.inf, np.nan):
        assert math.isnan(_slog(x))
    for x in (5e-324, 1e-320, TINY / 2, TINY, np.nextafter(TINY, 1), 2.0, 0.5,
              1.7976931348623157e308, np.nextafter(1.0, 0), np.nextafter(1.0, 2)):
        assert abs(_slog(x) - math.log(x)) <= np.spacing(abs(math.log(x)))


def test_exp_within_one_ulp_in_the_normal_range():
    rs = np.random.default_rng(1)
    x = np.concatenate([rs.uniform(-708.39, 709.78, 2_000_000),
                        rs.uniform(-8.0, 8.0, 1_000_000),  # the controller's exponents
                        rs.uniform(-1e-3, 1e-3, 100_000) * 10.0 ** rs.uniform(-300, 0, 100_000)])
    got = _apply(_vexp, x)
    ref = _apply(_libm_exp, x)
    assert _ulps(got, ref).max() <= 1.0
    assert (got != ref).mean() < 0.2


def test_exp_dense_controller_range():
    x = np.linspace(-8.0, 8.0, 2_000_001)
    assert _ulps(_apply(_vexp, x), _apply(_libm_exp, x)).max() <= 1.0


def test_exp_bounded_has_the_bits_of_exp_on_its_range():
    """fast_exp_bounded (the controller's, on exponents clamped to [-clip, clip], clip <= 700)
    returns fast_exp's bits for |x| <= 708: a dense grid, the controller's [-8, 8] densely,
    the ends, and values next to the rounding points of k = round(x / ln 2)."""
    rs = np.random.default_rng(21)
    k = np.arange(-1021, 1022)
    x = np.concatenate([rs.uniform(-708, 708, 2_000_000), np.linspace(-8, 8, 2_000_001),
                        [-708.0, 708.0, 0.0, -0.0, 1e-300, -1e-300],
                        np.nextafter((k + 0.5) * math.log(2), 0),
                        np.nextafter((k + 0.5) * math.log(2), np.inf)])
    x = x[np.abs(x) <= 708]
    a, b = _apply(_vexp, x), _apply(_vexpb, x)
    assert a.tobytes() == b.tobytes()


def test_exp_subnormal_results_and_edges():
    x = np.linspace(-745.13, -708.4, 200_001)
    got = _apply(_vexp, x)
    ref = _apply(_libm_exp, x)
    assert np.abs(got - ref).max() <= 2 * 5e-324
    assert _sexp(0.0) == 1.0 and _sexp(-0.0) == 1.0
    assert _sexp(710.0) == np.inf and _sexp(np.inf) == np.inf
    assert _sexp(-746.0) == 0.0 and _sexp(-np.inf) == 0.0
    assert math.isnan(_sexp(np.nan))
    assert _sexp(709.78) == math.exp(709.78)
    assert _sexp(1e-300) == 1.0


@settings(max_examples=3000, deadline=None)
@given(st.floats(min_value=0.0, allow_infinity=False, allow_nan=False, exclude_min=True))
def test_log_property(x):
    got, ref = _slog(x), math.log(x)
    assert abs(got - ref) <= np.spacing(abs(ref)) if ref != 0 else got == 0.0


@settings(max_examples=3000, deadline=None)
@given(st.floats(min_value=-708.39, max_value=709.78))
def test_exp_property(x):
    ref = math.exp(x)
    assert abs(_sexp(x) - ref) <= np.spacing(ref)


def test_vector_and_scalar_calls_are_bit_identical():
    """The kernel calls these in vectorised loops, the onboard node one at a time: the same
    operations either way, so the same bits."""
    x = _log_args(20_000, seed=3)
    v = _apply(_vlog, x)
    assert all(v[i] == _slog(x[i]) for i in range(0, len(x), 7))
    y = np.random.default_rng(4).uniform(-745, 709, 20_000)
    v = _apply(_vexp, y)
    assert all(v[i] == _sexp(y[i]) for i in range(0, len(y), 7))


@njit(cache=True)
def _words(state, n):
    out = np.empty(n, dtype=np.uint64)
    for i in range(n):
        out[i] = rng_u64(state)
    return out


@njit(cache=True)
def _words_at(state, n):
    out = np.empty(n, dtype=np.uint64)
    s = state[0]
    for i in range(n):
        out[i] = rng_word_at(s, np.uint64(i))
    rng_advance(state, n)
    return out


@njit(cache=True)
def _unit(z):
    return unit_from_word(z)


def test_counter_view_of_the_generator_is_the_same_stream():
    a, b = rng_from_seed(99, 3, 4), rng_from_seed(99, 3, 4)
    np.testing.assert_array_equal(_words(a, 1000), _words_at(b, 1000))
    assert a[0] == b[0]
    assert rng_uniform(a) == rng_uniform(b)


def test_unit_from_word_is_the_exact_53_bit_fraction():
    rs = np.random.default_rng(5)
    words = [0, 1, 2**11, 2**64 - 1, 2**63, (2**53 - 1) << 11, *rs.integers(0, 2**63, 2000)]
    for w in words:
        z = np.uint64(w)
        assert _unit(z) == float(int(w) >> 11) * 2.0**-53
    assert _unit(np.uint64(2**64 - 1)) < 1.0


# ---------------------------------------------------------------- float32 log, sin/cos, normals
@njit(cache=True)
def _vlogf(x, out):
    for i in range(x.shape[0]):
        out[i] = fast_logf(x[i])


@njit(cache=True)
def _slogf(x):
    return fast_logf(x)


def test_logf_within_its_bound_on_every_binade():
    """Every 61st positive finite float32 (35 million, all binades and subnormals); the bound
    itself was measured over all 2^31 - 2^23 of them."""
    bits = np.arange(1, 0x7F800000, 61, dtype=np.uint32)
    x = bits.view(np.float32)
    got = np.empty_like(x)
    _vlogf(x, got)
    ref = np.log(x.astype(np.float64))
    nz = ref != 0.0
    assert np.all(got[~nz] == 0.0)
    ulp = np.spacing(np.abs(ref[nz]).astype(np.float32)).astype(np.float64)
    err = np.abs(got[nz].astype(np.float64) - ref[nz]) / ulp
    assert err.max() <= FAST_LOGF_MAX_ULP
    assert err.max() > 0.5  # not correctly rounded: the bound is tight, not vacuous


def test_logf_edge_cases_and_scalar_equals_vector():
    f = np.float32
    assert _slogf(f(0.0)) == -np.inf and _slogf(f(-0.0)) == -np.inf
    assert _slogf(f(np.inf)) == np.inf and _slogf(f(1.0)) == 0.0
    for x in (f(-1.0), f(-np.inf), f(np.nan)):
        assert math.isnan(_slogf(x))
    x = np.random.default_rng(7).uniform(1e-9, 1e9, 20_000).astype(np.float32)
    v = np.empty_like(x)
    _vlogf(x, v)
    assert all(v[i] == _slogf(x[i]) for i in range(0, len(x), 7))


@njit(cache=True)
def _vsincos(u, s, c):
    for i in range(u.shape[0]):
        s[i], c[i] = sincos_2pi(u[i])


def test_sincos_2pi_against_extended_precision():
    rs = np.random.default_rng(8)
    u = np.concatenate([rs.random(2_000_000), np.linspace(0, 1, 1_000_001)[:-1],
                        np.arange(4096) * 2.0**-12, 1 - 2.0**-53 * np.arange(1, 1000),
                        np.arange(1, 1000) * 2.0**-53])
    s = np.empty_like(u)
    c = np.empty_like(u)
    _vsincos(u, s, c)
    ld = np.longdouble
    ang = u.astype(ld) * (ld(8) * np.arctan(ld(1)))
    assert float(np.abs(s.astype(ld) - np.sin(ang)).max()) <= SINCOS_2PI_MAX_ERR
    assert float(np.abs(c.astype(ld) - np.cos(ang)).max()) <= SINCOS_2PI_MAX_ERR
    q = np.array([0.0, 0.25, 0.5, 0.75])
    s, c = np.empty(4), np.empty(4)
    _vsincos(q, s, c)
    assert s.tolist() == [0.0, 1.0, 0.0, -1.0] and c.tolist() == [1.0, 0.0, -1.0, 0.0]


@njit(cache=True)
def _normals(seed_state, n):
    out = np.empty(2 * n)
    s = seed_state[0]
    for k in range(n):
        z0, z1 = normal_pair_from_words(rng_word_at(s, np.uint64(2 * k)),
                                        rng_word_at(s, np.uint64(2 * k + 1)))
        out[2 * k] = z0
        out[2 * k + 1] = z1
    return out


def test_box_muller_pairs_are_independent_standard_normals():
    from scipy import stats

    z = _normals(rng_from_seed(11), 500_000)
    n = z.size
    assert abs(z.mean()) < 5 / math.sqrt(n)
    assert abs(z.var() - 1.0) < 5 * math.sqrt(2 / n)
    assert stats.kstest(z, "norm").pvalue > 1e-3
    pair = z.reshape(-1, 2)
    assert abs(np.corrcoef(pair[:, 0], pair[:, 1])[0, 1]) < 5 / math.sqrt(n / 2)
    assert abs(np.corrcoef(pair[:, 0] ** 2, pair[:, 1] ** 2)[0, 1]) < 5 / math.sqrt(n / 2)
    # the tails: P(|z| > 3) = 0.0027
    assert abs((np.abs(z) > 3).mean() - 0.0026998) < 5 * math.sqrt(0.0027 / n)


@njit(cache=True)
def _pair32(key, i):
    return hash_pair_f32(key, i)


def _triple32(x):
    """Wellons' triple32 in Python integers (the reference)."""
    m = 0xFFFFFFFF
    x ^= x >> 17
    x = (x * 0xED5AD4BB) & m
    x ^= x >> 11
    x = (x * 0xAC4C1B51) & m
    x ^= x >> 15
    x = (x * 0x31848BAB) & m
    return x ^ (x >> 14)


def test_hash_pair_f32_is_triple32_of_both_key_halves_plus_the_counter():
    rs = np.random.default_rng(12)
    keys = [0, 2**64 - 1, 2**32 - 1, 2**32, *rs.integers(0, 2**63, 300)]
    for k in keys:
        for i in (0, 1, 59, 63, 2**31 + 5):
            u, v = _pair32(np.uint64(k), i)
            lo, hi = int(k) & 0xFFFFFFFF, int(k) >> 32
            assert u == (_triple32((lo + i) & 0xFFFFFFFF) >> 8) * 2.0**-24
            assert v == (_triple32((hi + i) & 0xFFFFFFFF) >> 8) * 2.0**-24
            assert 0.0 <= u < 1.0 and 0.0 <= v < 1.0


@njit(cache=True)
def _hash_points(keys, n, out):
    for a in range(keys.shape[0]):
        for i in range(n):
            out[a, i, 0], out[a, i, 1] = hash_pair_f32(keys[a], i)


def test_hash_pair_f32_points_are_uniform_and_independent():
    """The PDOA search's candidates: 20,000 searches' keys from the generator x 64 counters.
    Each axis uniform (KS), the axes and consecutive counters uncorrelated, and the cells of a
    16 x 16 grid filled as a uniform point set does (chi-square)."""
    from scipy import stats

    st = rng_from_seed(13)
    keys = np.array([rng_u64(st) for _ in range(20_000)], dtype=np.uint64)
    pts = np.empty((keys.size, 64, 2), dtype=np.float32)
    _hash_points(keys, 64, pts)
    x, y = pts[..., 0].ravel().astype(np.float64), pts[..., 1].ravel().astype(np.float64)
    n = x.size
    assert stats.kstest(x, "uniform").pvalue > 1e-3 and stats.kstest(y, "uniform").pvalue > 1e-3
    assert abs(np.corrcoef(x, y)[0, 1]) < 5 / math.sqrt(n)
    a = pts[:, :-1, 0].ravel().astype(np.float64)
    b = pts[:, 1:, 0].ravel().astype(np.float64)
    assert abs(np.corrcoef(a, b)[0, 1]) < 5 / math.sqrt(a.size)
    cells = np.bincount((np.floor(x * 16) * 16 + np.floor(y * 16)).astype(np.int64),
                        minlength=256)
    assert stats.chisquare(cells).pvalue > 1e-3
