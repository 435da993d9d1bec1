"""Packing MAVLink messages: one sequence-numbered, optionally signed encoder per source
(sysid, compid), and the clipping that makes any field value packable.

The one encoder of mfswarm: the simulated vehicles, the onboard nodes, the ground station and the
tests' client all send through :class:`Encoder`.
"""

from __future__ import annotations

import math
import struct
import time

from pymavlink.dialects.v20 import common as mavlink

#: Range of each MAVLink integer wire type.
INT_RANGES: dict[str, tuple[int, int]] = {
    "int8_t": (-(1 << 7), (1 << 7) - 1), "uint8_t": (0, (1 << 8) - 1),
    "int16_t": (-(1 << 15), (1 << 15) - 1), "uint16_t": (0, (1 << 16) - 1),
    "int32_t": (-(1 << 31), (1 << 31) - 1), "uint32_t": (0, (1 << 32) - 1),
    "int64_t": (-(1 << 63), (1 << 63) - 1), "uint64_t": (0, (1 << 64) - 1),
    "uint8_t_mavlink_version": (0, (1 << 8) - 1),
}
#: Largest finite float32 (MAVLink ``float``).
FLOAT32_MAX = 3.4028234663852886e38


def _clamp_value(v: object, ftype: str) -> object:
    """``v`` made packable as ``ftype``: integers clipped to the type's range (non-integral
    numbers rounded, NaN -> 0), finite floats beyond float32 to +-FLOAT32_MAX (inf and NaN stay:
    MAVLink floats carry them)."""
    rng = INT_RANGES.get(ftype)
    if rng is not None:
        if not isinstance(v, int):
            try:
                f = float(v)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                return 0
            if math.isnan(f):
                return 0
            v = rng[1] if f > rng[1] else rng[0] if f < rng[0] else int(round(f))
        return min(max(v, rng[0]), rng[1])
    if ftype == "float":
        try:
            f = float(v)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return 0.0
        if math.isfinite(f) and abs(f) > FLOAT32_MAX:
            return math.copysign(FLOAT32_MAX, f)
        return f
    return v


def clamp_fields(msg: mavlink.MAVLink_message) -> list[str]:
    """Clip every field of ``msg`` to its wire type, in place (see :func:`_clamp_value`).

    The one place that makes an out-of-range value packable: a simulated vehicle climbing at an
    absurd rate must send ``vz = 32767`` cm/s, not die in ``struct.pack``. Returns the names of
    the fields it changed (``[]``: the message was already packable)."""
    changed = []
    for name, ftype in zip(msg.fieldnames, msg.fieldtypes):
        v = getattr(msg, name)
        if isinstance(v, (bytes, bytearray, str)):
            continue
        if isinstance(v, (list, tuple)):
            new = [_clamp_value(x, ftype) for x in v]
            same = all(_same(a, b) for a, b in zip(new, v))
        else:
            new = _clamp_value(v, ftype)
            same = _same(new, v)
        setattr(msg, name, new)  # even when equal: 3.0 in an integer field becomes 3
        if not same:
            changed.append(name)
    return changed


def _same(a: object, b: object) -> bool:
    """Equal values, NaN equal to NaN."""
    try:
        return a == b or (math.isnan(a) and math.isnan(b))  # type: ignore[arg-type]
    except TypeError:
        return False


class Encoder:
    """Packs messages for one source (sysid, compid) with its own sequence number; signs them
    when a key is given (link id 0, pymavlink's timestamping).

    A field outside its wire type's range (e.g. ``GLOBAL_POSITION_INT.vz`` beyond int16) is
    clipped by :func:`clamp_fields` instead of raising; ``clamped`` counts them per
    ``MESSAGE.field``."""

    def __init__(self, sysid: int, compid: int, signing_key: bytes | None = None) -> None:
        self.mav = mavlink.MAVLink(None, sysid, compid)
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100000)
        self.clamped: dict[str, int] = {}

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        """MAVLink 2 bytes of ``msg``; advances the sequence number. Out-of-range fields are
        clipped to their wire type (counted in ``clamped``)."""
        mav = self.mav
        try:
            buf = msg.pack(mav)
        except (struct.error, OverflowError, TypeError):
            # struct.pack runs before pymavlink touches the sequence or signing state
            for name in clamp_fields(msg):
                key = f"{msg.get_type()}.{name}"
                self.clamped[key] = self.clamped.get(key, 0) + 1
            buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf
