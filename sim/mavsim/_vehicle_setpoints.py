"""The setpoints a companion computer streams to a :class:`sim.mavsim.vehicle.Vehicle`
(SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT), validated and stored in the area frame as the
``sp_*`` targets that the companion behaviour (PX4 OFFBOARD, ArduPilot GUIDED) flies.

A mixin of :class:`~sim.mavsim.vehicle.Vehicle`, split from it (issue 14: files stay near 500
lines). Frames: LOCAL_NED has its origin at home, x north, y east, z down; the area frame is x
east / y north [m]; yaw [rad].
"""

from __future__ import annotations

import math
from typing import Any

from mfbase.geo import latlon_to_area

from ._vehicle_common import (
    _IGN_VX,
    _IGN_VY,
    _IGN_VZ,
    _IGN_X,
    _IGN_Y,
    _IGN_YAW,
    _IGN_Z,
    Addr,
    M,
    _wrap,
)


class SetpointMixin:
    """SET_POSITION_TARGET_* into the vehicle's ``sp_*`` setpoint."""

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
