"""Setpoint safety: the geofence and the limits every commanded velocity passes through.

The controller may ask for anything; what leaves the node is finite, within the vehicle's speed
limit, and never carries the drone outside the area plus a margin. The fence works on a
look-ahead: a velocity component that would take the drone past the fence within ``lookahead_s``
is cut to what reaches the fence, and a drone already outside is sent back in. Units: metres,
m/s, seconds; area frame (x east, y north).
"""

from __future__ import annotations

import math


def fence_velocity(x: float, y: float, vx: float, vy: float, width: float, height: float,
                   margin: float, lookahead_s: float, return_speed: float) -> tuple[float, float]:
    """Velocity after the geofence.

    Args:
        x, y: position [m]. vx, vy: requested velocity [m/s].
        width, height: the area [m]; the fence is [-margin, width + margin] x [-margin,
            height + margin].
        lookahead_s: horizon [s] of the check. return_speed: speed [m/s] back in when outside.
    Returns:
        (vx, vy) such that the position after ``lookahead_s`` stays inside the fence, or, when
        already outside, pointing back in at ``return_speed`` on the offending axis.
    """
    out = []
    for p, v, size in ((x, vx, width), (y, vy, height)):
        lo, hi = -margin, size + margin
        if p < lo:
            v = max(v, return_speed)
        elif p > hi:
            v = min(v, -return_speed)
        else:
            nxt = p + v * lookahead_s
            if nxt < lo:
                v = (lo - p) / lookahead_s
            elif nxt > hi:
                v = (hi - p) / lookahead_s
        out.append(v)
    return out[0], out[1]


def limit_speed(vx: float, vy: float, max_speed: float) -> tuple[float, float]:
    """Scale (vx, vy) down to ``max_speed`` [m/s]; a non-finite request becomes (0, 0)."""
    if not (math.isfinite(vx) and math.isfinite(vy)):
        return 0.0, 0.0
    n = math.hypot(vx, vy)
    if n > max_speed:
        return vx * max_speed / n, vy * max_speed / n
    return vx, vy


def safe_velocity(x: float, y: float, vx: float, vy: float, *, width: float, height: float,
                  margin: float, lookahead_s: float, max_speed: float) -> tuple[float, float]:
    """Limit, then fence, then limit again (the fence can only slow an axis down, except when
    returning from outside at a speed below ``max_speed``)."""
    vx, vy = limit_speed(vx, vy, max_speed)
    vx, vy = fence_velocity(x, y, vx, vy, width, height, margin, lookahead_s,
                            min(2.0, max_speed))
    return limit_speed(vx, vy, max_speed)
