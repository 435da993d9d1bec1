"""Coverage map, least-visited rule (MODEL 4.1, 5.2) and the PDOA estimator (MODEL 4.3)."""

import math

import numpy as np
import pytest

from onboard.coverage import coverage_cell, least_visited_direction
from onboard.pdoa import pdoa_choose, pdoa_error, pdoa_predict, pdoa_search
from onboard.rng import rng_from_seed
from sim.kernel import rss_db


def test_coverage_cell_clamps_walls():
    assert coverage_cell(0.0, 0.0, 100.0, 10, 10) == (0, 0)
    assert coverage_cell(999.99, 100.0, 100.0, 10, 10) == (9, 1)
    assert coverage_cell(1000.0, 1000.0, 100.0, 10, 10) == (9, 9)


def _lv(x, y, counts, seed=0):
    return least_visited_direction(x, y, counts, 100.0, rng_from_seed(seed))


def test_least_visited_picks_the_unique_minimum():
    counts = np.full((10, 10), 5, dtype=np.int64)
    counts[6, 4] = 1  # east-north-east of cell (5, 4)... the (dx=1, dy=0) neighbour
    ux, uy, ok = _lv(550.0, 450.0, counts)
    assert ok
    np.testing.assert_allclose((ux, uy), (1.0, 0.0), atol=1e-15)
    counts[4, 5] = 0  # north-west neighbour, centre (450, 550)
    ux, uy, ok = _lv(550.0, 450.0, counts)
    np.testing.assert_allclose((ux, uy), (-math.sqrt(0.5), math.sqrt(0.5)), atol=1e-15)


def test_far_wall_edge_quirk_includes_own_cell():
    counts = np.full((10, 10), 3, dtype=np.int64)
    counts[9, 5] = 0  # the agent's own (clamped) cell at x = 1000
    ux, uy, ok = _lv(1000.0, 550.0, counts)
    # unclamped column 10: candidates are column 9, rows 4..6, including (9, 5) itself
    assert ok
    np.testing.assert_allclose((ux, uy), (-1.0, 0.0), atol=1e-15)


def test_corner_1000_1000_only_candidate_is_own_cell():
    counts = np.zeros((10, 10), dtype=np.int64)
    counts[9, 9] = 7
    for seed in range(5):
        ux, uy, ok = _lv(1000.0, 1000.0, counts, seed)
        np.testing.assert_allclose((ux, uy), (-math.sqrt(0.5), -math.sqrt(0.5)), atol=1e-15)


def test_no_quirk_at_zero_walls():
    counts = np.zeros((10, 10), dtype=np.int64)
    counts[0, 0] = 0
    counts[1, :] = 9
    counts[:, 1] = 9  # every neighbour of (0, 0) busy: candidates exclude the own cell
    ux, uy, ok = _lv(0.0, 0.0, counts)
    assert ok and (ux, uy) != (0.0, 0.0)
    assert ux >= 0 and uy >= 0


def test_ties_broken_uniformly():
    counts = np.zeros((10, 10), dtype=np.int64)  # 8 tied neighbours around (5, 5)
    rng = rng_from_seed(3)
    seen = {}
    n = 8000
    for _ in range(n):
        ux, uy, _ = least_visited_direction(550.0, 550.0, counts, 100.0, rng)
        key = (round(ux, 6), round(uy, 6))
        seen[key] = seen.get(key, 0) + 1
    assert len(seen) == 8
    freq = np.array(list(seen.values())) / n
    assert np.all(np.abs(freq - 1 / 8) < 0.02)  # ~5 sigma


def test_choose_is_distinct_and_covers_all():
    rng = rng_from_seed(1)
    idx = np.empty(10, dtype=np.int64)
    hits = np.zeros(10)
    for _ in range(3000):
        pdoa_choose(10, 3, rng, idx)
        assert len(set(idx[:3])) == 3
        hits[idx[:3]] += 1
    assert np.all(np.abs(hits / 9000 - 0.1) < 0.02)


def test_error_vanishes_at_the_emitter_without_noise():
    e = (321.0, 654.0)
    sx = np.array([100.0, 800.0, 500.0, 900.0])
    sy = np.array([100.0, 200.0, 900.0, 900.0])
    p = np.array([rss_db(x, y, *e, 20.0, 2.0) for x, y in zip(sx, sy)])
    assert pdoa_error(*e, sx, sy, p, 2.0) == pytest.approx(0.0, abs=1e-20)
    assert pdoa_error(500.0, 500.0, sx, sy, p, 2.0) > 1.0


