"""Parameter tables of the simulated autopilots: one entry's shape and the wire encodings."""

from __future__ import annotations

import struct
from typing import NamedTuple

from pymavlink.dialects.v20 import common as mavlink

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT8 = mavlink.MAV_PARAM_TYPE_INT8
INTEGER_TYPES = (INT8, INT16, INT32)


class ParamSpec(NamedTuple):
    """One parameter: default (``None``: from the scenario), MAV_PARAM_TYPE, the accepted range
    ``lo..hi`` (inclusive, the autopilot's documented min/max unless noted), whether PARAM_SET
    may change it, and what it means."""

    default: float | int | None
    ptype: int
    lo: float
    hi: float
    doc: str
    read_only: bool = False


#: AUTOPILOT_VERSION capabilities both simulated autopilots have (each adds its own).
BASE_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)


def widened_range(spec: ParamSpec, default: float | int) -> tuple[float, float]:
    """Accepted range of a parameter whose default is ``default``: the documented range,
    widened to include the default (a scenario may define a vehicle the autopilot would not)."""
    return min(spec.lo, default), max(spec.hi, default)


def encode_param(value: float | int, ptype: int, bytewise: bool = True) -> float:
    """PARAM_VALUE ``param_value`` field: floats as is; integers byte-wise (PX4, ``bytewise``)
    or as a float value (ArduPilot: a C cast)."""
    if ptype in INTEGER_TYPES:
        if bytewise:
            return struct.unpack("<f", struct.pack("<i", int(value)))[0]
        return float(int(value))
    return float(value)


def decode_param(raw: float, ptype: int, bytewise: bool = True) -> float | int:
    """Inverse of :func:`encode_param` (a non-finite or out-of-range cast value stays a float,
    for the range check to refuse)."""
    if ptype in INTEGER_TYPES:
        if bytewise:
            return struct.unpack("<i", struct.pack("<f", raw))[0]
        if raw != raw or abs(raw) >= 2**31:
            return float(raw)
        return int(round(raw))
    return float(raw)
