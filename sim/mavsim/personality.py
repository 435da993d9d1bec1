"""What a simulated vehicle does differently as PX4 or as ArduPilot Copter.

:class:`sim.mavsim.vehicle.Vehicle` flies *behaviours* (``hold``, ``manual``, ``takeoff``,
``land``, ``rtl``, ``mission``, ``companion`` = follow a companion's setpoints) and reports a
HEARTBEAT ``custom_mode``. A personality maps the autopilot's modes (named by pymavlink, through
:mod:`mfbase.autopilots`) to behaviours and back, holds its parameter table, converts the
parameters the physics needs to SI units (:meth:`SimAutopilot.q`), and builds the HEARTBEAT's
``base_mode`` as that autopilot does. Usually the mode decides the behaviour; under ArduPilot a
takeoff happens inside GUIDED (the mode stays GUIDED while the behaviour is ``takeoff``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from mfbase.autopilots import ARDUPILOT, PX4, Autopilot

from . import ardupilot, px4
from .params import ParamSpec, widened_range

if TYPE_CHECKING:
    from mfbase.scenario import Scenario

    from .vehicle import Vehicle

M = mavlink
Params = dict[str, float | int]
#: Behaviour levels of a battery event: (level, remaining fraction threshold, action, severity,
#: text); level 1 warn, 2 critical, 3 emergency (HEARTBEAT CRITICAL from level 2).
BatteryEvent = tuple[int, float, str | None, int, str]


class SimAutopilot:
    """One autopilot personality of the simulator (keyword-only construction).

    Args:
        ap: the shared personality (mode names, mode requests, takeoff altitude convention).
        params: parameter table (name -> :class:`ParamSpec`; default None: from the scenario).
        scenario_defaults: name -> f(scenario, sysid) for the ``None`` defaults.
        kinds: mode name -> behaviour, for the modes the simulator flies (others are refused).
        kind_modes: behaviour -> the mode a vehicle enters by itself for it (failsafes...).
        quantities: SI quantity -> f(params) (see :meth:`q`).
        capabilities, version: AUTOPILOT_VERSION fields.
        refusal: MAV_RESULT of a refused arm / takeoff / mode change (PX4: DENIED or
            TEMPORARILY_REJECTED by case; ArduPilot: FAILED).
    """

    def __init__(self, *, ap: Autopilot, params: dict[str, ParamSpec],
                 scenario_defaults: dict[str, Callable[[Scenario, int], float | int]],
                 kinds: dict[str, str], kind_modes: dict[str, str],
                 quantities: dict[str, Callable[[Params], float]], capabilities: int,
                 version: int, refusal: int | None) -> None:
        self.ap = ap
        self.params = params
        self.scenario_defaults = scenario_defaults
        self.kinds = {ap.custom_mode(name): kind for name, kind in kinds.items()}
        self.kind_modes = {kind: ap.custom_mode(name) for kind, name in kind_modes.items()}
        self.quantities = quantities
        self.capabilities = capabilities
        self.version = version
        self.refusal = refusal

    @property
    def key(self) -> str:
        return self.ap.key

    def defaults(self, scn: Scenario, sysid: int) -> dict[str, tuple[float | int, int,
                                                                     tuple[float, float]]]:
        """name -> (default value, MAV_PARAM_TYPE, accepted range) for one vehicle."""
        out = {}
        for name, spec in self.params.items():
            value = spec.default
            if value is None:
                value = self.scenario_defaults[name](scn, sysid)
            out[name] = (value, spec.ptype, widened_range(spec, value))
        return out

    def kind_of(self, custom_mode: int) -> str | None:
        """The behaviour of mode ``custom_mode`` (None: a mode the simulator does not fly)."""
        return self.kinds.get(custom_mode)

    def mode_for(self, kind: str) -> int:
        """The mode a vehicle enters by itself for behaviour ``kind``."""
        return self.kind_modes[kind]

    def q(self, params: Params, name: str) -> float:
        """A parameter-derived quantity in SI units: ``sp_timeout`` [s], ``disarm_land_s``,
        ``xy_vel_max``, ``cruise`` [m/s], ``acc_hor`` [m/s^2], ``z_up``, ``z_dn``,
        ``tko_speed``, ``land_speed`` [m/s], ``acc_up``, ``acc_dn`` [m/s^2], ``takeoff_alt``,
        ``rtl_alt``, ``acc_rad`` [m]."""
        return float(self.quantities[name](params))

    def battery_events(self, params: Params) -> list[BatteryEvent]:
        """The battery levels that warn or act, most severe first."""
        if self.key == "px4":
            return [
                (3, float(params["BAT_EMERGEN_THR"]), "land", M.MAV_SEVERITY_EMERGENCY,
                 "Emergency battery level, landing"),
                (2, float(params["BAT_CRIT_THR"]), "rtl", M.MAV_SEVERITY_CRITICAL,
                 "Critical battery level, returning"),
                (1, float(params["BAT_LOW_THR"]), None, M.MAV_SEVERITY_WARNING,
                 "Low battery level")]
        cap = max(float(params["BATT_CAPACITY"]), 1.0)
        return [
            (3, float(params["BATT_CRT_MAH"]) / cap,
             ardupilot.BATT_ACTIONS.get(int(params["BATT_FS_CRT_ACT"]), "land"),
             M.MAV_SEVERITY_CRITICAL, "Battery 1 is critical"),
            (2, float(params["BATT_LOW_MAH"]) / cap,
             ardupilot.BATT_ACTIONS.get(int(params["BATT_FS_LOW_ACT"]), "rtl"),
             M.MAV_SEVERITY_WARNING, "Battery 1 is low")]

    def base_mode(self, v: Vehicle) -> int:
        """HEARTBEAT ``base_mode`` as the autopilot builds it."""
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.key == "px4":
            main, _sub = px4.decode_custom_mode(v.mode)
            if main in (px4.MAIN_AUTO, px4.MAIN_OFFBOARD):
                base |= M.MAV_MODE_FLAG_AUTO_ENABLED | M.MAV_MODE_FLAG_GUIDED_ENABLED \
                    | M.MAV_MODE_FLAG_STABILIZE_ENABLED
            elif main == px4.MAIN_POSCTL:
                base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED \
                    | M.MAV_MODE_FLAG_GUIDED_ENABLED
            else:
                base |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        else:  # ArduCopter's GCS_MAVLINK_Copter::base_mode()
            base |= M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            if self.ap.mode_name(v.mode) in ("AUTO", "AUTO_RTL", "RTL", "LOITER", "AVOID_ADSB",
                                             "FOLLOW", "GUIDED", "CIRCLE", "POSHOLD", "BRAKE",
                                             "SMART_RTL"):
                base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if v.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return base


def _p(name: str, scale: float = 1.0) -> Callable[[Params], float]:
    return lambda p: float(p[name]) * scale


SIM_PX4 = SimAutopilot(
    ap=PX4, params=px4.PARAMS,
    scenario_defaults={"MPC_XY_VEL_MAX": lambda s, i: s.vehicle.max_speed_mps,
                       "MPC_ACC_HOR": lambda s, i: s.vehicle.max_accel_mps2,
                       "MPC_XY_CRUISE": lambda s, i: s.vehicle.max_speed_mps,
                       "MAV_SYS_ID": lambda s, i: i},
    kinds={"MANUAL": "manual", "ALTCTL": "manual", "POSCTL": "manual", "ACRO": "manual",
           "STABILIZED": "manual", "RATTITUDE": "manual", "LOITER": "hold",
           "TAKEOFF": "takeoff", "LAND": "land", "RTL": "rtl", "MISSION": "mission",
           "OFFBOARD": "companion"},
    kind_modes={"hold": "LOITER", "takeoff": "TAKEOFF", "land": "LAND", "rtl": "RTL",
                "mission": "MISSION", "companion": "OFFBOARD"},
    quantities={"sp_timeout": _p("COM_OF_LOSS_T"), "disarm_land_s": _p("COM_DISARM_LAND"),
                "xy_vel_max": _p("MPC_XY_VEL_MAX"), "cruise": _p("MPC_XY_CRUISE"),
                "acc_hor": _p("MPC_ACC_HOR"), "z_up": _p("MPC_Z_VEL_MAX_UP"),
                "z_dn": _p("MPC_Z_VEL_MAX_DN"), "tko_speed": _p("MPC_TKO_SPEED"),
                "land_speed": _p("MPC_LAND_SPEED"), "acc_up": _p("MPC_ACC_UP_MAX"),
                "acc_dn": _p("MPC_ACC_DOWN_MAX"), "takeoff_alt": _p("MIS_TAKEOFF_ALT"),
                "rtl_alt": _p("RTL_RETURN_ALT"), "acc_rad": _p("NAV_ACC_RAD")},
    capabilities=px4.CAPABILITIES, version=(1 << 24) | (14 << 16) | (0 << 8) | 255,
    refusal=None)

SIM_ARDUPILOT = SimAutopilot(
    ap=ARDUPILOT, params=ardupilot.PARAMS,
    scenario_defaults={"WPNAV_SPEED": lambda s, i: 100.0 * s.vehicle.max_speed_mps,
                       "WPNAV_ACCEL": lambda s, i: 100.0 * s.vehicle.max_accel_mps2,
                       "SYSID_THISMAV": lambda s, i: i},
    kinds={"STABILIZE": "manual", "ACRO": "manual", "ALT_HOLD": "manual", "POSHOLD": "manual",
           "SPORT": "manual", "DRIFT": "manual", "LOITER": "hold", "BRAKE": "hold",
           "GUIDED": "companion", "AUTO": "mission", "RTL": "rtl", "LAND": "land"},
    kind_modes={"hold": "LOITER", "takeoff": "GUIDED", "land": "LAND", "rtl": "RTL",
                "mission": "AUTO", "companion": "GUIDED"},
    quantities={"sp_timeout": _p("GUID_TIMEOUT"), "disarm_land_s": _p("DISARM_DELAY"),
                "xy_vel_max": _p("WPNAV_SPEED", 0.01),
                "cruise": lambda p: 0.01 * float(p["RTL_SPEED"] or p["WPNAV_SPEED"]),
                "acc_hor": _p("WPNAV_ACCEL", 0.01), "z_up": _p("WPNAV_SPEED_UP", 0.01),
                "z_dn": _p("WPNAV_SPEED_DN", 0.01), "tko_speed": _p("WPNAV_SPEED_UP", 0.01),
                "land_speed": _p("LAND_SPEED", 0.01), "acc_up": _p("PILOT_ACCEL_Z", 0.01),
                "acc_dn": _p("PILOT_ACCEL_Z", 0.01), "takeoff_alt": lambda p: 2.5,
                "rtl_alt": _p("RTL_ALT", 0.01), "acc_rad": _p("WPNAV_RADIUS", 0.01)},
    capabilities=ardupilot.CAPABILITIES, version=ardupilot.VERSION,
    refusal=M.MAV_RESULT_FAILED)

#: ``--autopilot`` name -> simulator personality.
SIM_AUTOPILOTS: dict[str, SimAutopilot] = {"px4": SIM_PX4, "ardupilot": SIM_ARDUPILOT}
