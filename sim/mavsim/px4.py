"""PX4 conventions the simulated vehicles follow: custom flight modes and parameters."""

from __future__ import annotations

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from mfbase.autopilots import px4_pair

from .params import (
    BASE_CAPABILITIES,
    INT32,
    REAL32,
    ParamSpec,
    decode_param,
    encode_param,
    widened_range,
)

__all__ = ["INT32", "REAL32", "ParamSpec", "decode_param", "encode_param", "PARAMS", "param_range"]

# PX4 main and AUTO sub modes (px4_custom_mode.h), as pymavlink's mavutil names them
MAIN_MANUAL = mavutil.PX4_CUSTOM_MAIN_MODE_MANUAL
MAIN_ALTCTL = mavutil.PX4_CUSTOM_MAIN_MODE_ALTCTL
MAIN_POSCTL = mavutil.PX4_CUSTOM_MAIN_MODE_POSCTL
MAIN_AUTO = mavutil.PX4_CUSTOM_MAIN_MODE_AUTO
MAIN_ACRO = mavutil.PX4_CUSTOM_MAIN_MODE_ACRO
MAIN_OFFBOARD = mavutil.PX4_CUSTOM_MAIN_MODE_OFFBOARD
MAIN_STABILIZED = mavutil.PX4_CUSTOM_MAIN_MODE_STABILIZED
MAIN_RATTITUDE = mavutil.PX4_CUSTOM_MAIN_MODE_RATTITUDE
SUB_READY = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_READY
SUB_TAKEOFF = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_TAKEOFF
SUB_LOITER = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LOITER
SUB_MISSION = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_MISSION
SUB_RTL = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_RTL
SUB_LAND = mavutil.PX4_CUSTOM_SUB_MODE_AUTO_LAND

#: (main, sub) pairs of the modes tests and tools name (sub 0 outside AUTO).
HOLD = (MAIN_AUTO, SUB_LOITER)
TAKEOFF = (MAIN_AUTO, SUB_TAKEOFF)
LAND = (MAIN_AUTO, SUB_LAND)
RTL = (MAIN_AUTO, SUB_RTL)
MISSION = (MAIN_AUTO, SUB_MISSION)
OFFBOARD = (MAIN_OFFBOARD, 0)
decode_custom_mode = px4_pair


def custom_mode(main: int, sub: int) -> int:
    """PX4 ``custom_mode`` of HEARTBEAT: main mode in bits 16-23, sub mode in bits 24-31."""
    return (main << 16) | (sub << 24)


#: Parameters every simulated vehicle has, with PX4's documented ranges (PX4 parameter reference,
#: v1.14). Where PX4 documents no bound the simulator chooses one (marked "ours"). A scenario
#: default outside a range (the paper's 1 m/s^2 vehicles under MPC_ACC_HOR's 2..15) widens that
#: vehicle's range to include it (:func:`param_range`). PARAM_SET outside the range is refused:
#: PARAM_ERROR VALUE_OUT_OF_RANGE to the sender, the unchanged value echoed in PARAM_VALUE.
PARAMS: dict[str, ParamSpec] = {
    "COM_OF_LOSS_T": ParamSpec(1.0, REAL32, 0.0, 60.0,
                               "offboard loss timeout [s]; then the vehicle holds"),
    "COM_DISARM_LAND": ParamSpec(2.0, REAL32, -1.0, 20.0,
                                 "auto-disarm this long after landing [s]; <= 0: never"),
    "MPC_XY_VEL_MAX": ParamSpec(None, REAL32, 0.0, 20.0,
                                "max horizontal speed [m/s] (default: scenario)"),
    "MPC_ACC_HOR": ParamSpec(None, REAL32, 2.0, 15.0,
                             "max horizontal acceleration [m/s^2] (default: scenario)"),
    "MPC_XY_CRUISE": ParamSpec(None, REAL32, 3.0, 20.0,
                               "horizontal cruise speed of auto modes [m/s]"),
    "MPC_Z_VEL_MAX_UP": ParamSpec(3.0, REAL32, 0.5, 8.0, "max climb rate [m/s]"),
    "MPC_Z_VEL_MAX_DN": ParamSpec(1.5, REAL32, 0.5, 4.0, "max descent rate [m/s]"),
    "MPC_ACC_UP_MAX": ParamSpec(4.0, REAL32, 1.0, 15.0, "max upward acceleration [m/s^2]"),
    "MPC_ACC_DOWN_MAX": ParamSpec(3.0, REAL32, 1.0, 15.0, "max downward acceleration [m/s^2]"),
    "MPC_TKO_SPEED": ParamSpec(1.5, REAL32, 1.0, 5.0, "takeoff climb rate [m/s]"),
    "MPC_LAND_SPEED": ParamSpec(0.7, REAL32, 0.6, 4.0,
                                "landing descent rate [m/s] (max ours: MPC_Z_VEL_MAX_DN's)"),
    "MIS_TAKEOFF_ALT": ParamSpec(2.5, REAL32, 0.0, 1000.0,
                                 "takeoff altitude above home [m] (max ours)"),
    "RTL_RETURN_ALT": ParamSpec(30.0, REAL32, 0.0, 150.0, "return altitude above home [m]"),
    "NAV_ACC_RAD": ParamSpec(2.0, REAL32, 0.05, 200.0,
                             "mission waypoint acceptance radius [m]"),
    "BAT_LOW_THR": ParamSpec(0.15, REAL32, 0.12, 0.5, "low battery warning threshold [0-1]"),
    "BAT_CRIT_THR": ParamSpec(0.07, REAL32, 0.05, 0.25,
                              "critical battery threshold [0-1]: return"),
    "BAT_EMERGEN_THR": ParamSpec(0.05, REAL32, 0.03, 0.1,
                                 "emergency battery threshold [0-1]: land"),
    "SYS_FAILURE_EN": ParamSpec(1, INT32, 0, 1,
                                "accept MAV_CMD_INJECT_FAILURE (1) or not (0)"),
    "MAV_SYS_ID": ParamSpec(None, INT32, 1, 250, "MAVLink system id (read-only here)",
                            read_only=True),
    "MAV_TYPE": ParamSpec(mavlink.MAV_TYPE_QUADROTOR, INT32, 0, 255,
                          "vehicle type (read-only here)", read_only=True),
}


def param_range(name: str, default: float | int) -> tuple[float, float]:
    """Accepted range of PX4 parameter ``name`` on a vehicle whose default is ``default``."""
    return widened_range(PARAMS[name], default)


CAPABILITIES = BASE_CAPABILITIES | getattr(mavlink, "MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE",
                                           0)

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
