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
"""

from __future__ import annotations

import asyncio
import math
import time
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink

from mfbase.geo import area_to_latlon, latlon_to_area
from mfbase.mavlink import Encoder

from . import ardupilot
from .params import decode_param, encode_param
from .personality import SIM_PX4, SimAutopilot
from .px4 import SENSORS

if TYPE_CHECKING:
    from .world import World

Addr = tuple[str, int]
M = mavlink
INF = float("inf")
MAX_PEERS = 16
UPLOAD_RETRY_S = 0.5  # wall seconds before a mission item is asked for again
UPLOAD_RETRIES = 5
#: Longest stream interval SET_MESSAGE_INTERVAL accepts [s]; longer is DENIED (use -1: off).
MAX_INTERVAL_S = 60.0
#: HEARTBEAT cannot be slowed below 1 Hz nor turned off: it is how every client sees the link.
MAX_HEARTBEAT_INTERVAL_S = 1.0

# Mask bits of SET_POSITION_TARGET_*.type_mask
_IGN_X, _IGN_Y, _IGN_Z = (M.POSITION_TARGET_TYPEMASK_X_IGNORE, M.POSITION_TARGET_TYPEMASK_Y_IGNORE,
                          M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_IGN_VX, _IGN_VY, _IGN_VZ = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE,
                             M.POSITION_TARGET_TYPEMASK_VY_IGNORE,
                             M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_IGN_YAW, _IGN_YAW_RATE = (M.POSITION_TARGET_TYPEMASK_YAW_IGNORE,
                           M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces (PX4 both ways, ArduPilot's disarm).
FORCE_MAGIC = 21196

LANDED_STATES = {"ground": M.MAV_LANDED_STATE_ON_GROUND, "air": M.MAV_LANDED_STATE_IN_AIR,
                 "takeoff": M.MAV_LANDED_STATE_TAKEOFF, "landing": M.MAV_LANDED_STATE_LANDING}


def _finite(x: float) -> bool:
    return x is not None and math.isfinite(x)


class Vehicle:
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

    # ------------------------------------------------------------------ modes
    def set_mode(self, mode: int, t: float, kind: str | None = None) -> None:
        """Enter ``mode`` (a HEARTBEAT custom_mode) flying behaviour ``kind`` (default: the
        mode's) and initialise its targets."""
        kind = kind or self.ap.kind_of(mode) or "hold"
        if mode == self.mode and kind == self.kind and kind != "hold":
            return
        self.mode = mode
        self.kind = kind
        if kind != "companion":
            self.yaw_target = None
        if kind in ("hold", "manual"):
            self.hold_xy = None
            self.hold_h = self.h
        elif kind == "land":
            self.hold_xy = None
        elif kind == "rtl":
            self.rtl_phase = 0
        elif kind == "mission":
            self.mission_cur = min(self.mission_cur, max(len(self.mission) - 1, 0))
        elif kind == "companion" and self.ardu:
            # GUIDED starts by holding where it is, until a setpoint comes
            self.sp_t = -INF
            self.sp_xy = None
            self.sp_lapsed = True
            self.hold_xy = None
            self.hold_h = self.h

    def enter(self, kind: str, t: float) -> None:
        """Enter the mode the autopilot uses by itself for behaviour ``kind``."""
        self.set_mode(self.ap.mode_for(kind), t, kind)

    def update(self, t: float, dt: float) -> None:
        """Choose this tick's setpoints (writes the world's ``vsp``/``wsp`` rows)."""
        w = self.w
        i = self.idx
        if self.gps_restore_t <= t:
            self.gps_ok = True
            self.gps_restore_t = INF
            self.statustext(M.MAV_SEVERITY_INFO, "GPS regained")
        if self.dead or (not self.armed and w.alt[i] > 0.0):
            w.vsp[i, 0] = w.vsp[i, 1] = 0.0
            w.wsp[i] = -50.0  # free fall (motors off)
            w.acc_dn[i] = 9.81
            return
        qs = self._quantities
        w.acc_dn[i] = qs["acc_dn"]
        w.acc_up[i] = qs["acc_up"]
        self._battery(t, dt)
        if self.ardu:
            self._gcs_failsafe(t)
        h = float(w.alt[i])
        landed = h <= 0.0
        if not self.armed:
            w.vsp[i, 0] = w.vsp[i, 1] = 0.0
            w.wsp[i] = 0.0
            self.landed_state = "ground"
            return
        if landed:
            if self.was_airborne:
                self.was_airborne = False
                self.landed_since = t
                self.touchdown = True
                self.statustext(M.MAV_SEVERITY_INFO, "Landing detected")
            self.landed_state = "ground"
            disarm_s = qs["disarm_land_s"]  # <= 0: no auto-disarm
            if self.touchdown and disarm_s > 0 and t - self.landed_since >= disarm_s:
                self.touchdown = False
                self.armed = False
                self.statustext(M.MAV_SEVERITY_INFO, "Disarmed by auto disarm on land")
                return
        else:
            self.was_airborne = True
            self.touchdown = False
        kind = self.kind
        vx = vy = 0.0
        wz = 0.0
        zup = qs["z_up"]
        zdn = qs["z_dn"]
        stale = kind == "companion" and t - self.sp_t > qs["sp_timeout"]
        if stale and not self.ardu:
            self.enter("hold", t)
            self.statustext(M.MAV_SEVERITY_WARNING,
                            "Failsafe: offboard signal lost, holding position")
            return self.update(t, 0.0)
        if stale and self.sp_xy is not None and self.sp_mask & _IGN_VX and self.sp_mask & _IGN_VY:
            stale = False  # ArduPilot GUIDED: a position target does not lapse
        if stale and not self.sp_lapsed:  # ArduPilot GUIDED: the vehicle stops where it is
            self.sp_lapsed = True
            self.hold_xy = None
            self.hold_h = h
        elif not stale:
            self.sp_lapsed = False
        if kind == "companion" and not stale:
            if self.sp_xy is not None:
                vx, vy = self._goto(self.sp_xy, qs["xy_vel_max"])
                vx += self.sp_vxy[0] if not self.sp_mask & _IGN_VX else 0.0
                vy += self.sp_vxy[1] if not self.sp_mask & _IGN_VY else 0.0
            else:
                vx, vy = self.sp_vxy
            if self.sp_h is not None:
                wz = _clip(1.0 * (self.sp_h - h), -zdn, zup) + (
                    self.sp_vz if not self.sp_mask & _IGN_VZ else 0.0)
            else:
                wz = self.sp_vz
            if self.sp_yaw is not None:
                self.yaw_target = self.sp_yaw
        elif kind == "takeoff":
            wz = min(qs["tko_speed"], zup, max(0.3, 1.0 * (self.takeoff_h - h)))
            if h >= self.takeoff_h - 0.05:
                if not self.ardu:
                    self.enter("hold", t)
                    self.statustext(M.MAV_SEVERITY_INFO, "Takeoff complete, holding")
                else:  # ArduCopter: the takeoff ends in GUIDED, holding
                    self.set_mode(self.mode, t, "companion")
                self.hold_xy = (self.x, self.y)
                self.hold_h = self.takeoff_h
        elif kind == "land":
            vx, vy = self._brake_and_hold()
            wz = -qs["land_speed"] if h > 0 else 0.0
        elif kind == "rtl":
            vx, vy, wz = self._rtl(t, h, zup, zdn)
        elif kind == "mission":
            vx, vy, wz = self._mission(t, h, zup, zdn)
        else:  # hold, the manual modes (no sticks: hold) and a lapsed GUIDED setpoint
            vx, vy = self._brake_and_hold()
            wz = _clip(1.0 * (self.hold_h - h), -zdn, zup) if not landed or self.hold_h > 0 else 0
        if landed and wz <= 0.0:
            vx = vy = 0.0
            w.vel[i, 0] = w.vel[i, 1] = 0.0
            self.landed_state = "ground"
        elif self.kind == "takeoff":
            self.landed_state = "takeoff"
        elif self.kind == "land" or (self.kind == "rtl" and self.rtl_phase == 2):
            self.landed_state = "landing"
        else:
            self.landed_state = "air"
        w.vsp[i, 0] = vx
        w.vsp[i, 1] = vy
        w.wsp[i] = _clip(wz, -zdn, zup)
        # yaw: toward the target at <= 90 deg/s, else along the velocity when moving
        if (self.yaw_target is None and kind in ("takeoff", "land", "rtl", "mission")
                and math.hypot(w.vel[i, 0], w.vel[i, 1]) > 1.0):
            target = math.atan2(w.vel[i, 0], w.vel[i, 1])
        else:
            target = self.yaw_target if self.yaw_target is not None else self.yaw
        err = (target - self.yaw + math.pi) % (2 * math.pi) - math.pi
        step = math.pi / 2 * dt
        self.yaw = _wrap(self.yaw + _clip(err, -step, step))

    def _brake_and_hold(self) -> tuple[float, float]:
        """Brake (zero velocity setpoint) until slow, then hold that point."""
        if self.hold_xy is None:
            if math.hypot(self.w.vel[self.idx, 0], self.w.vel[self.idx, 1]) < 0.2:
                self.hold_xy = (self.x, self.y)
            return 0.0, 0.0
        return self._goto(self.hold_xy, self.cruise)

    def _goto(self, target: tuple[float, float], vmax: float) -> tuple[float, float]:
        """Area-frame velocity setpoint toward ``target`` that can brake in time (a_max)."""
        dx = target[0] - self.x
        dy = target[1] - self.y
        d = math.hypot(dx, dy)
        if d < 1e-3:
            return 0.0, 0.0
        a = min(self.q("acc_hor"), self.w.cfg.scenario.vehicle.max_accel_mps2)
        s = min(vmax, math.sqrt(2.0 * a * d) * 0.8, 1.0 * d)
        return dx / d * s, dy / d * s

    def _rtl(self, t: float, h: float, zup: float, zdn: float) -> tuple[float, float, float]:
        ret_h = max(self.q("rtl_alt"), 0.0)
        if self.rtl_phase == 0:  # climb to the return altitude
            self.hold_h = max(h, ret_h)
            if h >= self.hold_h - 0.5:
                self.rtl_phase = 1
            return 0.0, 0.0, _clip(self.hold_h - h, -zdn, zup)
        if self.rtl_phase == 1:  # fly home
            vx, vy = self._goto(self.home, self.cruise)
            if math.hypot(self.home[0] - self.x, self.home[1] - self.y) < 1.0:
                self.rtl_phase = 2
            return vx, vy, _clip(self.hold_h - h, -zdn, zup)
        vx, vy = self._goto(self.home, self.cruise)
        return vx, vy, -self.q("land_speed") if h > 0 else 0.0

    def _mission(self, t: float, h: float, zup: float, zdn: float) -> tuple[float, float, float]:
        """Fly the uploaded mission: waypoints, takeoff, land, return; others are skipped."""
        while self.mission_cur < len(self.mission):
            it = self.mission[self.mission_cur]
            if it.command in (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF,
                              M.MAV_CMD_NAV_LOITER_UNLIM, M.MAV_CMD_NAV_LAND,
                              M.MAV_CMD_NAV_RETURN_TO_LAUNCH):
                break
            self.mission_cur += 1
        if self.mission_cur >= len(self.mission):
            self.enter("hold", t)
            self.statustext(M.MAV_SEVERITY_INFO, "Mission finished, loitering")
            return 0.0, 0.0, 0.0
        it = self.mission[self.mission_cur]
        if it.command == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.enter("rtl", t)
            return 0.0, 0.0, 0.0
        tx, ty, th = self._item_target(it, h)
        if it.command == M.MAV_CMD_NAV_TAKEOFF:
            tx, ty = self.x, self.y
        if it.command == M.MAV_CMD_NAV_LAND:
            vx, vy = self._goto((tx, ty), self.cruise)
            if math.hypot(tx - self.x, ty - self.y) < 0.5:
                self.enter("land", t)
                self.hold_xy = (tx, ty)
            return vx, vy, 0.0
        vx, vy = self._goto((tx, ty), self.cruise)
        wz = _clip(th - h, -zdn, zup)
        rad = max(self.q("acc_rad"), 0.5)
        if (math.hypot(tx - self.x, ty - self.y) < rad and abs(th - h) < 0.5
                and it.command != M.MAV_CMD_NAV_LOITER_UNLIM):
            self.mission_cur += 1
            self.send(M.MAVLink_mission_current_message(self.mission_cur, len(self.mission)))
        return vx, vy, wz

    def _item_target(self, it: Any, h: float) -> tuple[float, float, float]:
        a = self.w.cfg.scenario.area
        if it.frame in (M.MAV_FRAME_LOCAL_NED,):
            return self.home[0] + it.y, self.home[1] + it.x, -it.z
        lat, lon = it.x, it.y
        if isinstance(lat, int):
            lat, lon = lat * 1e-7, lon * 1e-7
        if lat == 0 and lon == 0:
            x, y = self.x, self.y
        else:
            x, y = latlon_to_area(lat, lon, a.origin_lat_deg, a.origin_lon_deg)
        if it.frame in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT):
            th = it.z - a.origin_alt_m
        else:
            th = it.z
        if not _finite(th):
            th = h
        return x, y, th

    def _battery(self, t: float, dt: float) -> None:
        if dt > 0 and self.armed:
            drain = 1.0 if self.w.alt[self.idx] > 0 else 0.05
            self.battery = max(0.0, self.battery - drain * dt / self.w.cfg.battery_s)
        for level, threshold, action, severity, text in self._battery_events:
            if self.battery <= threshold and self.bat_warned < level:
                self.bat_warned = level
                self.statustext(severity, text)
                if action is not None and self.airborne() and self.kind != "land" and not (
                        action == "rtl" and self.kind == "rtl"):
                    self.enter(action, t)
                break

    def _gcs_failsafe(self, t: float) -> None:
        """ArduCopter's FS_GCS_ENABLE: once a ground station (sysid SYSID_MYGCS) has been heard,
        FS_GCS_TIMEOUT s of HEARTBEAT silence while armed triggers the configured action (on the
        ground: disarm). In lockstep the silence must hold on both clocks (a ground station
        lives in wall time)."""
        action = ardupilot.FS_GCS_ACTIONS.get(int(self.params["FS_GCS_ENABLE"]))
        timeout = float(self.params["FS_GCS_TIMEOUT"])
        silent = self.gcs_heard > -INF and t - self.gcs_heard > timeout
        if silent and self.w.lockstep is not None:
            silent = time.monotonic() - self.gcs_heard_wall > timeout
        if not silent:
            if self.gcs_failsafe:
                self.gcs_failsafe = False
                self.statustext(M.MAV_SEVERITY_INFO, "GCS Failsafe Cleared")
            return
        if self.gcs_failsafe or action is None or not self.armed:
            return
        self.gcs_failsafe = True
        if not self.airborne():
            self.armed = False
            self.statustext(M.MAV_SEVERITY_CRITICAL, "GCS Failsafe: disarming")
        elif self.kind != "land":
            self.statustext(M.MAV_SEVERITY_CRITICAL,
                            f"GCS Failsafe On: {'RTL' if action == 'rtl' else 'LAND'}")
            if not (action == "rtl" and self.kind == "rtl"):
                self.enter(action, t)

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

    def _ack(self, cmd: int, result: int, msg: Any, addr: Addr) -> None:
        self.send(M.MAVLink_command_ack_message(cmd, result, 0, 0, msg.get_srcSystem(),
                                                msg.get_srcComponent()), addr)

    def on_command(self, msg: Any, addr: Addr, t: float) -> None:
        is_int = msg.get_type() == "COMMAND_INT"
        p = [msg.param1, msg.param2, msg.param3, msg.param4,
             (msg.x * 1e-7 if is_int else msg.param5), (msg.y * 1e-7 if is_int else msg.param6),
             msg.z if is_int else msg.param7]
        if is_int and msg.frame in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED):
            p[4], p[5] = float(msg.x), float(msg.y)
        result = self.command(msg.command, p, msg, addr, t)
        if result is not None:
            self._ack(msg.command, result, msg, addr)

    def command(self, cmd: int, p: list[float], msg: Any, addr: Addr, t: float) -> int | None:
        """Execute a MAV_CMD (:data:`_COMMANDS`); return the MAV_RESULT to acknowledge (None:
        already answered)."""
        fn = _COMMANDS.get(cmd)
        if fn is None:
            return M.MAV_RESULT_UNSUPPORTED
        return fn(self, cmd, p, msg, addr, t)

    def _refused(self, px4_result: int) -> int:
        """The MAV_RESULT of a refusal: PX4's own ``px4_result``, ArduPilot's FAILED."""
        return self.ap.refusal if self.ap.refusal is not None else px4_result

    def _cmd_arm(self, cmd: int, p: list[float], msg: Any, addr: Addr, t: float) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM, with each autopilot's checks: PX4 refuses without GPS
        or on a critical battery; ArduCopter also outside an armable mode (STABILIZE, GUIDED,
        LOITER ... not RTL, LAND, AUTO), with its pre-arm checks (ARMING_CHECK) and its force
        values (2989 to arm, 21196 to disarm)."""
        ardu = self.ardu
        if p[0] >= 0.5:
            if self.armed:
                return M.MAV_RESULT_ACCEPTED
            force = _i(p[1]) == (ardupilot.FORCE_ARM if ardu else FORCE_MAGIC)
            crit = next((thr for level, thr, *_ in self._battery_events
                         if level == 2), 0.0)
            checks = not force and (not ardu or int(self.params["ARMING_CHECK"]) != 0)
            if ardu:
                name = self.ap.ap.mode_name(self.mode)
                if name not in ardupilot.ARMABLE:
                    self.statustext(M.MAV_SEVERITY_CRITICAL, "Arm: Mode not armable")
                    return M.MAV_RESULT_FAILED
                if not self.gps_ok and (name in ardupilot.NEEDS_POSITION or checks):
                    self.statustext(M.MAV_SEVERITY_CRITICAL, "PreArm: Need Position Estimate")
                    return M.MAV_RESULT_FAILED
                if checks and self.battery <= crit:
                    self.statustext(M.MAV_SEVERITY_CRITICAL, "PreArm: Battery 1 below minimum")
                    return M.MAV_RESULT_FAILED
            elif checks and (not self.gps_ok or self.battery <= crit):
                self.statustext(M.MAV_SEVERITY_CRITICAL, "Arming denied: preflight checks")
                return M.MAV_RESULT_DENIED
            self.armed = True
            self.touchdown = False
            self.gcs_failsafe = False
            if not ardu and self.kind != "companion":
                self.enter("hold", t)
                self.hold_h = self.h
            elif ardu:
                self.hold_xy = None
                self.hold_h = self.h
            self.statustext(M.MAV_SEVERITY_INFO, "Arming motors" if ardu else "Armed")
            return M.MAV_RESULT_ACCEPTED
        if not self.armed:
            return M.MAV_RESULT_ACCEPTED
        if self.airborne() and _i(p[1]) != FORCE_MAGIC:
            self.statustext(M.MAV_SEVERITY_CRITICAL, "Disarm: not landed" if ardu
                            else "Disarming denied: not landed")
            return self._refused(M.MAV_RESULT_DENIED)
        self.armed = False
        self.statustext(M.MAV_SEVERITY_INFO, "Disarming motors" if ardu else "Disarmed")
        return M.MAV_RESULT_ACCEPTED

    def _cmd_takeoff(self, cmd: int, p: list[float], msg: Any, addr: Addr, t: float) -> int:
        """MAV_CMD_NAV_TAKEOFF. PX4: param7 AMSL [m] (NaN: MIS_TAKEOFF_ALT), the vehicle enters
        AUTO.TAKEOFF. ArduCopter: param7 above home [m], only armed, landed and in GUIDED (the
        mode stays GUIDED)."""
        if self.ardu:
            if (not self.armed or self.airborne() or not self.gps_ok
                    or self.ap.kind_of(self.mode) != "companion" or not _finite(p[6])):
                return M.MAV_RESULT_FAILED
            self.takeoff_h = max(p[6], 0.5)
            self.set_mode(self.mode, t, "takeoff")
            return M.MAV_RESULT_ACCEPTED
        if not self.armed or not self.gps_ok:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        target = self.q("takeoff_alt")
        if _finite(p[6]):
            target = p[6] - self.w.cfg.scenario.area.origin_alt_m
        self.takeoff_h = max(target, 0.5)
        self.enter("takeoff", t)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_land(self, cmd: int, p: list[float], msg: Any, addr: Addr, t: float) -> int:
        """MAV_CMD_NAV_LAND at the current position."""
        if not self.armed:
            return self._refused(M.MAV_RESULT_TEMPORARILY_REJECTED)
        self.enter("land", t)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_rtl(self, cmd: int, p: list[float], msg: Any, addr: Addr, t: float) -> int:
        """MAV_CMD_NAV_RETURN_TO_LAUNCH."""
        if not self.armed or not self.gps_ok:
            return self._refused(M.MAV_RESULT_TEMPORARILY_REJECTED)
        self.enter("rtl", t)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_set_mode(self, cmd: int, p: list[float], msg: Any, addr: Addr, t: float) -> int:
        """MAV_CMD_DO_SET_MODE: param1 base mode (CUSTOM_MODE_ENABLED), then PX4's main/sub
        mode or ArduPilot's mode number."""
        mode = self.ap.ap.mode_from_command(_i(p[0]), _i(p[1]), _i(p[2]))
        if mode is None or self.ap.kind_of(mode) is None:
            return self._refused(M.MAV_RESULT_DENIED)
        return self._switch(mode, t)

    def _cmd_set_interval(self, cmd: int, p: list[float], msg: Any, addr: Addr,
                          t: float) -> int:
        msgid = _i(p[0])
        if msgid not in _BUILDERS:
            return M.MAV_RESULT_DENIED
        interval = self._requested_interval(msgid, p[1])
        if interval is None:
            return M.MAV_RESULT_DENIED
        self.w.set_interval(self, msgid, interval)
        return M.MAV_RESULT_ACCEPTED

    def _cmd_get_interval(self, cmd: int, p: list[float], msg: Any, addr: Addr,
                          t: float) -> int | None:
        msgid = _i(p[0])
        if msgid not in _BUILDERS:
            return M.MAV_RESULT_DENIED
        iv = self.intervals.get(msgid, -1.0)
        self._ack(cmd, M.MAV_RESULT_ACCEPTED, msg, addr)
        self.send(M.MAVLink_message_interval_message(msgid, int(iv * 1e6) if iv > 0 else -1),
                  addr)
        return None

    def _cmd_request(self, cmd: int, p: list[float], msg: Any, addr: Addr,
                     t: float) -> int | None:
        """MAV_CMD_REQUEST_MESSAGE (param1 the message id) and its older forms."""
        msgid = {M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                 M.MAV_CMD_GET_HOME_POSITION: M.MAVLINK_MSG_ID_HOME_POSITION
                 }.get(cmd, _i(p[0]))
        out = self.build_request(msgid, t)
        if out is None:
            return M.MAV_RESULT_UNSUPPORTED if cmd == M.MAV_CMD_REQUEST_MESSAGE \
                else M.MAV_RESULT_DENIED
        self._ack(cmd, M.MAV_RESULT_ACCEPTED, msg, addr)
        for m in out:
            self.send(m, addr)
        return None

    def _cmd_reposition(self, cmd: int, p: list[float], msg: Any, addr: Addr, t: float) -> int:
        """MAV_CMD_DO_REPOSITION: PX4 holds at the point; ArduCopter flies there in GUIDED."""
        if not self.armed or not self.airborne() or not self.gps_ok:
            return self._refused(M.MAV_RESULT_TEMPORARILY_REJECTED)
        a = self.w.cfg.scenario.area
        x, y = self.x, self.y
        if _finite(p[4]) and _finite(p[5]):
            x, y = latlon_to_area(p[4], p[5], a.origin_lat_deg, a.origin_lon_deg)
        if _finite(p[0]) and p[0] > 0:
            self.cruise = min(p[0], self.q("xy_vel_max"))
        h = p[6] - a.origin_alt_m if _finite(p[6]) else self.h
        if self.ardu:
            self.enter("companion", t)
            self.sp_xy, self.sp_vxy, self.sp_h, self.sp_vz, self.sp_yaw = (x, y), (0.0, 0.0), \
                h, 0.0, None
            self.sp_mask = _IGN_VX | _IGN_VY | _IGN_VZ | _IGN_YAW | _IGN_YAW_RATE | 448
            self.sp_t = t
            return M.MAV_RESULT_ACCEPTED
        self.enter("hold", t)
        self.hold_xy = (x, y)
        self.hold_h = h
        return M.MAV_RESULT_ACCEPTED

    def _cmd_change_speed(self, cmd: int, p: list[float], msg: Any, addr: Addr,
                          t: float) -> int:
        if p[1] > 0:
            self.cruise = min(p[1], self.q("xy_vel_max"))
        return M.MAV_RESULT_ACCEPTED

    def _cmd_mission_start(self, cmd: int, p: list[float], msg: Any, addr: Addr,
                           t: float) -> int:
        if not self.mission:
            return self._refused(M.MAV_RESULT_DENIED)
        if _finite(p[0]) and 0 <= p[0] < len(self.mission):
            self.mission_cur = _i(p[0])
        return self._switch(self.ap.mode_for("mission"), t)

    def _requested_interval(self, msgid: int, us: float) -> float | None:
        """SET_MESSAGE_INTERVAL param2 [us] -> the stream interval [s] (<= 0: off), or None to
        refuse: 0 = the default, -1 = off, 1 .. MAX_INTERVAL_S * 1e6; faster than the physics
        step is served at the physics step. HEARTBEAT stays between the physics step and
        MAX_HEARTBEAT_INTERVAL_S (never off)."""
        if us == 0:
            return self.w.default_interval(msgid)
        hb = msgid == M.MAVLINK_MSG_ID_HEARTBEAT
        if us == -1 and not hb:
            return -1.0
        longest = MAX_HEARTBEAT_INTERVAL_S if hb else MAX_INTERVAL_S
        if not (_finite(us) and 0 < us <= longest * 1e6):
            self.statustext(M.MAV_SEVERITY_WARNING,
                            "HEARTBEAT interval refused: 1 s max, never off" if hb else
                            f"Interval {us:.3g} us refused: max {longest:g} s, -1 off")
            return None
        return max(us * 1e-6, self.w.dt)

    def _switch(self, mode: int, t: float) -> int:
        """Mode change by command or SET_MODE, with the autopilot's preconditions."""
        kind = self.ap.kind_of(mode)
        if self.ardu:
            name = self.ap.ap.mode_name(mode)
            if ((name in ardupilot.NEEDS_POSITION and not self.gps_ok)
                    or (kind == "mission" and not self.mission)):
                self.statustext(M.MAV_SEVERITY_WARNING, f"Mode change to {name} failed")
                return M.MAV_RESULT_FAILED
            if mode != self.mode:
                self.set_mode(mode, t)
            return M.MAV_RESULT_ACCEPTED
        if kind == "companion":
            if t - self.sp_t > self.q("sp_timeout"):
                self.statustext(M.MAV_SEVERITY_CRITICAL,
                                "Switching to Offboard rejected: no setpoints")
                return M.MAV_RESULT_TEMPORARILY_REJECTED
        elif kind == "takeoff":
            if not self.armed:
                return M.MAV_RESULT_TEMPORARILY_REJECTED
            self.takeoff_h = max(self.q("takeoff_alt"), 0.5)
        elif kind == "mission":
            if not self.mission:
                self.statustext(M.MAV_SEVERITY_CRITICAL, "Mission rejected: no valid mission")
                return M.MAV_RESULT_DENIED
        elif kind == "rtl" and not self.gps_ok:
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        self.set_mode(mode, t)
        return M.MAV_RESULT_ACCEPTED

    def _inject_cmd(self, cmd: int, p: list[float], msg: Any, addr: Addr,
                    t: float) -> int | None:
        """MAV_CMD_INJECT_FAILURE (PX4's failure injection, SYS_FAILURE_EN; ArduPilot has
        none: UNSUPPORTED, use --fault)."""
        if self.ardu:
            return M.MAV_RESULT_UNSUPPORTED
        if int(self.params["SYS_FAILURE_EN"]) != 1:
            return M.MAV_RESULT_DENIED
        unit, ftype, inst = _i(p[0]), _i(p[1]), _i(p[2])
        ok = ftype == M.FAILURE_TYPE_OK
        if unit == M.FAILURE_UNIT_SENSOR_GPS:
            self.inject("gps_ok" if ok else "gps", 0.0, t)
        elif unit == M.FAILURE_UNIT_SYSTEM_BATTERY:
            level = p[3] if _finite(p[3]) and 0 < p[3] < 1 else 0.06
            self.inject("battery_ok" if ok else "battery", level, t)
        elif unit == M.FAILURE_UNIT_SYSTEM_MOTOR:
            if ok:
                return M.MAV_RESULT_DENIED  # the dead do not come back
            self._ack(M.MAV_CMD_INJECT_FAILURE, M.MAV_RESULT_ACCEPTED, msg, addr)
            self.inject("kill", 0.0, t)
            return None
        elif unit == M.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL:
            dur = p[3] if _finite(p[3]) and p[3] > 0 else 0.0
            kinds = {0: ("link", "radio"), 1: ("link",), 2: ("radio",)}.get(inst)
            if kinds is None:
                return M.MAV_RESULT_DENIED
            if not ok:
                self._ack(M.MAV_CMD_INJECT_FAILURE, M.MAV_RESULT_ACCEPTED, msg, addr)
            for k in kinds:
                self.inject(k + "_ok" if ok else k, dur, t)
            return M.MAV_RESULT_ACCEPTED if ok else None
        else:
            return M.MAV_RESULT_UNSUPPORTED
        return M.MAV_RESULT_ACCEPTED

    def on_set_position_target(self, msg: Any, addr: Addr, t: float) -> None:
        """SET_POSITION_TARGET_LOCAL_NED: store the setpoint in the area frame (ArduCopter takes
        them only in GUIDED and airborne, a setpoint ending a takeoff; PX4 at any time)."""
        if msg.target_system != self.sysid or not self._takes_setpoints():
            return
        frame = msg.coordinate_frame
        if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED,
                         M.MAV_FRAME_BODY_OFFSET_NED):
            self.w.counters["setpoints_bad_frame"] += 1
            return
        vals = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.yaw)
        if not all(math.isfinite(v) for v in vals[:6]):
            mask = msg.type_mask
            # NaN in a used field makes the setpoint invalid, as in PX4
            used = [not mask & b for b in (_IGN_X, _IGN_Y, _IGN_Z, _IGN_VX, _IGN_VY, _IGN_VZ)]
            if any(u and not math.isfinite(v) for u, v in zip(used, vals[:6], strict=True)):
                self.w.counters["setpoints_invalid"] += 1
                return
        mask = msg.type_mask
        body = frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED)
        c, s = math.cos(self.yaw), math.sin(self.yaw)

        def rot(fx: float, fy: float) -> tuple[float, float]:
            """(x, y) in the setpoint frame -> (east, north)."""
            if body:
                n, e = fx * c - fy * s, fx * s + fy * c
            else:
                n, e = fx, fy
            return e, n

        if not mask & (_IGN_X | _IGN_Y):
            e, n = rot(msg.x, msg.y)
            if frame == M.MAV_FRAME_LOCAL_NED:
                self.sp_xy = (self.home[0] + e, self.home[1] + n)
            else:
                self.sp_xy = (self.x + e, self.y + n)
        else:
            self.sp_xy = None
        if not mask & (_IGN_VX | _IGN_VY):
            self.sp_vxy = rot(msg.vx, msg.vy)
        else:
            self.sp_vxy = (0.0, 0.0)
        if not mask & _IGN_Z:
            self.sp_h = -msg.z if frame == M.MAV_FRAME_LOCAL_NED else self.h - msg.z
        else:
            self.sp_h = None if not mask & _IGN_VZ else self.h
        self.sp_vz = -msg.vz if not mask & _IGN_VZ else 0.0
        if not mask & _IGN_YAW and math.isfinite(msg.yaw):
            self.sp_yaw = _wrap(msg.yaw + (self.yaw if body else 0.0))
        else:
            self.sp_yaw = None
        self.sp_mask = mask
        self.sp_frame = frame
        self.sp_t = t

    def on_set_position_target_global(self, msg: Any, addr: Addr, t: float) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT: lat/lon [1e-7 deg], alt AMSL or relative [m]."""
        if msg.target_system != self.sysid or not self._takes_setpoints():
            return
        frame = msg.coordinate_frame
        if frame not in (M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                         M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT):
            self.w.counters["setpoints_bad_frame"] += 1
            return
        mask = msg.type_mask
        vals = (msg.alt, msg.vx, msg.vy, msg.vz)
        used = (not mask & _IGN_Z, not mask & _IGN_VX, not mask & _IGN_VY, not mask & _IGN_VZ)
        if any(u and not math.isfinite(v) for u, v in zip(used, vals, strict=True)):
            self.w.counters["setpoints_invalid"] += 1
            return
        a = self.w.cfg.scenario.area
        if not mask & (_IGN_X | _IGN_Y):
            self.sp_xy = latlon_to_area(msg.lat_int * 1e-7, msg.lon_int * 1e-7,
                                        a.origin_lat_deg, a.origin_lon_deg)
        else:
            self.sp_xy = None
        self.sp_vxy = (msg.vy, msg.vx) if not mask & (_IGN_VX | _IGN_VY) else (0.0, 0.0)
        if not mask & _IGN_Z:
            self.sp_h = msg.alt - a.origin_alt_m if frame == M.MAV_FRAME_GLOBAL_INT else msg.alt
        else:
            self.sp_h = None if not mask & _IGN_VZ else self.h
        self.sp_vz = -msg.vz if not mask & _IGN_VZ else 0.0
        self.sp_yaw = _wrap(msg.yaw) if not mask & _IGN_YAW and math.isfinite(msg.yaw) else None
        self.sp_mask = mask
        self.sp_frame = M.MAV_FRAME_LOCAL_NED
        self.sp_t = t

    def _takes_setpoints(self) -> bool:
        if not self.ardu:
            return True
        if self.kind not in ("companion", "takeoff") or not self.airborne():
            self.w.counters["setpoints_ignored_not_guided"] += 1
            return False
        if self.kind == "takeoff":  # ArduCopter: a setpoint ends the GUIDED takeoff
            self.kind = "companion"
        return True

    def on_set_mode(self, msg: Any, addr: Addr, t: float) -> None:
        if msg.target_system != self.sysid:
            return
        mode = self.ap.ap.mode_from_set_mode(msg.base_mode, msg.custom_mode)
        if mode is not None and self.ap.kind_of(mode) is not None:
            self._switch(mode, t)

    def on_heartbeat(self, msg: Any, addr: Addr, t: float) -> None:
        """A ground station's HEARTBEAT (sysid SYSID_MYGCS): ArduPilot's FS_GCS watches it."""
        if self.ardu and msg.get_srcSystem() == int(self.params["SYSID_MYGCS"]):
            self.gcs_heard = t
            self.gcs_heard_wall = time.monotonic()

    # parameters
    def _param_value(self, name: str, addr: Addr | None) -> None:
        ptype = self.param_types[name]
        self.send(M.MAVLink_param_value_message(
            name.encode(), encode_param(self.params[name], ptype, self.ap.ap.bytewise_params),
            ptype,
            len(self.param_names), self.param_names.index(name)), addr)

    def on_param_request_list(self, msg: Any, addr: Addr, t: float) -> None:
        for name in self.param_names:
            self._param_value(name, addr)

    def on_param_request_read(self, msg: Any, addr: Addr, t: float) -> None:
        pid = msg.param_id
        name = pid.decode(errors="replace") if isinstance(pid, bytes) else str(pid)
        name = name.rstrip("\x00")
        if msg.param_index >= 0:
            if msg.param_index < len(self.param_names):
                self._param_value(self.param_names[msg.param_index], addr)
        elif name in self.params:
            self._param_value(name, addr)

    def on_param_set(self, msg: Any, addr: Addr, t: float) -> None:
        """PARAM_SET: a value inside the parameter's range (:data:`px4.PARAMS`,
        :data:`ardupilot.PARAMS`) is taken; one
        outside it, a non-finite one or a read-only parameter is refused with PARAM_ERROR to the
        sender and a STATUSTEXT. Either way PARAM_VALUE (new or unchanged value) goes to all
        links, as PX4 broadcasts it, so a client that knows no PARAM_ERROR sees the refusal."""
        pid = msg.param_id
        name = (pid.decode(errors="replace") if isinstance(pid, bytes) else str(pid)).rstrip("\x00")
        if name not in self.params:
            return  # PX4 stays silent on unknown names
        ptype = self.param_types[name]
        value = decode_param(msg.param_value, ptype, self.ap.ap.bytewise_params)
        lo, hi = self.param_ranges[name]
        if self.ap.params[name].read_only:
            self._param_error(name, msg, addr, "READ_ONLY", f"Param {name} is read-only")
        elif not (math.isfinite(value) and lo <= value <= hi):
            self._param_error(name, msg, addr, "VALUE_OUT_OF_RANGE",
                              f"Param {name}: {value:.6g} outside {lo:g}..{hi:g}")
        else:
            self.params[name] = value
            self._refresh_quantities()
            if name in ("MPC_XY_CRUISE", "WPNAV_SPEED", "RTL_SPEED"):
                self.cruise = self.q("cruise")
        self._param_value(name, None)  # PX4 broadcasts the (new or kept) value on all links

    def _param_error(self, name: str, msg: Any, addr: Addr, error: str, text: str) -> None:
        """Refuse a PARAM_SET: PARAM_ERROR (when the dialect has it) and a STATUSTEXT."""
        self.w.counters["param_set_refused"] += 1
        self.statustext(M.MAV_SEVERITY_WARNING, text)
        make = getattr(M, "MAVLink_param_error_message", None)
        if make is not None:
            self.send(make(msg.get_srcSystem(), msg.get_srcComponent(), name.encode(),
                           self.param_names.index(name),
                           getattr(M, f"MAV_PARAM_ERROR_{error}")), addr)

    # mission protocol
    def on_mission_request_list(self, msg: Any, addr: Addr, t: float) -> None:
        n = len(self.mission) if msg.mission_type == M.MAV_MISSION_TYPE_MISSION else 0
        self.send(M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), n,
                                                  msg.mission_type), addr)

    def on_mission_request(self, msg: Any, addr: Addr, t: float) -> None:
        if msg.mission_type != M.MAV_MISSION_TYPE_MISSION or msg.seq >= len(self.mission):
            self.send(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                    M.MAV_MISSION_INVALID_SEQUENCE,
                                                    msg.mission_type), addr)
            return
        it = self.mission[msg.seq]
        self.send(M.MAVLink_mission_item_int_message(
            msg.get_srcSystem(), msg.get_srcComponent(), msg.seq, it.frame, it.command,
            int(msg.seq == self.mission_cur), it.autocontinue, it.param1, it.param2, it.param3,
            it.param4, int(it.x), int(it.y), it.z, M.MAV_MISSION_TYPE_MISSION), addr)

    def on_mission_count(self, msg: Any, addr: Addr, t: float) -> None:
        if msg.count == 0:
            if msg.mission_type == M.MAV_MISSION_TYPE_MISSION:
                self.mission = []
            self.send(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                    M.MAV_MISSION_ACCEPTED, msg.mission_type),
                      addr)
            return
        if self.upload is not None and self.upload.get("timer") is not None:
            self.upload["timer"].cancel()
        self.upload = {"count": msg.count, "items": [], "type": msg.mission_type, "addr": addr,
                       "sys": msg.get_srcSystem(), "comp": msg.get_srcComponent()}
        self._request_item()

    def _request_item(self) -> None:
        """Ask for the next item; re-ask after UPLOAD_RETRY_S (wall) up to UPLOAD_RETRIES times,
        then give up with MISSION_ACK OPERATION_CANCELLED, as PX4's mission manager does."""
        u = self.upload
        if u is None:
            return
        seq = len(u["items"])
        self.send(M.MAVLink_mission_request_int_message(u["sys"], u["comp"], seq, u["type"]),
                  u["addr"])
        if u.get("timer") is not None:
            u["timer"].cancel()
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            return
        u["timer"] = loop.call_later(UPLOAD_RETRY_S, self._upload_timeout, u, seq)

    def _upload_timeout(self, u: dict, seq: int) -> None:
        if self.upload is not u or len(u["items"]) != seq:
            return
        u["retries"] = u.get("retries", 0) + 1
        if u["retries"] > UPLOAD_RETRIES:
            self.upload = None
            self.send(M.MAVLink_mission_ack_message(u["sys"], u["comp"],
                                                    M.MAV_MISSION_OPERATION_CANCELLED, u["type"]),
                      u["addr"])
            return
        self._request_item()

    def on_mission_item(self, msg: Any, addr: Addr, t: float) -> None:
        u = self.upload
        if u is None or addr != u["addr"]:
            return
        if msg.seq != len(u["items"]):
            self._request_item()
            return
        bad = self._bad_item_position(msg)
        if bad is not None:  # as PX4: refuse the item and end the upload
            if u.get("timer") is not None:
                u["timer"].cancel()
            self.upload = None
            self.send(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                    bad, u["type"]), addr)
            return
        if msg.get_type() == "MISSION_ITEM":  # float lat/lon: convert to the INT form
            msg.x = int(round(msg.x * 1e7)) if msg.frame not in (M.MAV_FRAME_LOCAL_NED,) else msg.x
            msg.y = int(round(msg.y * 1e7)) if msg.frame not in (M.MAV_FRAME_LOCAL_NED,) else msg.y
            msg.frame = {M.MAV_FRAME_GLOBAL: M.MAV_FRAME_GLOBAL_INT,
                         M.MAV_FRAME_GLOBAL_RELATIVE_ALT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
                         }.get(msg.frame, msg.frame)
        u["items"].append(msg)
        if len(u["items"]) < u["count"]:
            self._request_item()
            return
        if u["type"] == M.MAV_MISSION_TYPE_MISSION:
            self.mission = u["items"]
            self.mission_cur = 0
        if u.get("timer") is not None:
            u["timer"].cancel()
        self.upload = None
        self.send(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                M.MAV_MISSION_ACCEPTED, u["type"]), addr)

    @staticmethod
    def _bad_item_position(msg: Any) -> int | None:
        """MAV_MISSION_INVALID_PARAM5_X / _PARAM6_Y for an item whose x / y is not a position
        (non-finite; latitude beyond +-90 or longitude beyond +-180 deg in global frames), else
        None."""
        scale = 1e-7 if msg.get_type() == "MISSION_ITEM_INT" else 1.0
        local = msg.frame == M.MAV_FRAME_LOCAL_NED
        for value, limit, error in ((msg.x, 90.0, M.MAV_MISSION_INVALID_PARAM5_X),
                                    (msg.y, 180.0, M.MAV_MISSION_INVALID_PARAM6_Y)):
            v = value * scale
            if not math.isfinite(v) or (not local and abs(v) > limit):
                return error
        return None

    def on_mission_clear_all(self, msg: Any, addr: Addr, t: float) -> None:
        if msg.mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_ALL):
            self.mission = []
            self.mission_cur = 0
        self.send(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                M.MAV_MISSION_ACCEPTED, msg.mission_type), addr)

    def on_mission_set_current(self, msg: Any, addr: Addr, t: float) -> None:
        if msg.seq < len(self.mission):
            self.mission_cur = msg.seq
        self.send(M.MAVLink_mission_current_message(self.mission_cur, len(self.mission)), addr)

    def on_timesync(self, msg: Any, addr: Addr, t: float) -> None:
        """A TIMESYNC request (tc1 = 0) is answered as PX4 does: tc1 = our clock [ns], ts1 = the
        request's. Newer dialects address the reply (target_system/component)."""
        if msg.tc1 == 0:
            fields = {"tc1": int(t * 1e9), "ts1": msg.ts1,
                      "target_system": msg.get_srcSystem(),
                      "target_component": msg.get_srcComponent()}
            names = M.MAVLink_timesync_message.fieldnames
            self.send(M.MAVLink_timesync_message(**{k: v for k, v in fields.items()
                                                    if k in names}), addr)

    # ------------------------------------------------------------------ telemetry
    def build(self, msgid: int, t: float) -> mavlink.MAVLink_message | None:
        """The telemetry message ``msgid`` at simulated time ``t`` (None if not available)."""
        return _BUILDERS[msgid](self, t)

    def build_request(self, msgid: int, t: float) -> list | None:
        """Messages answering REQUEST_MESSAGE ``msgid`` (None: unsupported)."""
        if msgid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return [self.msg_autopilot_version()]
        if msgid == 300:  # PROTOCOL_VERSION
            return [M.MAVLink_protocol_version_message(200, 100, 200, bytes(8), bytes(8))]
        if msgid in _BUILDERS:
            m = _BUILDERS[msgid](self, t)
            return [m] if m is not None else []
        return None

    def msg_autopilot_version(self) -> Any:
        return M.MAVLink_autopilot_version_message(
            self.ap.capabilities, self.ap.version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
            0x4D465357000000 + self.sysid, [0] * 18)

    def msg_heartbeat(self, t: float) -> Any:
        if self.bat_warned >= 2 or self.gcs_failsafe:
            status = M.MAV_STATE_CRITICAL
        else:
            status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, self.ap.ap.autopilot,
                                           self.ap.base_mode(self), self.mode, status, 3)

    def msg_system_time(self, t: float) -> Any:
        """SYSTEM_TIME at simulated time ``t``; in lockstep it is the tick (sim.mavsim.lockstep)."""
        return self.msg_system_time_us(int(round(t * 1e6)))

    def msg_system_time_us(self, t_us: int) -> Any:
        """SYSTEM_TIME at ``t_us`` simulated microseconds, exactly."""
        return M.MAVLink_system_time_message(self.w.clock.time_usec(t_us / 1e6),
                                             (t_us // 1000) & 0xFFFFFFFF)

    def msg_sys_status(self, t: float) -> Any:
        health = SENSORS
        if not self.gps_ok:
            health &= ~(M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_PREARM_CHECK)
        if self.bat_warned >= 2:
            health &= ~M.MAV_SYS_STATUS_SENSOR_BATTERY
        volt, cur = self._power()
        return M.MAVLink_sys_status_message(SENSORS, SENSORS, health, 250,
                                            int(volt * 1000), int(cur * 100),
                                            int(round(self.battery * 100)), 0, 0, 0, 0, 0, 0)

    def _power(self) -> tuple[float, float]:
        """(voltage [V], current [A]) of a 4S pack at this charge and load."""
        volt = 4 * (3.5 + 0.7 * self.battery)
        cur = 18.0 if self.airborne() else (1.0 if self.armed else 0.3)
        return volt, cur

    def msg_battery_status(self, t: float) -> Any:
        volt, cur = self._power()
        cap_mah = 5000.0
        charge = M.MAV_BATTERY_CHARGE_STATE_OK
        if self.bat_warned == 1:
            charge = M.MAV_BATTERY_CHARGE_STATE_LOW
        elif self.bat_warned == 2:
            charge = M.MAV_BATTERY_CHARGE_STATE_CRITICAL
        elif self.bat_warned >= 3:
            charge = M.MAV_BATTERY_CHARGE_STATE_EMERGENCY
        remaining_s = int(self.battery * self.w.cfg.battery_s)
        return M.MAVLink_battery_status_message(
            0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767,
            [int(volt * 1000)] + [65535] * 9, int(cur * 100),
            int((1.0 - self.battery) * cap_mah), -1, int(round(self.battery * 100)),
            remaining_s, charge, [0] * 4, 0, 0)

    def msg_global_position_int(self, t: float) -> Any:
        if not self.gps_ok:
            return None
        lat, lon = self.latlon()
        i = self.idx
        w = self.w
        h = float(w.alt[i])
        amsl = w.cfg.scenario.area.origin_alt_m + h
        hdg = int(math.degrees(self.yaw) * 100) % 36000
        return M.MAVLink_global_position_int_message(
            w.clock.time_boot_ms(t), int(lat * 1e7), int(lon * 1e7), int(amsl * 1000),
            int(h * 1000), int(w.vel[i, 1] * 100), int(w.vel[i, 0] * 100), int(-w.vz[i] * 100), hdg)

    def msg_local_position_ned(self, t: float) -> Any:
        i = self.idx
        w = self.w
        return M.MAVLink_local_position_ned_message(
            w.clock.time_boot_ms(t), self.y - self.home[1], self.x - self.home[0],
            -float(w.alt[i]), float(w.vel[i, 1]), float(w.vel[i, 0]), -float(w.vz[i]))

    def msg_attitude(self, t: float) -> Any:
        i = self.idx
        w = self.w
        ax, ay = float(w.acc[i, 0]), float(w.acc[i, 1])
        s, c = math.sin(self.yaw), math.cos(self.yaw)
        fwd = ax * s + ay * c
        right = ax * c - ay * s
        return M.MAVLink_attitude_message(w.clock.time_boot_ms(t), math.atan2(right, 9.81),
                                          -math.atan2(fwd, 9.81), _wrap(self.yaw), 0.0, 0.0, 0.0)

    def msg_gps_raw_int(self, t: float) -> Any:
        w = self.w
        i = self.idx
        if not self.gps_ok:
            return M.MAVLink_gps_raw_int_message(w.clock.time_usec(t), M.GPS_FIX_TYPE_NO_FIX,
                                                 0, 0, 0, 65535, 65535, 65535, 65535, 0)
        lat, lon = self.latlon()
        amsl = w.cfg.scenario.area.origin_alt_m + float(w.alt[i])
        gs = math.hypot(w.vel[i, 0], w.vel[i, 1])
        cog = int(math.degrees(math.atan2(w.vel[i, 0], w.vel[i, 1])) * 100) % 36000
        return M.MAVLink_gps_raw_int_message(
            w.clock.time_usec(t), M.GPS_FIX_TYPE_3D_FIX, int(lat * 1e7), int(lon * 1e7),
            int(amsl * 1000), 70, 100, int(gs * 100), cog, 16, int(amsl * 1000), 500, 800, 200,
            0, 0)

    def msg_home_position(self, t: float) -> Any:
        a = self.w.cfg.scenario.area
        lat, lon = area_to_latlon(self.home[0], self.home[1], a.origin_lat_deg, a.origin_lon_deg)
        return M.MAVLink_home_position_message(
            int(lat * 1e7), int(lon * 1e7), int(a.origin_alt_m * 1000), 0.0, 0.0, 0.0,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, self.w.clock.time_usec(t))

    def msg_extended_sys_state(self, t: float) -> Any:
        return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED,
                                                    LANDED_STATES[self.landed_state])

    def msg_altitude(self, t: float) -> Any:
        h = float(self.w.alt[self.idx])
        amsl = self.w.cfg.scenario.area.origin_alt_m + h
        return M.MAVLink_altitude_message(self.w.clock.time_usec(t), amsl, amsl, h, h,
                                          float("nan"), h)

    def msg_position_target_local_ned(self, t: float) -> Any:
        if self.kind != "companion":
            return None
        nan = float("nan")
        x = y = nan
        if self.sp_xy is not None:
            x, y = self.sp_xy[1] - self.home[1], self.sp_xy[0] - self.home[0]
        z = -self.sp_h if self.sp_h is not None else nan
        return M.MAVLink_position_target_local_ned_message(
            self.w.clock.time_boot_ms(t), M.MAV_FRAME_LOCAL_NED, self.sp_mask, x, y, z,
            self.sp_vxy[1], self.sp_vxy[0], -self.sp_vz, 0.0, 0.0, 0.0,
            self.sp_yaw if self.sp_yaw is not None else nan, 0.0)

    def msg_rss(self, t: float, dbm: float) -> Any:
        """DEBUG_VECT ``RSS``: x = north [m], y = east [m] (area frame), z = RSS [dBm]."""
        if self.gps_ok:
            north, east = self.y, self.x
        else:
            north = east = float("nan")
        return M.MAVLink_debug_vect_message(b"RSS", self.w.clock.time_usec(t), north, east, dbm)


def _i(x: float) -> int:
    """A command parameter as an integer (NaN, inf and junk -> 0)."""
    return int(round(x)) if math.isfinite(x) and abs(x) < 2**31 else 0


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


_BUILDERS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: Vehicle.msg_heartbeat,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: Vehicle.msg_system_time,
    M.MAVLINK_MSG_ID_SYS_STATUS: Vehicle.msg_sys_status,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: Vehicle.msg_battery_status,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: Vehicle.msg_global_position_int,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: Vehicle.msg_local_position_ned,
    M.MAVLINK_MSG_ID_ATTITUDE: Vehicle.msg_attitude,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: Vehicle.msg_gps_raw_int,
    M.MAVLINK_MSG_ID_HOME_POSITION: Vehicle.msg_home_position,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: Vehicle.msg_extended_sys_state,
    M.MAVLINK_MSG_ID_ALTITUDE: Vehicle.msg_altitude,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: Vehicle.msg_position_target_local_ned,
}
STREAMS = _BUILDERS  # the messages SET_MESSAGE_INTERVAL can change

#: MAV_CMD -> handler(vehicle, command, params, message, sender, t) -> MAV_RESULT (None: done).
_COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: Vehicle._cmd_arm,
    M.MAV_CMD_NAV_TAKEOFF: Vehicle._cmd_takeoff,
    M.MAV_CMD_NAV_LAND: Vehicle._cmd_land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: Vehicle._cmd_rtl,
    M.MAV_CMD_DO_SET_MODE: Vehicle._cmd_set_mode,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: Vehicle._cmd_set_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: Vehicle._cmd_get_interval,
    M.MAV_CMD_REQUEST_MESSAGE: Vehicle._cmd_request,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Vehicle._cmd_request,
    M.MAV_CMD_GET_HOME_POSITION: Vehicle._cmd_request,
    M.MAV_CMD_INJECT_FAILURE: Vehicle._inject_cmd,
    M.MAV_CMD_DO_REPOSITION: Vehicle._cmd_reposition,
    M.MAV_CMD_DO_CHANGE_SPEED: Vehicle._cmd_change_speed,
    M.MAV_CMD_MISSION_START: Vehicle._cmd_mission_start,
}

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
