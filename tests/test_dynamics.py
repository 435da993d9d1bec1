"""Point-mass dynamics invariants (MODEL 3), as property tests."""

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.dynamics import step_agent, step_point_masses

coord = st.floats(0.0, 1000.0)
vel = st.floats(-10.0, 10.0)
sp = st.floats(-200.0, 200.0)


@settings(max_examples=400, deadline=None)
@given(coord, coord, vel, vel, sp, sp, st.floats(0.01, 1.0))
def test_limits_hold(x, y, vx, vy, sx, sy, dt):
    n = math.hypot(vx, vy)
    if n > 10.0:
        vx, vy = vx * 10 / n, vy * 10 / n
    x2, y2, vx2, vy2, rx, ry = step_agent(x, y, vx, vy, sx, sy, dt, 1.0, 10.0, 1000.0, 1000.0)
    assert math.hypot(vx2, vy2) <= 10.0 + 1e-9  # speed limit
    assert math.hypot(vx2 - vx, vy2 - vy) <= 1.0 * dt + 1e-9  # acceleration limit
    assert 0.0 <= x2 <= 1000.0 and 0.0 <= y2 <= 1000.0  # area clamp
    assert (rx, ry) == (x + vx2 * dt, y + vy2 * dt)  # semi-implicit Euler, unclamped raw


def test_clamp_keeps_velocity_and_first_move_is_slow():
    x, y, vx, vy, _, _ = step_agent(0.0, 500.0, -5.0, 0.0, -10.0, 0.0, 1.0, 1.0, 10.0, 1e3, 1e3)
    assert (x, vx) == (0.0, -6.0)  # pinned to the wall, still pushing outwards
    p = np.zeros((1, 2))
    v = np.zeros((1, 2))
    step_point_masses(p, v, np.array([[10.0, 10.0]]), 1.0, 1.0, 10.0, 1e3, 1e3)
    assert math.hypot(*p[0]) <= 1.0 + 1e-12


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32), st.sampled_from(["default", "frontiers2020"]))
def test_simulated_swarm_respects_limits(seed, scenario):
    from mfbase.scenario import Scenario
    from sim.trace import simulate_trace

    scn = Scenario.load(scenario)
    lo, hi = scn.bounds_arrays()
    g = np.random.default_rng(seed).uniform(lo, hi)
    tr = simulate_trace(g, scn, seed=seed)
    p = tr.positions
    assert p.min() >= 0.0 and p[..., 0].max() <= 1000.0 and p[..., 1].max() <= 1000.0
    step = np.linalg.norm(np.diff(p, axis=0), axis=2)
    assert step.max() <= 10.0 + 1e-9  # |dx| <= v_max dt (clamping only shortens)
    assert step[0].max() <= 1.0 + 1e-9  # first movement at most a_max dt^2
