"""The three descriptors and the fitness on hand-built configurations (MODEL 6)."""

import math

import numpy as np
import pytest

from sim.descriptors import (
    POLY_APOTHEM,
    POLY_NCOS,
    POLY_NSIN,
    disc_union_area,
    exploration_value,
    fitness,
    largest_group,
    localization_value,
    network_percent,
    polygon_union_area,
)

R = 200.0


def grid_area(centres, inside, h=2.0):
    """Independent check: count grid points inside the union (midpoint rule)."""
    lo = centres.min(0) - R - h
    hi = centres.max(0) + R + h
    xs = np.arange(lo[0], hi[0], h) + h / 2
    ys = np.arange(lo[1], hi[1], h) + h / 2
    X, Y = np.meshgrid(xs, ys)
    hit = np.zeros(X.shape, bool)
    for c in centres:
        hit |= inside(X - c[0], Y - c[1])
    return hit.sum() * h * h


def in_disc(dx, dy):
    return dx * dx + dy * dy < R * R


def in_poly(dx, dy):
    ok = np.ones(dx.shape, bool)
    for nx, ny in zip(POLY_NCOS, POLY_NSIN):
        ok &= dx * nx + dy * ny <= R * POLY_APOTHEM
    return ok


def test_exploration_all_agents_in_one_cell():
    counts = np.zeros((10, 10), dtype=np.int64)
    counts[3, 3] = 10
    assert exploration_value(counts, 9.0) == 0.0


def test_exploration_is_upper_median_over_nine():
    counts = np.arange(100, dtype=np.int64).reshape(10, 10)[::-1]  # sorted: 0..99
    assert exploration_value(counts, 9.0) == 50 / 9  # element [50], no cap


def test_single_disc_values():
    one = np.zeros((10, 2)) + 500.0  # all agents at one point: one disc
    assert network_percent(one, R, True, True, 3.14) == pytest.approx(0.1997801586, abs=1e-10)
    assert network_percent(one, R, False, False, math.pi) == pytest.approx(0.2, abs=1e-12)
    assert polygon_union_area(one[:1], R) == pytest.approx(32 * R * R * math.sin(2 * math.pi / 64))


@pytest.mark.parametrize("spacing,linked", [(190.0, True), (210.0, False)])
def test_chain(spacing, linked):
    pos = np.stack([100 + spacing * np.arange(10), np.full(10, 500.0)], axis=1)
    members = largest_group(pos, R, True)
    if linked:
        assert members.all()
        exact = disc_union_area(pos, R)
        assert exact == pytest.approx(grid_area(pos, in_disc), rel=2e-3)
        poly = polygon_union_area(pos, R)
        assert poly == pytest.approx(grid_area(pos, in_poly), rel=2e-3)
        assert poly < exact
        assert network_percent(pos, R, False, False, math.pi) == pytest.approx(
            exact / (10 * math.pi * R * R / 2))
    else:
        # no links at 210 m: every group has one agent; the first is the largest
        assert members.tolist() == [True] + [False] * 9
        assert network_percent(pos, R, True, True, 3.14) == pytest.approx(0.1997801586, abs=1e-9)


def test_grouping_quirk_drops_the_bridging_agent():
    # 0 and 1 are 300 m apart; 2 bridges them; 3 hangs off 2 only.
    pos = np.array([[100.0, 500.0], [400.0, 500.0], [250.0, 500.0], [250.0, 680.0]]
                   + [[900.0 + 0 * i, 100.0 + 250 * i] for i in range(4)] + [[50, 50], [50, 950]])
    ffi = largest_group(pos, R, True)
    true = largest_group(pos, R, False)
    # ffi2020: {0}, {1}, agent 2 merges them into {0, 1} without itself; 3 links only to 2,
    # which is in no group: 3 starts its own group.
    assert np.flatnonzero(ffi).tolist() == [0, 1]
    assert np.flatnonzero(true).tolist() == [0, 1, 2, 3]
    a_ffi = network_percent(pos, R, True, False, math.pi)
    a_true = network_percent(pos, R, False, False, math.pi)
    expected_ffi = disc_union_area(pos[[0, 1]], R) / (10 * math.pi * R * R / 2)
    assert a_ffi == pytest.approx(expected_ffi)
    assert a_true > a_ffi


def test_coincident_agents_count_once():
    pos = np.zeros((10, 2))  # all in the corner: a pile-up
    pos[5:] = [1000.0, 1000.0]
    assert disc_union_area(pos[[0, 5]], R) == pytest.approx(2 * math.pi * R * R)
    assert network_percent(pos, R, False, False, math.pi) == pytest.approx(0.2)


def test_localization_spread():
    hist = np.zeros((10, 20, 2)) + 300.0
    count = np.full(10, 20)
    assert localization_value(hist, count, 500.0) == 0.0
    hist[:5, :, 0] = 200.0  # two clusters 200 m apart: each point 100 m from the mean
    hist[5:, :, 0] = 400.0
    assert localization_value(hist, count, 500.0) == pytest.approx(0.2)
    hist[:5, :, 0] = -2000.0
    assert localization_value(hist, count, 500.0) == 1.0  # capped
    count[:] = 1  # only the first slot of each ring is used
    hist[:, 1:, :] = 1e6
    assert localization_value(hist, count, 500.0) == 1.0


def test_fitness_formula():
    g = np.zeros((2, 32))
    assert fitness(g).tolist() == [2.0, 2.0]
    g[1, 0:8] = 3.0 / math.sqrt(8)  # |k| = 3
    g[1, 8:16] = 0.5  # |t| = sqrt(2)
    g[1, 16:] = 77.0  # c, sigma do not count
    assert fitness(g)[1] == pytest.approx(2 / (1 + 3 + math.sqrt(2)))
