"""What a :class:`sim.mavsim.vehicle.Vehicle` flies: its modes and, each physics tick, the
velocity setpoints of the behaviour flown (hold, manual, takeoff, land, RTL, mission, companion =
PX4 OFFBOARD / ArduPilot GUIDED), with the battery and ArduCopter's ground-station failsafes.

A mixin of :class:`~sim.mavsim.vehicle.Vehicle`, split from it so that the per-tick flight logic
reads on its own (issue 14: files stay near 500 lines); it works on the vehicle's state as
``Vehicle.__init__`` sets it up and on the world's arrays (row ``idx``). Units: area frame x east /
y north [m], heights above home [m], velocities [m/s], ``t``/``dt`` simulated seconds.
"""

from __future__ import annotations

import math
import time
from typing import Any

from mfbase.geo import latlon_to_area

from . import ardupilot
from ._vehicle_common import _IGN_VX, _IGN_VY, _IGN_VZ, INF, M, _clip, _finite, _wrap


class FlightMixin:
    """Modes, the per-tick setpoints of each behaviour and the flight failsafes."""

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
