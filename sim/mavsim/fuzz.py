"""Seeded hostile MAVLink traffic for the simulator's robustness checks.

Used by ``tests/test_hardening_mavsim.py`` (a bounded number of datagrams, in process) and
``bench/fuzz_mavsim.py`` (30 s against a running ``mfswarm sim`` over UDP). Every draw comes from
one ``numpy`` generator seeded by the caller, so a failing run can be replayed exactly.

A datagram is one of (probabilities in :data:`MIX`):

* ``valid``: a well-formed, correctly framed message of a type the simulator handles (commands,
  setpoints, modes, parameters, missions, TIMESYNC, HEARTBEAT), with hostile field values: every
  integer type's bounds, floats such as 1e30, +-FLOAT32_MAX, NaN, +-inf, 3e9, 5000; PARAM_SET of
  every parameter to such values; SET_MESSAGE_INTERVAL with huge, negative and NaN intervals;
  NAV_TAKEOFF to 5000 m; arm/disarm (forced or not) to reach the flight states;
* ``mutated``: such a message with 1-3 bytes overwritten (mostly CRC failures);
* ``glued``: a truncated frame, a few 0xFD start bytes and a whole frame in one datagram;
* ``random``: 1-300 random bytes;
* ``sequence``: the probe that killed the simulator (issue 16), aimed at one vehicle, one
  datagram each: PARAM_SET MPC_TKO_SPEED, MPC_ACC_UP_MAX and MPC_Z_VEL_MAX_UP = 1000, a forced
  arm, NAV_TAKEOFF to 5000 m AMSL, SET_MESSAGE_INTERVAL of HEARTBEAT to 3e9 us,
  GET_MESSAGE_INTERVAL, a TIMESYNC request.

Well-formed messages go to the autopilot port of the vehicle they address 80 % of the time
(else to any port), so that most of them are handled rather than forwarded.

MAV_CMD_INJECT_FAILURE is never sent: faults are deliberate test input (a killed vehicle goes
silent by design), not hostile input; ``tests/test_mavsim.py`` covers them.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mfbase.mavlink import FLOAT32_MAX, INT_RANGES, Encoder

from . import px4

M = mavlink

#: Messages the simulator's vehicles handle, plus HEARTBEAT (what every peer sends).
MESSAGES = ("COMMAND_LONG", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED",
            "SET_POSITION_TARGET_GLOBAL_INT", "SET_MODE", "PARAM_REQUEST_LIST",
            "PARAM_REQUEST_READ", "PARAM_SET", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
            "MISSION_REQUEST", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM",
            "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "TIMESYNC", "HEARTBEAT")
#: Commands drawn for COMMAND_LONG / COMMAND_INT (plus a random uint16 one time in ten).
COMMANDS = (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
            M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_SET_MESSAGE_INTERVAL,
            M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_GET_HOME_POSITION,
            M.MAV_CMD_DO_REPOSITION, M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_MISSION_START)
#: Hostile float values (all packable as float32).
FLOATS = (0.0, 1.0, -1.0, 0.5, 21196.0, 1000.0, 5000.0, 3e9, 1e30, -1e30, FLOAT32_MAX,
          -FLOAT32_MAX, 1e-30, math.nan, math.inf, -math.inf, 2.0**31, -2.0**31, 65535.0, 1e6)
#: Stream ids SET_MESSAGE_INTERVAL is aimed at (HEARTBEAT first).
STREAM_IDS = (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
              M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_SYS_STATUS,
              M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, M.MAVLINK_MSG_ID_BATTERY_STATUS)
INTERVALS_US = (3e9, 1e30, -1e30, -1.0, -5.0, 0.0, 1.0, 1e3, 1e6, 60e6, 61e6, math.nan,
                math.inf, FLOAT32_MAX)
MIX = (("valid", 0.54), ("mutated", 0.2), ("glued", 0.1), ("random", 0.15), ("sequence", 0.01))


class HostileTraffic:
    """Datagrams for a simulator of ``vehicles`` vehicles.

    Args:
        seed: seed of every draw.
        vehicles: the simulator's vehicle count (targets 1..vehicles, plus 0 and others).
    """

    def __init__(self, seed: int, vehicles: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.n = vehicles
        self.packers: dict[tuple[int, int], Encoder] = {}
        self._queue: list[tuple[bytes, int]] = []
        self.counts = {k: 0 for k, _ in MIX}
        self._kinds = [k for k, _ in MIX]
        self._p = np.array([p for _, p in MIX])
        self._classes = {name: getattr(M, f"MAVLink_{name.lower()}_message") for name in MESSAGES}

    # ---------------------------------------------------------------- values
    def _pick(self, seq):  # noqa: ANN001, ANN202
        return seq[int(self.rng.integers(len(seq)))]

    def _int(self, ftype: str) -> int:
        lo, hi = INT_RANGES[ftype]
        r = self.rng.random()
        if r < 0.25:
            return lo
        if r < 0.5:
            return hi
        if r < 0.7:
            return int(self.rng.integers(0, min(hi, 300) + 1))
        if ftype == "uint64_t":
            return int(self.rng.integers(0, 2**63))
        return int(self.rng.integers(lo, hi, endpoint=True))

    def _float(self) -> float:
        if self.rng.random() < 0.7:
            return float(self._pick(FLOATS))
        return float(self.rng.normal(0.0, 1e3))

    def _target_system(self) -> int:
        return int(self._pick((0, 255, 7, 250, *range(1, self.n + 1), *range(1, self.n + 1))))

    def _value(self, name: str, ftype: str, length: int) -> object:
        if name == "target_system":
            return self._target_system()
        if name == "target_component":
            return int(self._pick((0, 1, 1, 1, 191, 255)))
        if ftype == "char":
            if name == "param_id" and self.rng.random() < 0.8:
                return self._pick(tuple(px4.PARAMS)).encode()
            return bytes(self.rng.integers(0, 256, int(self.rng.integers(0, length + 1)),
                                           dtype=np.uint8))
        one = self._float if ftype in ("float", "double") else (lambda: self._int(ftype))
        if length:
            return [one() for _ in range(length)]
        return one()

    # ---------------------------------------------------------------- messages
    def message(self) -> mavlink.MAVLink_message:
        """One well-formed message with hostile field values."""
        name = self._pick(MESSAGES)
        cls = self._classes[name]
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
        kw = {f: self._value(f, t, lengths.get(f, 0))
              for f, t in zip(cls.fieldnames, cls.fieldtypes)}
        if name in ("COMMAND_LONG", "COMMAND_INT"):
            self._command(kw, name == "COMMAND_INT")
        elif name == "PARAM_SET":
            pname = kw["param_id"].decode(errors="replace")
            spec = px4.PARAMS.get(pname)
            if spec is not None and self.rng.random() < 0.5:
                kw["param_type"] = spec.ptype
                if spec.ptype == px4.INT32:
                    kw["param_value"] = px4.encode_param(self._pick(
                        (0, 1, 2, -1, 2**31 - 1, -2**31, 255, 1000)), px4.INT32)
        elif name == "PARAM_REQUEST_READ" and self.rng.random() < 0.5:
            kw["param_index"] = int(self._pick((-1, 0, 5, len(px4.PARAMS), 32767, -32768)))
        return cls(**kw)

    def _command(self, kw: dict, is_int: bool) -> None:
        cmd = (int(self._pick(COMMANDS)) if self.rng.random() < 0.9
               else int(self.rng.integers(0, 65536)))
        if cmd == M.MAV_CMD_INJECT_FAILURE:
            cmd = M.MAV_CMD_REQUEST_MESSAGE
        kw["command"] = cmd
        if cmd in (M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL):
            kw["param1"] = float(self._pick(STREAM_IDS))
            kw["param2"] = float(self._pick(INTERVALS_US))
        elif cmd == M.MAV_CMD_COMPONENT_ARM_DISARM and self.rng.random() < 0.8:
            kw["param1"] = float(self._pick((1.0, 1.0, 0.0)))
            kw["param2"] = float(self._pick((0.0, 21196.0)))
        elif cmd == M.MAV_CMD_NAV_TAKEOFF and self.rng.random() < 0.5:
            alt = float(self._pick((5000.0, 1e30, 500.0, 30.0, math.nan)))
            if is_int:
                kw["z"] = alt
            else:
                kw["param7"] = alt

    def _pack(self, msg: mavlink.MAVLink_message) -> bytes:
        sysid = int(self._pick((255, 255, 254, *range(1, self.n + 1))))
        compid = int(self._pick((190, 191, 0, 1)))
        key = (sysid, compid)
        enc = self.packers.get(key)
        if enc is None:
            enc = self.packers[key] = Encoder(sysid, compid)
        return enc.pack(msg)

    def sequence(self, sysid: int) -> list[mavlink.MAVLink_message]:
        """The issue-16 probe for vehicle ``sysid`` (see the module docstring)."""
        out = [M.MAVLink_param_set_message(sysid, 1, name.encode(), 1000.0, px4.REAL32)
               for name in ("MPC_TKO_SPEED", "MPC_ACC_UP_MAX", "MPC_Z_VEL_MAX_UP")]

        def cmd(c: int, *p: float) -> mavlink.MAVLink_message:
            p = (*p, *[0.0] * (7 - len(p)))
            return M.MAVLink_command_long_message(sysid, 1, c, 0, *p)

        hb = float(M.MAVLINK_MSG_ID_HEARTBEAT)
        out += [cmd(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 21196.0),
                cmd(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 5000.0),
                cmd(M.MAV_CMD_SET_MESSAGE_INTERVAL, hb, 3e9),
                cmd(M.MAV_CMD_GET_MESSAGE_INTERVAL, hb),
                M.MAVLink_timesync_message(0, 123456789)]
        return out

    def datagram(self) -> tuple[bytes, int]:
        """``(bytes, target)``: target 0 is the swarm radio port, 1..n a vehicle's autopilot
        port."""
        if self._queue:
            return self._queue.pop(0)
        kind = self._kinds[int(self.rng.choice(len(self._kinds), p=self._p))]
        self.counts[kind] += 1
        target = int(self.rng.integers(0, self.n + 1))
        if kind == "random":
            n = int(self.rng.integers(1, 301))
            return bytes(self.rng.integers(0, 256, n, dtype=np.uint8)), target
        if kind == "sequence":
            sysid = int(self.rng.integers(1, self.n + 1))
            self._queue = [(self._pack(m), sysid) for m in self.sequence(sysid)]
            return self._queue.pop(0)
        msg = self.message()
        frame = self._pack(msg)
        if kind == "valid":
            ts = getattr(msg, "target_system", None)
            if ts is not None and 1 <= ts <= self.n and self.rng.random() < 0.8:
                target = ts
            return frame, target
        if kind == "mutated":
            b = bytearray(frame)
            for _ in range(int(self.rng.integers(1, 4))):
                b[int(self.rng.integers(len(b)))] = int(self.rng.integers(256))
            return bytes(b), target
        cut = frame[:int(self.rng.integers(1, len(frame)))]
        return cut + b"\xfd" * int(self.rng.integers(0, 3)) + frame, target
