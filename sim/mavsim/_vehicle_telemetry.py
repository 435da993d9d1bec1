"""The telemetry of a :class:`sim.mavsim.vehicle.Vehicle`: one ``msg_*`` builder per message,
the stream table :data:`_BUILDERS` (= :data:`STREAMS`, the messages SET_MESSAGE_INTERVAL can
change; the world schedules them) and the answers to REQUEST_MESSAGE.

A mixin of :class:`~sim.mavsim.vehicle.Vehicle`, split from it (issue 14: files stay near 500
lines); builders only read the vehicle's state. Positions go out in WGS84 [1e-7 deg], AMSL and
relative altitudes [mm], LOCAL_NED relative to home; times from the world's clock.
"""

from __future__ import annotations

import math
from typing import Any

from mfbase.geo import area_to_latlon

from ._vehicle_common import M, _wrap, mavlink
from .px4 import SENSORS

LANDED_STATES = {"ground": M.MAV_LANDED_STATE_ON_GROUND, "air": M.MAV_LANDED_STATE_IN_AIR,
                 "takeoff": M.MAV_LANDED_STATE_TAKEOFF, "landing": M.MAV_LANDED_STATE_LANDING}


class TelemetryMixin:
    """The ``msg_*`` builders and REQUEST_MESSAGE answers."""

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


_BUILDERS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: TelemetryMixin.msg_heartbeat,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: TelemetryMixin.msg_system_time,
    M.MAVLINK_MSG_ID_SYS_STATUS: TelemetryMixin.msg_sys_status,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: TelemetryMixin.msg_battery_status,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: TelemetryMixin.msg_global_position_int,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: TelemetryMixin.msg_local_position_ned,
    M.MAVLINK_MSG_ID_ATTITUDE: TelemetryMixin.msg_attitude,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: TelemetryMixin.msg_gps_raw_int,
    M.MAVLINK_MSG_ID_HOME_POSITION: TelemetryMixin.msg_home_position,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: TelemetryMixin.msg_extended_sys_state,
    M.MAVLINK_MSG_ID_ALTITUDE: TelemetryMixin.msg_altitude,
    M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: TelemetryMixin.msg_position_target_local_ned,
}
STREAMS = _BUILDERS  # the messages SET_MESSAGE_INTERVAL can change