def test_estimator_recovers_known_emitter_from_noise_free_rss():
    rng = rng_from_seed(5)
    e = (700.0, 250.0)
    # four samples over-determine the PDOA locus (three give two circle intersections)
    sx = np.array([100.0, 900.0, 450.0, 950.0])
    sy = np.array([150.0, 600.0, 950.0, 50.0])
    p = np.array([rss_db(x, y, *e, 20.0, 2.0) for x, y in zip(sx, sy)])
    x, y = pdoa_search(sx, sy, p, 200000, 1000.0, 1000.0, 2.0, rng)
    assert math.hypot(x - e[0], y - e[1]) < 10.0
    # three samples: the best candidate is (near) a zero of Q, one of the two intersections
    x, y = pdoa_search(sx[:3], sy[:3], p[:3], 200000, 1000.0, 1000.0, 2.0, rng)
    assert pdoa_error(x, y, sx[:3], sy[:3], p[:3], 2.0) < 1e-2
    # the full predictor (random 3 of 10 samples, 60 candidates, as in the model): the error
    # of the model's cheap search is typically tens of metres without noise
    sx10 = np.linspace(50, 950, 10)
    sy10 = np.array([100, 900, 300, 700, 500, 200, 800, 400, 600, 150], float)
    p10 = np.array([rss_db(x, y, *e, 20.0, 2.0) for x, y in zip(sx10, sy10)])
    errs = [math.hypot(*(np.array(pdoa_predict(sx10, sy10, p10, 3, 60, 1000.0, 1000.0, 2.0, rng))
                         - e)) for _ in range(200)]
    assert np.median(errs) < 120.0


def test_search_returns_the_full_float64_evaluations_argmin():
    """The fast search (float32 Q, early exit for four samples, the vectorised two-pass path for
    three) returns exactly the candidate a plain full float64 evaluation of Q over the same
    candidates picks (on these 1500 searches; float32 can differ only at near-ties of Q),
    also when two samples coincide; when all do, Q is constant and the first candidate is
    returned; and the search leaves the generator one word further on (its candidates' key),
    however many candidates it has."""
    from onboard.pdoa import pdoa_candidate

    rs = np.random.default_rng(9)
    for trial in range(1500):
        m = 3 if trial % 3 else 4
        sx, sy = rs.uniform(0, 1000, m), rs.uniform(0, 1000, m)
        p = rs.normal(-40, 8, m)
        if trial % 10 == 0:  # a swarm piled on a wall: coincident samples
            sx[1:] = sx[0]
            sy[1:] = sy[0]
        elif trial % 10 == 1:
            sx[1], sy[1] = sx[0], sy[0]
        seed = int(rs.integers(1 << 30))
        got = pdoa_search(sx, sy, p, 60, 1000.0, 1000.0, 2.0, rng_from_seed(seed))
        s0 = rng_from_seed(seed)[0]
        cands = [pdoa_candidate(s0, i, 1000.0, 1000.0) for i in range(60)]
        if trial % 10 == 0:
            # all samples at one point: Q is the same everywhere (exact ties in the ratio form
            # d_j^2 / d_0^2 = 1; the float64 reference's separate logs differ at 1e-16), so
            # the search returns the first candidate
            assert got == cands[0]
        else:
            qs = [pdoa_error(x, y, sx, sy, p, 2.0) for x, y in cands]
            assert got == cands[int(np.argmin(qs))]
        r = rng_from_seed(seed)
        pdoa_search(sx, sy, p, 60, 1000.0, 1000.0, 2.0, r)
        assert int(r[0]) == (int(s0) + 0x9E3779B97F4A7C15) % 2**64  # one Weyl step


def test_candidates_are_float32_points_of_the_area():
    from onboard.pdoa import pdoa_candidate

    s0 = rng_from_seed(4)[0]
    pts = np.array([pdoa_candidate(s0, i, 1000.0, 600.0) for i in range(20000)])
    assert np.all(pts.astype(np.float32).astype(np.float64) == pts)
    assert np.all((pts >= 0) & (pts <= [1000.0, 600.0]))
    assert abs(pts[:, 0].mean() - 500) < 5 and abs(pts[:, 1].mean() - 300) < 3


def test_choice_by_word_position_is_the_sequential_choice():
    from onboard.pdoa import pdoa_choose_at

    for seed in range(50):
        r = rng_from_seed(seed)
        s0 = r[0]
        a = np.empty(10, dtype=np.int64)
        b = np.empty(10, dtype=np.int64)
        pdoa_choose(10, 3, r, a)
        pdoa_choose_at(10, 3, s0, 0, b)
        assert a[:3].tolist() == b[:3].tolist()
        assert int(r[0]) == (int(s0) + 3 * 0x9E3779B97F4A7C15) % 2**64
