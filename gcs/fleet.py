"""The fleet model: what the ground station knows about every vehicle, built from MAVLink.

No Textual here: :class:`Fleet` is fed messages (:meth:`Fleet.handle`) and keeps one
:class:`VehicleState` per sysid, marks the ones that changed (``dirty``) so the table can update
only those rows, and sorts vehicles into health buckets. Time comes from an injectable clock
(seconds, monotonic) so that tests and snapshots are deterministic.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from mfbase.autopilots import PX4, Autopilot, of_heartbeat
from mfbase.geo import latlon_to_area

# the onboard node's protocol constants (the GCS's modules import them from here)
from onboard.node import ONBOARD_COMPID, REPERTOIRE_ID_NAME
from onboard.repfile import NO_PRIMITIVE

M = mavlink
#: Seconds of silence after which a vehicle is shown stale (dimmed), then lost.
STALE_S = 3.0
LOST_S = 10.0
TRAIL_LEN = 60
#: Sequence numbers a packet may arrive late by and still not count as lost.
SEQ_WINDOW = 64
_FULL = (1 << SEQ_WINDOW) - 1
#: Health buckets, most severe first.
BUCKETS = ("LOST", "CRIT", "WARN", "OK")

#: Table abbreviations of pymavlink's mode names (the mode column is 7 characters wide).
_SHORT_MODE = {
    "px4": {"OFFBOARD": "OFFBRD", "LOITER": "HOLD", "STABILIZED": "STAB", "RATTITUDE": "RATT",
            "FOLLOWME": "FOLLOW"},
    "ardupilot": {"STABILIZE": "STABLZ", "ALT_HOLD": "ALTHOLD", "SMART_RTL": "SRTL",
                  "GUIDED_NOGPS": "GNOGPS", "AVOID_ADSB": "AVOID", "AUTOTUNE": "ATUNE",
                  "AUTOROTATE": "AROTATE", "AUTO_RTL": "AUTORTL", "RATE_ACRO": "RACRO",
                  "FLOWHOLD": "FLOWHLD", "SYSTEMID": "SYSID"},
}
_FIX = {0: "none", 1: "none", 2: "2D", 3: "3D", 4: "DGPS", 5: "RTKf", 6: "RTK"}


def mode_label(ap: Autopilot, custom_mode: int) -> str:
    """The table's name of ``custom_mode`` on autopilot ``ap``: pymavlink's mode name
    (:mod:`mfbase.autopilots`), abbreviated to 7 characters where needed."""
    name = ap.mode_name(custom_mode)
    return _SHORT_MODE[ap.key].get(name, name)


def px4_mode_name(custom_mode: int) -> str:
    """Short name of a PX4 ``custom_mode`` (:func:`mode_label` for PX4)."""
    return mode_label(PX4, custom_mode)


_SHORT_RESULT = {"DENIED": "DENY", "TEMP_REJECTED": "BUSY", "UNSUPPORTED": "UNSUP",
                 "FAILED": "FAIL", "CANCELLED": "CANC"}


@dataclass
class AckState:
    """The acknowledgement state of the latest command sent to one vehicle.

    Attributes:
        command: short name (``ARM``, ``SEL``, ``ENG``, ...).
        state: ``pending``, ``ok``, ``rejected`` or ``timeout``.
        attempts: how many times it was sent.
        result: MAV_RESULT name of the ack, ``''`` until one arrives.
    """

    command: str
    state: str = "pending"
    attempts: int = 0
    result: str = ""

    def text(self) -> str:
        """Monochrome-safe cell text (<= 10 characters), e.g. ``SEL ok``, ``ENG ..2``,
        ``SEL no ack``, ``SEL DENY``, ``TKO BUSY`` (temporarily rejected)."""
        if self.state == "ok":
            return f"{self.command} ok"
        if self.state == "pending":
            return f"{self.command} ..{self.attempts}"
        if self.state == "timeout":
            return f"{self.command} no ack"
        return f"{self.command} {_SHORT_RESULT.get(self.result, self.result or 'rejected')}"


@dataclass
class VehicleState:
    """What is known about one vehicle. Times are clock seconds; positions are area-frame metres
    (x east, y north from the SW corner); altitude metres above home; speed m/s."""

    sysid: int
    first_heard: float
    last_heard: float
    mode: str = "?"
    autopilot: Autopilot | None = None  # from its HEARTBEAT (PX4, ArduPilot)
    armed: bool = False
    system_status: int = 0
    #: MAV_LANDED_STATE_* from EXTENDED_SYS_STATE (on the ground, taking off, in the air,
    #: landing); None until one is heard. The onboard node engages only IN_AIR.
    landed_state: int | None = None
    battery_pct: int | None = None
    voltage_v: float | None = None
    sensors_bad: int = 0
    gps_fix: int | None = None
    satellites: int | None = None
    lat_deg: float | None = None
    lon_deg: float | None = None
    x_m: float | None = None
    y_m: float | None = None
    alt_m: float | None = None
    home_amsl_m: float | None = None
    speed_mps: float | None = None
    time_boot_s: float | None = None
    onboard_last: float | None = None
    active_cell: int | None = None
    #: the repertoire its onboard node carries (NAMED_VALUE_INT ``REP_ID``); None until heard
    repertoire_id: int | None = None
    engaged: bool | None = None
    emit_xy: tuple[float, float] | None = None
    ack: AckState | None = None
    statustext: str = ""
    statustext_severity: int = 7
    trail: deque = field(default_factory=lambda: deque(maxlen=TRAIL_LEN))
    # link quality: sequence tracking of the autopilot's packets
    _seq: int | None = None
    _mask: int = 0
    _win_rx: int = 0
    _win_lost: int = 0
    loss_pct: float = 0.0

    def carries_other_repertoire(self, ours: int | None) -> bool:
        """Whether its onboard node said (``REP_ID``) it carries a repertoire other than
        ``ours`` (the ground station's id; None: no repertoire here, nothing to compare)."""
        return None not in (self.repertoire_id, ours) and self.repertoire_id != ours

    def age(self, now: float) -> float:
        """Seconds since its autopilot was last heard (on any link)."""
        return now - self.last_heard

    def health(self, now: float) -> str:
        """Health bucket: ``LOST`` (silent > LOST_S), ``CRIT``, ``WARN`` or ``OK``."""
        return self.health_reason(now)[0]

    def health_reason(self, now: float) -> tuple[str, str]:
        """(bucket, the reason in a few words)."""
        age = self.age(now)
        if age > LOST_S:
            return "LOST", f"silent {age:.0f}s"
        if self.system_status >= M.MAV_STATE_CRITICAL:
            return "CRIT", "state " + {M.MAV_STATE_CRITICAL: "critical",
                                       M.MAV_STATE_EMERGENCY: "emergency"}.get(
                self.system_status, "failsafe")
        if self.battery_pct is not None and self.battery_pct < 10:
            return "CRIT", f"battery {self.battery_pct}%"
        if self.sensors_bad & M.MAV_SYS_STATUS_SENSOR_GPS or (self.gps_fix is not None
                                                             and self.gps_fix < 2):
            return "CRIT", "no GPS"
        if self.sensors_bad:
            return "CRIT", "sensor fault"
        if age > STALE_S:
            return "WARN", f"stale {age:.0f}s"
        if self.battery_pct is not None and self.battery_pct < 25:
            return "WARN", f"battery {self.battery_pct}%"
        if self.gps_fix is not None and self.gps_fix < 3:
            return "WARN", "2D fix"
        if self.loss_pct > 20:
            return "WARN", f"loss {self.loss_pct:.0f}%"
        return "OK", ""


class Fleet:
    """All vehicles heard, by sysid.

    Args:
        origin: (lat0, lon0) [deg] of the area's SW corner, to convert positions to the area frame.
        clock: monotonic seconds (injectable for deterministic tests).
    """

    def __init__(self, origin: tuple[float, float] = (0.0, 0.0),
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.origin = origin
        self.clock = clock
        self.vehicles: dict[int, VehicleState] = {}
        self.dirty: set[int] = set()
        self.new: list[int] = []
        self.rss_count = 0
        self.on_ack: Callable[[int, int, Any], None] | None = None
        self.on_statustext: Callable[[int, int, int, str], None] | None = None
        #: called with (sysid, x east [m], y north [m]) for every EMIT prediction heard
        self.on_emit: Callable[[int, float, float], None] | None = None
        self._win_start = clock()

    # ------------------------------------------------------------------ access
    def __len__(self) -> int:
        return len(self.vehicles)

    def __contains__(self, sysid: object) -> bool:
        return sysid in self.vehicles

    def get(self, sysid: int) -> VehicleState | None:
        return self.vehicles.get(sysid)

    def sysids(self) -> list[int]:
        """Known sysids, ascending."""
        return sorted(self.vehicles)

    def alive(self, now: float | None = None) -> list[VehicleState]:
        """Vehicles heard within LOST_S."""
        now = self.clock() if now is None else now
        return [v for v in self.vehicles.values() if v.age(now) <= LOST_S]

    def buckets(self, now: float | None = None) -> dict[str, list[int]]:
        """Health bucket -> sysids (every bucket present, possibly empty)."""
        now = self.clock() if now is None else now
        out: dict[str, list[int]] = {b: [] for b in BUCKETS}
        for s in self.sysids():
            out[self.vehicles[s].health(now)].append(s)
        return out

    def take_dirty(self) -> set[int]:
        """The sysids changed since the last call (and forget them)."""
        d = self.dirty
        self.dirty = set()
        return d

    def take_new(self) -> list[int]:
        """Sysids heard for the first time since the last call."""
        n = self.new
        self.new = []
        return n

    # ------------------------------------------------------------------ ingest
    def _vehicle(self, sysid: int, now: float) -> VehicleState:
        v = self.vehicles.get(sysid)
        if v is None:
            v = VehicleState(sysid, now, now)
            self.vehicles[sysid] = v
            self.new.append(sysid)
        return v

    def handle(self, msg: mavlink.MAVLink_message, now: float | None = None) -> None:
        """Update the model from one received message."""
        sysid = msg.get_srcSystem()
        if not 1 <= sysid <= 250:
            return
        now = self.clock() if now is None else now
        compid = msg.get_srcComponent()
        t = msg.get_type()
        if t == "BAD_DATA":
            return
        v = self._vehicle(sysid, now)
        self.dirty.add(sysid)
        if compid == ONBOARD_COMPID:  # the companion computer is not the vehicle's autopilot
            self._onboard(v, msg, t, now)
            return
        v.last_heard = now
        fn = getattr(self, "_on_" + t, None)
        if fn is not None:
            fn(v, msg)

    def track_seq(self, sysid: int, compid: int, seq: int, msgid: int) -> None:
        """Count packets and sequence gaps of each autopilot (every link's ``on_frame``
        callback). The same packet may arrive twice (relayed over the swarm network) and the two
        links may reorder packets, so a sequence number counts as lost only once it falls out of
        a window of the last :data:`SEQ_WINDOW` numbers without having been seen."""
        if compid != M.MAV_COMP_ID_AUTOPILOT1:
            return
        v = self.vehicles.get(sysid)
        if v is None:
            return
        if v._seq is None:
            v._seq, v._mask = seq, _FULL
            v._win_rx += 1
            return
        d = (seq - v._seq) & 0xFF
        if d == 0:
            return  # a copy of the newest
        if d < 128:  # ahead: slide the window by d
            n_out = min(d, SEQ_WINDOW)
            leaving = v._mask >> (SEQ_WINDOW - n_out)
            v._win_lost += n_out - bin(leaving).count("1") + max(0, d - SEQ_WINDOW)
            v._mask = ((v._mask << d) | 1) & _FULL
            v._seq = seq
            v._win_rx += 1
            return
        back = 256 - d  # behind: a late packet inside the window, or a copy
        if back < SEQ_WINDOW and not (v._mask >> back) & 1:
            v._mask |= 1 << back
            v._win_rx += 1

    def roll_link_window(self, now: float | None = None) -> None:
        """Turn the packets counted since the last call into each vehicle's ``loss_pct``
        (call every few seconds)."""
        for v in self.vehicles.values():
            total = v._win_rx + v._win_lost
            if total:
                v.loss_pct = 100.0 * v._win_lost / total
                self.dirty.add(v.sysid)
            v._win_rx = v._win_lost = 0

    def _onboard(self, v: VehicleState, msg: Any, t: str, now: float) -> None:
        v.onboard_last = now
        if t == "HEARTBEAT":
            cm = int(msg.custom_mode)
            v.active_cell = None if cm == NO_PRIMITIVE else cm
        elif t == "COMMAND_ACK":
            if self.on_ack is not None:
                self.on_ack(v.sysid, ONBOARD_COMPID, msg)
        elif t == "NAMED_VALUE_INT" and char_field(msg.name) == REPERTOIRE_ID_NAME:
            if v.repertoire_id != int(msg.value):
                v.repertoire_id = int(msg.value)
                self.dirty.add(v.sysid)
        elif t == "DEBUG_VECT":
            name = char_field(msg.name)
            if name == "EMIT" and math.isfinite(msg.x) and math.isfinite(msg.y):
                # x = north, y = east (area frame) -> (east, north)
                v.emit_xy = (float(msg.y), float(msg.x))
                if self.on_emit is not None:
                    self.on_emit(v.sysid, *v.emit_xy)
            elif name == "RSS":
                self.rss_count += 1
        elif t == "STATUSTEXT":
            self._on_STATUSTEXT(v, msg, ONBOARD_COMPID)

    # message handlers (autopilot)
    def _on_HEARTBEAT(self, v: VehicleState, msg: Any) -> None:
        if msg.type in (M.MAV_TYPE_GCS, M.MAV_TYPE_ONBOARD_CONTROLLER):
            return
        v.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
        v.system_status = int(msg.system_status)
        ap = of_heartbeat(msg)
        if ap is not None:
            v.autopilot = ap
            v.mode = mode_label(ap, int(msg.custom_mode))
        else:
            v.mode = f"cm{int(msg.custom_mode)}"

    def _on_SYS_STATUS(self, v: VehicleState, msg: Any) -> None:
        if msg.battery_remaining >= 0:
            v.battery_pct = int(msg.battery_remaining)
        if msg.voltage_battery != 0xFFFF:
            v.voltage_v = msg.voltage_battery / 1000.0
        enabled = msg.onboard_control_sensors_enabled
        v.sensors_bad = int(enabled & ~msg.onboard_control_sensors_health) & (
            M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
            | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)

    def _on_EXTENDED_SYS_STATE(self, v: VehicleState, msg: Any) -> None:
        v.landed_state = int(msg.landed_state)

    def _on_GPS_RAW_INT(self, v: VehicleState, msg: Any) -> None:
        v.gps_fix = int(msg.fix_type)
        v.satellites = int(msg.satellites_visible) if msg.satellites_visible != 255 else None

    def _on_GLOBAL_POSITION_INT(self, v: VehicleState, msg: Any) -> None:
        lat, lon = msg.lat * 1e-7, msg.lon * 1e-7
        v.lat_deg, v.lon_deg = lat, lon
        x, y = latlon_to_area(lat, lon, self.origin[0], self.origin[1])
        v.x_m, v.y_m = x, y
        v.alt_m = msg.relative_alt / 1000.0
        v.home_amsl_m = (msg.alt - msg.relative_alt) / 1000.0
        v.speed_mps = math.hypot(msg.vx, msg.vy) / 100.0
        v.time_boot_s = msg.time_boot_ms / 1000.0
        if not v.trail or math.hypot(v.trail[-1][0] - x, v.trail[-1][1] - y) > 2.0:
            v.trail.append((x, y))

    def _on_COMMAND_ACK(self, v: VehicleState, msg: Any) -> None:
        if self.on_ack is not None:
            self.on_ack(v.sysid, msg.get_srcComponent(), msg)

    def _on_STATUSTEXT(self, v: VehicleState, msg: Any, compid: int | None = None) -> None:
        text = char_field(msg.text)
        v.statustext = text
        v.statustext_severity = int(msg.severity)
        if self.on_statustext is not None:
            self.on_statustext(v.sysid, msg.get_srcComponent() if compid is None else compid,
                               int(msg.severity), text)

    def set_ack(self, sysids: Iterable[int], ack_for: Callable[[int], AckState | None]) -> None:
        """Set each vehicle's displayed ack state (from a command sweep)."""
        for s in sysids:
            v = self.vehicles.get(s)
            if v is not None:
                v.ack = ack_for(s)
                self.dirty.add(s)


def char_field(raw: Any) -> str:
    """A MAVLink char[] field as text: pymavlink gives str or bytes, NUL-padded."""
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", errors="replace")
    return str(raw).split("\x00", 1)[0]
