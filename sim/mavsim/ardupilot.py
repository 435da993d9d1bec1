"""ArduPilot Copter conventions the simulated vehicles follow under ``--autopilot ardupilot``.

The parameters a ground station reads on connection (PARAM_REQUEST_LIST), with ArduCopter's
names, units (ArduPilot keeps speeds in cm/s and altitudes in cm) and documented ranges (ArduCopter
4.5 parameter reference); "ours" marks a default or bound ArduPilot does not fix (ArduPilot leaves
battery failsafes off by default; here they are on so that a low battery has an effect, as under
PX4). As for PX4 (:mod:`sim.mavsim.px4`), PARAM_SET outside a range is refused. Integer
parameters travel as float values (ArduPilot's C cast), not byte-wise.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from .params import BASE_CAPABILITIES, INT8, INT16, INT32, REAL32, ParamSpec

#: Mode names (pymavlink's mode_mapping_acm) from which ArduCopter allows arming.
ARMABLE = frozenset({"STABILIZE", "ACRO", "ALT_HOLD", "LOITER", "POSHOLD", "GUIDED", "SPORT",
                     "DRIFT", "FLOWHOLD"})
#: Modes that need a position estimate (GPS) to be entered or armed in.
NEEDS_POSITION = frozenset({"LOITER", "POSHOLD", "GUIDED", "AUTO", "RTL", "BRAKE", "CIRCLE"})
#: ARMING_CHECK / force values of MAV_CMD_COMPONENT_ARM_DISARM param2 (ArduPilot's magic numbers).
FORCE_ARM = 2989
FORCE_DISARM = 21196
#: FS_GCS_ENABLE -> what the vehicle does on ground-station loss (SmartRTL is not modelled: RTL).
FS_GCS_ACTIONS = {1: "rtl", 2: "rtl", 3: "rtl", 4: "land", 5: "land", 6: "rtl", 7: "rtl"}
#: BATT_FS_LOW_ACT / BATT_FS_CRT_ACT -> action (0 none, 1 land, 2 RTL, 3 SmartRTL or RTL,
#: 4 SmartRTL or land, 5 terminate: here land).
BATT_ACTIONS = {0: None, 1: "land", 2: "rtl", 3: "rtl", 4: "land", 5: "land"}

PARAMS: dict[str, ParamSpec] = {
    "SYSID_THISMAV": ParamSpec(None, INT16, 1, 255, "MAVLink system id (read-only here)",
                               read_only=True),
    "SYSID_MYGCS": ParamSpec(255, INT16, 1, 255,
                             "sysid of the ground station whose HEARTBEAT FS_GCS watches"),
    "FRAME_CLASS": ParamSpec(1, INT8, 0, 17, "frame class: 1 quad (read-only here)",
                             read_only=True),
    "FRAME_TYPE": ParamSpec(1, INT8, 0, 19, "frame type: 1 X"),
    "ARMING_CHECK": ParamSpec(1, INT32, 0, 2**20 - 1,
                              "pre-arm checks bitmask: 1 all, 0 none (GPS and battery here)"),
    "GUID_TIMEOUT": ParamSpec(3.0, REAL32, 0.1, 5.0,
                              "GUIDED: a velocity setpoint lapses after this [s]: the vehicle "
                              "stops"),
    "GUID_OPTIONS": ParamSpec(0, INT32, 0, 2**16 - 1, "GUIDED options bitmask (not modelled)"),
    "FS_GCS_ENABLE": ParamSpec(0, INT8, 0, 7,
                               "ground-station failsafe: 0 off, 1 RTL, 2 RTL (AUTO goes on), "
                               "3 SmartRTL->RTL, 4 SmartRTL->land, 5 land, 6 RTL"),
    "FS_GCS_TIMEOUT": ParamSpec(5.0, REAL32, 2.0, 120.0,
                                "ground-station HEARTBEAT silence that triggers FS_GCS [s]"),
    "FS_OPTIONS": ParamSpec(16, INT32, 0, 2**16 - 1, "failsafe options bitmask (not modelled)"),
    "WPNAV_SPEED": ParamSpec(None, REAL32, 10.0, 2000.0,
                             "max horizontal speed in GUIDED and AUTO [cm/s] (default: "
                             "scenario)"),
    "WPNAV_ACCEL": ParamSpec(None, REAL32, 50.0, 500.0,
                             "max horizontal acceleration [cm/s^2] (default: scenario)"),
    "WPNAV_SPEED_UP": ParamSpec(250.0, REAL32, 10.0, 1000.0, "max climb rate [cm/s]"),
    "WPNAV_SPEED_DN": ParamSpec(150.0, REAL32, 10.0, 500.0, "max descent rate [cm/s]"),
    "WPNAV_RADIUS": ParamSpec(200.0, REAL32, 5.0, 1000.0, "waypoint radius [cm]"),
    "PILOT_ACCEL_Z": ParamSpec(250.0, INT16, 50, 500, "vertical acceleration [cm/s^2]"),
    "LAND_SPEED": ParamSpec(50.0, INT16, 30, 200, "final landing descent rate [cm/s]"),
    "RTL_ALT": ParamSpec(1500, INT32, 30, 300000, "return altitude above home [cm]"),
    "RTL_SPEED": ParamSpec(0.0, REAL32, 0.0, 2000.0,
                           "return speed [cm/s]; 0: WPNAV_SPEED"),
    "DISARM_DELAY": ParamSpec(10, INT8, 0, 127,
                              "auto-disarm this long after landing [s]; 0: never"),
    "BATT_CAPACITY": ParamSpec(5000, INT32, 0, 1000000, "battery capacity [mAh]",
                               read_only=True),
    "BATT_LOW_MAH": ParamSpec(750.0, REAL32, 0.0, 1000000.0,
                              "low battery: this many mAh left [mAh] (default ours; 0 off)"),
    "BATT_CRT_MAH": ParamSpec(350.0, REAL32, 0.0, 1000000.0,
                              "critical battery: this many mAh left [mAh] (default ours; 0 off)"),
    "BATT_FS_LOW_ACT": ParamSpec(2, INT8, 0, 5,
                                 "low-battery action: 0 none, 1 land, 2 RTL, ... (default ours)"),
    "BATT_FS_CRT_ACT": ParamSpec(1, INT8, 0, 5,
                                 "critical-battery action: 0 none, 1 land, 2 RTL, ... "
                                 "(default ours)"),
    "WP_YAW_BEHAVIOR": ParamSpec(2, INT8, 0, 3, "yaw in auto modes (not modelled)"),
}

CAPABILITIES = (
    BASE_CAPABILITIES
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | getattr(mavlink, "MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST", 0)
)
#: AUTOPILOT_VERSION flight_sw_version: ArduCopter 4.5.7, official release.
VERSION = (4 << 24) | (5 << 16) | (7 << 8) | 255
