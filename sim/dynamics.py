"""Point-mass vehicle dynamics (MODEL 3): a saturated velocity tracker, semi-implicit Euler.

One implementation, used by the batch simulator (dt = 1 s) and by the MAVLink vehicle simulator
(any dt): a = clip_norm(v_sp - v, a_max) [m/s^2, with a unit gain of 1/s]; v <- clip_norm(v + a dt,
v_max); x <- x + v dt; x clamped componentwise to the area. Clamping does not change v, so an
agent pushing outwards sits on the wall with a non-zero velocity, as in the original.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from onboard.fastmath import fdiv


@njit(cache=True, inline="always")
def clip_norm(x: float, y: float, limit: float) -> tuple[float, float]:
    """Scale (x, y) down to length ``limit`` if it is longer; unchanged otherwise.

    Without a branch (a select of the factor; x * 1.0 is x, so the bits are those of the
    branching form): the batch kernel's agents clip about half the time at random, and the
    mispredicted branch cost more than the multiplications."""
    n = math.sqrt(x * x + y * y)
    s = fdiv(limit, n) if n > limit else 1.0
    return x * s, y * s


@njit(cache=True, inline="always")
def step_agent(x: float, y: float, vx: float, vy: float, spx: float, spy: float, dt: float,
               max_accel: float, max_speed: float, width: float, height: float):
    """One physics step of one vehicle.

    Args:
        x, y: position [m] in the area frame (x east, y north).
        vx, vy: velocity [m/s].
        spx, spy: velocity setpoint [m/s].
        dt: step [s]. max_accel [m/s^2], max_speed [m/s], width/height of the area [m].
    Returns:
        (x, y, vx, vy, raw_x, raw_y): the clamped new position, the new velocity and the
        unclamped position x + v dt (the stall check's aliasing quirk needs it).
    """
    ax, ay = clip_norm(spx - vx, spy - vy, max_accel)
    vx, vy = clip_norm(vx + ax * dt, vy + ay * dt, max_speed)
    rx = x + vx * dt
    ry = y + vy * dt
    return min(max(rx, 0.0), width), min(max(ry, 0.0), height), vx, vy, rx, ry


@njit(cache=True)
def step_point_masses(pos: np.ndarray, vel: np.ndarray, vsp: np.ndarray, dt: float,
                      max_accel: float, max_speed: float, width: float, height: float) -> None:
    """Step ``n`` vehicles in place. pos, vel, vsp: (n, 2) float64 [m, m/s, m/s]."""
    for a in range(pos.shape[0]):
        x, y, vx, vy, _, _ = step_agent(pos[a, 0], pos[a, 1], vel[a, 0], vel[a, 1], vsp[a, 0],
                                        vsp[a, 1], dt, max_accel, max_speed, width, height)
        pos[a, 0] = x
        pos[a, 1] = y
        vel[a, 0] = vx
        vel[a, 1] = vy
