"""The Sigmoid-Well controller against hand-computed values (MODEL 5)."""

import math

import numpy as np
import pytest

from onboard.controller import (
    controller_constants,
    decode_genome,
    enabled_mask,
    sigmoid_well,
    validate_genomes,
    velocity_setpoint,
)

CTRL = controller_constants()


def sw(r, k, t, c, s):
    return sigmoid_well(r, k, t, c, s, CTRL)


class TestPaperExample:
    """k = 5, t = -0.1, c = 500, sigma = 100 (the paper's Figure 3 example)."""

    K, T, C, S = 5.0, -0.1, 500.0, 100.0

    def test_zero_at_centre(self):
        assert sw(500.0, self.K, self.T, self.C, self.S) == 0.0

    def test_one_spread_out(self):
        # S = 5 tanh(0.5) = 2.31058; W = -2 * 100 * (-0.1) * e^-1 = 7.35759
        expected = 5 * math.tanh(0.5) + 20 * math.exp(-1)
        assert sw(600.0, self.K, self.T, self.C, self.S) == pytest.approx(expected, rel=1e-12)
        assert expected == pytest.approx(9.668175, abs=1e-6)

    def test_antisymmetric(self):
        for d in (13.0, 100.0, 250.0, 480.0):
            assert sw(500 + d, self.K, self.T, self.C, self.S) == pytest.approx(
                -sw(500 - d, self.K, self.T, self.C, self.S), rel=1e-12)

    def test_far_field_uses_floored_exponent(self):
        # r = 1000: z = 5 (inside the sigmoid clip), z^2 = 25 > 8: well = e^-8
        expected = 5 * (2 / (1 + math.exp(-5)) - 1) - 2 * 500 * (-0.1) * math.exp(-8)
        assert sw(1000.0, self.K, self.T, self.C, self.S) == pytest.approx(expected, rel=1e-12)
        assert expected == pytest.approx(4.966618, abs=1e-6)


def test_sigmoid_saturates_at_clip():
    # z = 50 >> 8: S = k * (2 / (1 + e^-8) - 1) = 0.999329 k
    assert sw(600.0, 2.0, 0.0, 100.0, 10.0) == pytest.approx(2 * 0.99932924, rel=1e-7)
    assert sw(0.0, 2.0, 0.0, 600.0, 10.0) == pytest.approx(-2 * 0.99932924, rel=1e-7)


def test_exponent_clip_beyond_the_bounded_exp_is_refused():
    assert controller_constants(exponent_clip=700.0)[2] == 700.0
    for bad in (0.0, -1.0, 700.5, math.inf, math.nan):
        with pytest.raises(ValueError, match="exponent_clip must be in"):
            controller_constants(exponent_clip=bad)


def test_well_tail_is_linear_far_away():
    # Delta = 1000 m, t = 0.5: |W| = 2 * 1000 * 0.5 * e^-8 = 0.3355 (MODEL 5.3)
    w = sw(1000.0, 0.0, 0.5, 0.0, 10.0)
    assert w == pytest.approx(-1000 * math.exp(-8), rel=1e-12)
    assert abs(w) == pytest.approx(0.33546, abs=1e-5)
    assert sw(2000.0, 0.0, 0.5, 0.0, 10.0) == pytest.approx(2 * w, rel=1e-12)


def test_zero_spread_is_a_sign_step_with_tail():
    # sigma = 0 -> floor 1e-5: S = +-0.999329 k, W keeps only its e^-8 tail
    assert sw(500.001, 1.0, 0.2, 500.0, 0.0) == pytest.approx(
        0.99932924 - 2 * 0.001 * 0.2 * math.exp(-8), rel=1e-7)
    assert sw(499.0, 1.0, 0.0, 500.0, 0.0) == pytest.approx(-0.99932924, rel=1e-7)


