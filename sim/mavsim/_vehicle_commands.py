"""How a :class:`sim.mavsim.vehicle.Vehicle` answers MAV_CMD commands (COMMAND_LONG,
COMMAND_INT) and SET_MODE: the dispatch table :data:`_COMMANDS` of ``_cmd_*`` handlers, each with
its autopilot's checks and MAV_RESULT (PX4's own codes, ArduPilot's FAILED), and the mode switch
with its preconditions.

A mixin of :class:`~sim.mavsim.vehicle.Vehicle`, split from it (issue 14: files stay near 500
lines); the handlers change the vehicle's state and leave the flying to
:mod:`sim.mavsim._vehicle_flight`.
"""

from __future__ import annotations

from typing import Any

from mfbase.geo import latlon_to_area

from . import ardupilot
from ._vehicle_common import (
    _IGN_VX,
    _IGN_VY,
    _IGN_VZ,
    _IGN_YAW,
    _IGN_YAW_RATE,
    Addr,
    M,
    _finite,
    _i,
)
from ._vehicle_telemetry import _BUILDERS

#: Longest stream interval SET_MESSAGE_INTERVAL accepts [s]; longer is DENIED (use -1: off).
MAX_INTERVAL_S = 60.0
#: HEARTBEAT cannot be slowed below 1 Hz nor turned off: it is how every client sees the link.
MAX_HEARTBEAT_INTERVAL_S = 1.0
#: MAV_CMD_COMPONENT_ARM_DISARM param2 that forces (PX4 both ways, ArduPilot's disarm).
FORCE_MAGIC = 21196


class CommandMixin:
    """MAV_CMD handling (:data:`_COMMANDS`) and mode changes by command or SET_MODE."""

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

    def on_set_mode(self, msg: Any, addr: Addr, t: float) -> None:
        if msg.target_system != self.sysid:
            return
        mode = self.ap.ap.mode_from_set_mode(msg.base_mode, msg.custom_mode)
        if mode is not None and self.ap.kind_of(mode) is not None:
            self._switch(mode, t)


#: MAV_CMD -> handler(vehicle, command, params, message, sender, t) -> MAV_RESULT (None: done).
_COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: CommandMixin._cmd_arm,
    M.MAV_CMD_NAV_TAKEOFF: CommandMixin._cmd_takeoff,
    M.MAV_CMD_NAV_LAND: CommandMixin._cmd_land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: CommandMixin._cmd_rtl,
    M.MAV_CMD_DO_SET_MODE: CommandMixin._cmd_set_mode,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: CommandMixin._cmd_set_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: CommandMixin._cmd_get_interval,
    M.MAV_CMD_REQUEST_MESSAGE: CommandMixin._cmd_request,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: CommandMixin._cmd_request,
    M.MAV_CMD_GET_HOME_POSITION: CommandMixin._cmd_request,
    M.MAV_CMD_INJECT_FAILURE: CommandMixin._inject_cmd,
    M.MAV_CMD_DO_REPOSITION: CommandMixin._cmd_reposition,
    M.MAV_CMD_DO_CHANGE_SPEED: CommandMixin._cmd_change_speed,
    M.MAV_CMD_MISSION_START: CommandMixin._cmd_mission_start,
}
