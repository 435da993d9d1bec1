"""One simulated vehicle (PX4 or ArduPilot Copter): its modes, commands, parameters, mission and
telemetry.

The vehicle's kinematic state lives in the swarm-wide arrays of :class:`sim.mavsim.world.World`
(row ``idx``), so that the physics step is vectorised over all vehicles. This class decides the
velocity setpoints (horizontal in the area frame, vertical climb rate) each physics tick and speaks
MAVLink on the vehicle's autopilot port. What differs between PX4 and ArduPilot (mode numbers,
parameter names and units, preconditions, failsafes) comes from its personality
(:mod:`sim.mavsim.personality`); commands are dispatched through :data:`_COMMANDS`.

Frames: area frame x east / y north [m] from the SW corner; LOCAL_NED has its origin at the
vehicle's home (its start point on the ground), x north, y east, z down, as PX4's EKF origin.

Layout: this module holds the vehicle's state, sending, faults and the message dispatch
(:data:`_HANDLERS`); :class:`Vehicle` is assembled from one mixin per concern, each in a private
module of at most 350 lines (issue 14): ``_vehicle_flight`` (modes, per-tick setpoints,
failsafes), ``_vehicle_commands`` (MAV_CMD handlers and :data:`_COMMANDS`), ``_vehicle_setpoints``
(SET_POSITION_TARGET_*), ``_vehicle_services`` (parameter and mission protocols, TIMESYNC),
``_vehicle_telemetry`` (the ``msg_*`` builders and :data:`STREAMS`); ``_vehicle_common`` holds
the names they share. The names other modules used from here are re-exported.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink

from mfbase.geo import area_to_latlon
from mfbase.mavlink import Encoder

from ._vehicle_commands import _COMMANDS as _COMMANDS
from ._vehicle_commands import FORCE_MAGIC as FORCE_MAGIC
from ._vehicle_commands import MAX_HEARTBEAT_INTERVAL_S as MAX_HEARTBEAT_INTERVAL_S
from ._vehicle_commands import MAX_INTERVAL_S as MAX_INTERVAL_S
from ._vehicle_commands import CommandMixin
from ._vehicle_common import INF, Addr, M
from ._vehicle_flight import FlightMixin
from ._vehicle_services import UPLOAD_RETRIES as UPLOAD_RETRIES
from ._vehicle_services import UPLOAD_RETRY_S as UPLOAD_RETRY_S
from ._vehicle_services import ServicesMixin
from ._vehicle_setpoints import SetpointMixin
from ._vehicle_telemetry import _BUILDERS as _BUILDERS
from ._vehicle_telemetry import LANDED_STATES as LANDED_STATES
from ._vehicle_telemetry import STREAMS as STREAMS
from ._vehicle_telemetry import TelemetryMixin
from .personality import SIM_PX4, SimAutopilot

if TYPE_CHECKING:
    from .world import World

#: Clients remembered as telemetry destinations (the oldest is dropped beyond).
MAX_PEERS = 16


class Vehicle(FlightMixin, CommandMixin, SetpointMixin, ServicesMixin, TelemetryMixin):
    """A simulated multicopter with sysid ``idx + 1``, compid 1 (autopilot), that behaves as
    ``personality`` (PX4 by default)."""

    def __init__(self, world: World, idx: int, personality: SimAutopilot = SIM_PX4) -> None:
        self.w = world
        self.idx = idx
        self.sysid = idx + 1
        self.enc = Encoder(self.sysid, M.MAV_COMP_ID_AUTOPILOT1, world.cfg.signing_key)
        self.transport: Any = None  # the autopilot port's socket (mfbase.mavlink.DatagramSocket)
        self.peers: dict[Addr, float] = {}
        self.dests: list[Addr] = list(world.gcs)
        self.ap = personality
        self.ardu = personality.key == "ardupilot"  # ArduPilot Copter (else PX4)
        self.params: dict[str, float | int] = {}
        self.param_types: dict[str, int] = {}
        self.param_ranges: dict[str, tuple[float, float]] = {}
        for name, (default, ptype, rng) in personality.defaults(world.cfg.scenario,
                                                                 self.sysid).items():
            self.params[name] = default
            self.param_types[name] = ptype
            self.param_ranges[name] = rng
        self.param_names = list(self.params)
        self._quantities: dict[str, float] = {}
        self._refresh_quantities()
        # state: the reported mode (HEARTBEAT custom_mode) and the behaviour flown
        self.armed = False
        self.mode = personality.mode_for("hold") if personality.key == "px4" else \
            personality.ap.custom_mode("STABILIZE")  # what each autopilot boots in
        self.kind = personality.kind_of(self.mode) or "hold"
        self.gcs_heard = -INF  # last HEARTBEAT of the ground station (ArduPilot's FS_GCS)
        self.gcs_heard_wall = -INF
        self.gcs_failsafe = False
        self.dead = False
        self.gps_ok = True
        self.gps_restore_t = INF
        self.link_down_until = -INF
        self.radio_down_until = -INF
        self.battery = 1.0
        self.battery_before_fault: float | None = None
        self.bat_warned = 0  # 0 none, 1 low, 2 critical, 3 emergency
        self.home = (float(world.pos[idx, 0]), float(world.pos[idx, 1]))
        self.yaw = 0.0
        self.yaw_target: float | None = None
        self.landed_since = 0.0
        self.landed_state = "ground"
        self.was_airborne = False
        self.touchdown = False
        # auto-mode targets (area frame x, y [m]; h [m] above home)
        self.hold_xy: tuple[float, float] | None = None
        self.hold_h = 0.0
        self.takeoff_h = 0.0
        self.rtl_phase = 0
        self.cruise = self.q("cruise")
        # offboard setpoint
        self.sp_t = -INF
        self.sp_mask = 0xFFFF
        self.sp_frame = M.MAV_FRAME_LOCAL_NED
        self.sp_xy: tuple[float, float] | None = None  # area-frame position target
        self.sp_vxy: tuple[float, float] = (0.0, 0.0)  # area-frame velocity (east, north)
        self.sp_h: float | None = None
        self.sp_vz: float = 0.0  # climb rate (up) [m/s]
        self.sp_yaw: float | None = None
        self.sp_lapsed = True  # the last setpoint is older than the autopilot's timeout
        # telemetry schedule: msgid -> interval [s] (<= 0: off); generation per stream
        self.intervals: dict[int, float] = {}
        self.gen: dict[int, int] = {}
        # mission
        self.mission: list[Any] = []
        self.mission_cur = 0
        self.upload: dict[str, Any] | None = None

    # ------------------------------------------------------------------ sending
    def refresh_dests(self) -> None:
        """Recompute where telemetry goes: every --gcs endpoint and every peer."""
        d = list(self.w.gcs)
        for a in self.peers:
            if a not in d:
                d.append(a)
        self.dests = d

    def link_up(self, t: float) -> bool:
        return t >= self.link_down_until and not self.dead

    def send(self, msg: mavlink.MAVLink_message, addr: Addr | None = None) -> None:
        """Pack ``msg`` and send it to ``addr`` (a reply) or to every destination."""
        if self.transport is None or not self.link_up(self.w.sim_t):
            return
        enc = self.enc
        n_clamped = len(enc.clamped)
        buf = enc.pack(msg)
        if len(enc.clamped) != n_clamped:  # first time a field of this kind had to be clipped
            self.w.log(f"vehicle {self.sysid}: {msg.get_type()}: out-of-range fields clipped "
                       f"to their wire type ({', '.join(enc.clamped)})")
        st = self.w.tx
        if addr is not None:
            self.transport.sendto(buf, addr)
            st[0] += 1
        else:
            for a in self.dests:
                self.transport.sendto(buf, a)
            st[0] += len(self.dests)
        st[1] += len(buf)

    def send_raw(self, buf: bytes, addr: Addr) -> None:
        """Send packed bytes to ``addr`` whatever the link state (the lockstep ticks: the
        simulator's clock, not the vehicle's data link)."""
        if self.transport is not None:
            self.transport.sendto(buf, addr)
            self.w.tx[0] += 1
            self.w.tx[1] += len(buf)

    def statustext(self, severity: int, text: str) -> None:
        """Send a STATUSTEXT to all destinations (and note it in the simulator's log)."""
        self.send(M.MAVLink_statustext_message(severity, text[:50].encode()))
        self.w.log(f"vehicle {self.sysid}: {text}")

    def q(self, name: str) -> float:
        """A parameter-derived quantity in SI units (:meth:`SimAutopilot.q`), cached: the
        physics reads several per vehicle and tick, the parameters change only by PARAM_SET."""
        return self._quantities[name]

    def _refresh_quantities(self) -> None:
        self._quantities = {name: self.ap.q(self.params, name) for name in self.ap.quantities}
        self._battery_events = self.ap.battery_events(self.params)

    # ------------------------------------------------------------------ geometry
    @property
    def x(self) -> float:
        return float(self.w.pos[self.idx, 0])

    @property
    def y(self) -> float:
        return float(self.w.pos[self.idx, 1])

    @property
    def h(self) -> float:
        return float(self.w.alt[self.idx])

    def latlon(self) -> tuple[float, float]:
        a = self.w.cfg.scenario.area
        return area_to_latlon(self.x, self.y, a.origin_lat_deg, a.origin_lon_deg)

    def airborne(self) -> bool:
        return self.w.alt[self.idx] > 0.0

    # ------------------------------------------------------------------ faults
    def inject(self, kind: str, value: float, t: float) -> None:
        """Apply a fault (see :class:`sim.mavsim.config.FaultSpec`)."""
        if kind == "kill":
            self.statustext(M.MAV_SEVERITY_EMERGENCY, "Fault injected: vehicle killed")
            self.dead = True
            self.armed = False
        elif kind == "gps":
            self.gps_ok = False
            self.gps_restore_t = t + value if value > 0 else INF
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Fault injected: GPS lost")
            if self.airborne() and self.armed and self.kind != "land":
                self.enter("land", t)
                self.statustext(M.MAV_SEVERITY_CRITICAL, "Failsafe: no global position, landing")
        elif kind == "gps_ok":
            self.gps_ok = True
            self.gps_restore_t = INF
        elif kind == "battery":
            if self.battery_before_fault is None:
                self.battery_before_fault = self.battery
            self.battery = min(self.battery, value)
        elif kind == "battery_ok":
            if self.battery_before_fault is not None:
                self.battery = self.battery_before_fault
                self.battery_before_fault = None
                self.bat_warned = 0
        elif kind == "link":
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Fault injected: data link lost")
            self.link_down_until = t + value if value > 0 else INF
        elif kind == "link_ok":
            self.link_down_until = -INF
        elif kind == "radio":
            self.radio_down_until = t + value if value > 0 else INF
            self.w.log(f"vehicle {self.sysid}: fault injected: swarm radio link lost")
        elif kind == "radio_ok":
            self.radio_down_until = -INF

    # ------------------------------------------------------------------ receiving
    def handle(self, msg: mavlink.MAVLink_message, frame: bytes, addr: Addr, t: float) -> None:
        """React to one valid message that arrived on the autopilot port from ``addr``."""
        if addr not in self.peers:
            if len(self.peers) >= MAX_PEERS:
                self.peers.pop(next(iter(self.peers)))
            self.peers[addr] = t
            self.refresh_dests()
        else:
            self.peers[addr] = t
        tsys = getattr(msg, "target_system", None)
        tcomp = getattr(msg, "target_component", None)
        for_us = (tsys in (None, 0, self.sysid)) and (tcomp in (None, 0, 1))
        if tsys is None or tsys == 0 or not for_us:
            self._forward(frame, addr)
        if not for_us:
            return
        name = msg.get_type()
        fn = _HANDLERS.get(name)
        if fn is not None:
            fn(self, msg, addr, t)

    def _forward(self, frame: bytes, src: Addr) -> None:
        """Route a message to the vehicle's other links (PX4 MAVLink forwarding)."""
        if len(self.dests) < 2 or self.transport is None:
            return
        for a in self.dests:
            if a != src:
                self.transport.sendto(frame, a)
                self.w.tx[0] += 1

    def on_heartbeat(self, msg: Any, addr: Addr, t: float) -> None:
        """A ground station's HEARTBEAT (sysid SYSID_MYGCS): ArduPilot's FS_GCS watches it."""
        if self.ardu and msg.get_srcSystem() == int(self.params["SYSID_MYGCS"]):
            self.gcs_heard = t
            self.gcs_heard_wall = time.monotonic()


#: message type -> handler(vehicle, message, sender, t), across the mixins.
_HANDLERS = {
    "HEARTBEAT": Vehicle.on_heartbeat,
    "COMMAND_LONG": Vehicle.on_command,
    "COMMAND_INT": Vehicle.on_command,
    "SET_POSITION_TARGET_LOCAL_NED": Vehicle.on_set_position_target,
    "SET_POSITION_TARGET_GLOBAL_INT": Vehicle.on_set_position_target_global,
    "SET_MODE": Vehicle.on_set_mode,
    "PARAM_REQUEST_LIST": Vehicle.on_param_request_list,
    "PARAM_REQUEST_READ": Vehicle.on_param_request_read,
    "PARAM_SET": Vehicle.on_param_set,
    "MISSION_REQUEST_LIST": Vehicle.on_mission_request_list,
    "MISSION_REQUEST_INT": Vehicle.on_mission_request,
    "MISSION_REQUEST": Vehicle.on_mission_request,
    "MISSION_COUNT": Vehicle.on_mission_count,
    "MISSION_ITEM_INT": Vehicle.on_mission_item,
    "MISSION_ITEM": Vehicle.on_mission_item,
    "MISSION_CLEAR_ALL": Vehicle.on_mission_clear_all,
    "MISSION_SET_CURRENT": Vehicle.on_mission_set_current,
    "TIMESYNC": Vehicle.on_timesync,
}