def test_decode_sorts_neighbour_pairs_by_centre_then_spread():
    g = np.zeros(32)
    g[0:8] = np.arange(1, 9)  # k keeps order
    g[8:16] = np.arange(11, 19) / 100  # t keeps order
    g[16:24] = [300, 100, 300, 50, 900, 100, 7, 8]  # c: two ties
    g[24:32] = [5, 9, 1, 2, 3, 4, 70, 80]
    p = decode_genome(g)
    np.testing.assert_array_equal(p[0], np.arange(1, 9))
    np.testing.assert_array_equal(p[1], np.arange(11, 19) / 100)
    np.testing.assert_array_equal(p[2], [50, 100, 100, 300, 300, 900, 7, 8])
    np.testing.assert_array_equal(p[3], [2, 4, 9, 1, 5, 3, 70, 80])


def _genome(k=None, t=None, c=None, s=None):
    g = np.zeros(32)
    for block, v in enumerate((k, t, c, s)):
        if v is not None:
            g[8 * block:8 * block + 8] = v
    return g


def _setpoint(pos, g, lv=(1.0, 0.0), emitter=(500.0, 500.0), disabled=()):
    return velocity_setpoint(np.asarray(pos, float), 0, np.asarray(lv, float), True,
                             np.asarray(emitter, float), True, decode_genome(g),
                             enabled_mask(disabled), CTRL)


def test_least_visited_weight_rule():
    pos = [[500.0, 500.0]] + [[500.0 + 100 * i, 900.0] for i in range(9)]
    for k7, active in ((-3.0, False), (0.0, False), (0.009, False), (0.01, True), (2.0, True)):
        k = np.zeros(8)
        k[6] = k7
        v = _setpoint(pos, _genome(k=k), lv=(0.6, 0.8))
        if active:
            np.testing.assert_allclose(v, 10 * k7 * np.array([0.6, 0.8]) / 8, rtol=1e-14)
        else:
            np.testing.assert_array_equal(v, [0.0, 0.0])


def test_setpoint_is_gain_times_force_over_eight():
    # one neighbour 300 m east, everyone else far; only input 0 active with a pure sigmoid
    pos = np.array([[100.0, 100.0], [400.0, 100.0]] + [[900.0, 900.0]] * 8)
    k = np.zeros(8)
    k[0] = 2.0
    c = np.zeros(8)
    c[:6] = 200.0
    s = np.full(8, 50.0)
    v = _setpoint(pos, _genome(k=k, c=c, s=s))
    f = 2.0 * (2 / (1 + math.exp(-2.0)) - 1)  # z = (300 - 200) / 50 = 2
    np.testing.assert_allclose(v, [10 * f / 8, 0.0], atol=1e-14)


def test_nearest_first_with_stable_ties_and_disabled_inputs():
    pos = np.array([[0.0, 0.0], [0.0, 50.0], [50.0, 0.0], [0.0, 300.0]] + [[999.0, 999.0]] * 6)
    k = np.array([1.0, 0, 0, 0, 0, 0, 0, 0])
    c = np.zeros(8)
    s = np.full(8, 1e-3)
    # two neighbours at 50 m tie: rank 1 is the earlier in list order, (0, 50): +y
    v = _setpoint(pos, _genome(k=k, c=c, s=s))
    np.testing.assert_allclose(v, [0.0, 10 * 0.99932924 / 8], rtol=1e-7)
    np.testing.assert_array_equal(_setpoint(pos, _genome(k=k, c=c, s=s), disabled=(0,)), [0, 0])


def test_zero_offset_points_north():
    pos = np.array([[10.0, 10.0], [10.0, 10.0]] + [[900.0, 900.0]] * 8)
    k = np.zeros(8)
    k[0] = 1.0
    c = np.zeros(8)
    c[0] = -1.0  # r = 0 > c: attract along the degenerate direction +y
    v = _setpoint(pos, _genome(k=k, c=c, s=np.full(8, 1e-3)))
    assert v[0] == 0.0 and v[1] > 0.0


@pytest.mark.parametrize("bad", [np.zeros(31), np.zeros((2, 33)), np.full(32, np.nan)])
def test_validate_genomes_rejects(bad):
    with pytest.raises(ValueError):
        validate_genomes(bad)
