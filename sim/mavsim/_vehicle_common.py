"""Names the parts of :class:`sim.mavsim.vehicle.Vehicle` share: the address type, the
SET_POSITION_TARGET_* type-mask bits and small numeric helpers.

A module of its own so that each part (``_vehicle_*.py``) imports them without importing
:mod:`sim.mavsim.vehicle`, which imports the parts.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

Addr = tuple[str, int]
M = mavlink
INF = float("inf")

# Mask bits of SET_POSITION_TARGET_*.type_mask
_IGN_X, _IGN_Y, _IGN_Z = (M.POSITION_TARGET_TYPEMASK_X_IGNORE, M.POSITION_TARGET_TYPEMASK_Y_IGNORE,
                          M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_IGN_VX, _IGN_VY, _IGN_VZ = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE,
                             M.POSITION_TARGET_TYPEMASK_VY_IGNORE,
                             M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_IGN_YAW, _IGN_YAW_RATE = (M.POSITION_TARGET_TYPEMASK_YAW_IGNORE,
                           M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


def _finite(x: float) -> bool:
    return x is not None and math.isfinite(x)


def _i(x: float) -> int:
    """A command parameter as an integer (NaN, inf and junk -> 0)."""
    return int(round(x)) if math.isfinite(x) and abs(x) < 2**31 else 0


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
