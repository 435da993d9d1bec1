"""PX4 conventions the simulated vehicles follow: custom flight modes and parameters."""

from __future__ import annotations

import struct

from pymavlink.dialects.v20 import common as mavlink

# PX4 main modes (px4_custom_mode.h)
MAIN_MANUAL = 1
MAIN_ALTCTL = 2
MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_ACRO = 5
MAIN_OFFBOARD = 6
MAIN_STABILIZED = 7
MAIN_RATTITUDE = 8
# AUTO sub modes
SUB_READY = 1
SUB_TAKEOFF = 2
SUB_LOITER = 3
SUB_MISSION = 4
SUB_RTL = 5
SUB_LAND = 6

MODE_NAMES: dict[tuple[int, int], str] = {
    (MAIN_MANUAL, 0): "MANUAL", (MAIN_ALTCTL, 0): "ALTCTL", (MAIN_POSCTL, 0): "POSCTL",
    (MAIN_AUTO, SUB_READY): "AUTO.READY", (MAIN_AUTO, SUB_TAKEOFF): "AUTO.TAKEOFF",
    (MAIN_AUTO, SUB_LOITER): "AUTO.LOITER", (MAIN_AUTO, SUB_MISSION): "AUTO.MISSION",
    (MAIN_AUTO, SUB_RTL): "AUTO.RTL", (MAIN_AUTO, SUB_LAND): "AUTO.LAND",
    (MAIN_ACRO, 0): "ACRO", (MAIN_OFFBOARD, 0): "OFFBOARD", (MAIN_STABILIZED, 0): "STABILIZED",
    (MAIN_RATTITUDE, 0): "RATTITUDE",
}

HOLD = (MAIN_AUTO, SUB_LOITER)
TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
LAND = (MAIN_AUTO, SUB_LAND)
RTL = (MAIN_AUTO, SUB_RTL)
MISSION = (MAIN_AUTO, SUB_MISSION)
OFFBOARD = (MAIN_OFFBOARD, 0)


def custom_mode(main: int, sub: int) -> int:
    """PX4 ``custom_mode`` of HEARTBEAT: main mode in bits 16-23, sub mode in bits 24-31."""
    return (main << 16) | (sub << 24)


def decode_custom_mode(cm: int) -> tuple[int, int]:
    """(main, sub) of a PX4 ``custom_mode``."""
    return (cm >> 16) & 0xFF, (cm >> 24) & 0xFF


REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32

#: Parameters every simulated vehicle has: name -> (default, MAV_PARAM_TYPE, description).
#: ``None`` defaults are filled from the scenario (vehicle limits).
PARAMS: dict[str, tuple[float | int | None, int, str]] = {
    "COM_OF_LOSS_T": (1.0, REAL32, "offboard loss timeout [s]; then the vehicle holds"),
    "COM_DISARM_LAND": (2.0, REAL32, "auto-disarm this long after landing [s]"),
    "MPC_XY_VEL_MAX": (None, REAL32, "max horizontal speed [m/s] (default: scenario)"),
    "MPC_ACC_HOR": (None, REAL32, "max horizontal acceleration [m/s^2] (default: scenario)"),
    "MPC_XY_CRUISE": (None, REAL32, "horizontal cruise speed of auto modes [m/s]"),
    "MPC_Z_VEL_MAX_UP": (3.0, REAL32, "max climb rate [m/s]"),
    "MPC_Z_VEL_MAX_DN": (1.5, REAL32, "max descent rate [m/s]"),
    "MPC_ACC_UP_MAX": (4.0, REAL32, "max upward acceleration [m/s^2]"),
    "MPC_ACC_DOWN_MAX": (3.0, REAL32, "max downward acceleration [m/s^2]"),
    "MPC_TKO_SPEED": (1.5, REAL32, "takeoff climb rate [m/s]"),
    "MPC_LAND_SPEED": (0.7, REAL32, "landing descent rate [m/s]"),
    "MIS_TAKEOFF_ALT": (2.5, REAL32, "takeoff altitude above home [m]"),
    "RTL_RETURN_ALT": (30.0, REAL32, "return altitude above home [m]"),
    "NAV_ACC_RAD": (2.0, REAL32, "mission waypoint acceptance radius [m]"),
    "BAT_LOW_THR": (0.15, REAL32, "low battery warning threshold [0-1]"),
    "BAT_CRIT_THR": (0.07, REAL32, "critical battery threshold [0-1]: return"),
    "BAT_EMERGEN_THR": (0.05, REAL32, "emergency battery threshold [0-1]: land"),
    "SYS_FAILURE_EN": (1, INT32, "accept MAV_CMD_INJECT_FAILURE (1) or not (0)"),
    "MAV_SYS_ID": (None, INT32, "MAVLink system id (read-only here)"),
    "MAV_TYPE": (mavlink.MAV_TYPE_QUADROTOR, INT32, "vehicle type"),
}


def encode_param(value: float | int, ptype: int) -> float:
    """PARAM_VALUE ``param_value`` field: floats as is, integers byte-wise (as PX4 does)."""
    if ptype == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_param(raw: float, ptype: int) -> float | int:
    """Inverse of :func:`encode_param`."""
    if ptype == INT32:
        return struct.unpack("<i", struct.pack("<f", raw))[0]
    return float(raw)


CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | getattr(mavlink, "MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE", 0)
)

#: SYS_STATUS sensors the simulated vehicles report (present, enabled, healthy unless faulted).
SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
)
