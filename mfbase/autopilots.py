"""Autopilot personalities: how PX4 and ArduPilot Copter name their modes and take commands.

One place for what differs between the two autopilots a companion computer or a ground station
talks to, so that the simulator (:mod:`sim.mavsim`), the onboard node and the ground station decode
and request modes the same way, with the mode tables of pymavlink's ``mavutil`` (``px4_map`` and
``interpret_px4_mode`` for PX4, ``mode_mapping_acm`` for ArduCopter) rather than copies:

* **PX4**: ``custom_mode`` = main mode << 16 | sub mode << 24 (px4_custom_mode.h); the companion
  computer flies OFFBOARD (entered only while setpoints flow; left after COM_OF_LOSS_T without
  them); MAV_CMD_DO_SET_MODE param2/param3 = main/sub mode; MAV_CMD_NAV_TAKEOFF's param7 is an
  altitude AMSL [m]; integer parameters travel byte-wise in PARAM_VALUE's float.
* **ArduPilot Copter**: ``custom_mode`` = the mode number (GUIDED 4, LOITER 5, RTL 6, LAND 9,
  STABILIZE 0 ...); the companion computer flies GUIDED (setpoints are ignored in any other mode;
  a velocity setpoint lapses after GUID_TIMEOUT and the vehicle stops); DO_SET_MODE param2 = the
  mode number; NAV_TAKEOFF's param7 is an altitude above home [m] and needs GUIDED; integer
  parameters travel as float values (a C cast).

Mode names are pymavlink's (``OFFBOARD``, ``LOITER``, ``GUIDED`` ...). :func:`of_heartbeat` tells
which personality a HEARTBEAT comes from.
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

M = mavlink

_PX4_AUTO = mavutil.PX4_CUSTOM_MAIN_MODE_AUTO
#: PX4 (main, sub) -> pymavlink's mode name; AUTO.READY, which px4_map lacks, added by its constant.
_PX4_BY_PAIR: dict[tuple[int, int], str] = {
    (main, sub if main == _PX4_AUTO else 0): name
    for name, (_base, main, sub) in mavutil.px4_map.items()}
_PX4_BY_PAIR[(_PX4_AUTO, mavutil.PX4_CUSTOM_SUB_MODE_AUTO_READY)] = "READY"
_PX4_BY_NAME = {name: pair for pair, name in _PX4_BY_PAIR.items()}
#: ArduCopter mode number -> name (pymavlink) and back.
_ACM_BY_NUMBER: dict[int, str] = dict(mavutil.mode_mapping_acm)
_ACM_BY_NAME = {name: num for num, name in _ACM_BY_NUMBER.items()}


@dataclass(frozen=True)
class Autopilot:
    """What a companion computer or a ground station needs to know about one autopilot family.

    Attributes:
        key: the command-line name (``px4``, ``ardupilot``).
        label: the human name.
        autopilot: HEARTBEAT ``autopilot`` (MAV_AUTOPILOT_*).
        companion_mode: the mode in which the vehicle follows a companion's setpoints.
        hold_mode: the mode a companion asks for when it stops commanding (hold position).
        takeoff_amsl: MAV_CMD_NAV_TAKEOFF's param7 is AMSL (True) or above home (False).
        takeoff_mode: the mode a takeoff command needs (None: any; PX4 enters AUTO.TAKEOFF).
        bytewise_params: integer parameters are sent byte-wise in PARAM_VALUE's float field.
        setpoint_timeout_param: the parameter after which setpoints lapse [s].
    """

    key: str
    label: str
    autopilot: int
    companion_mode: str
    hold_mode: str
    takeoff_amsl: bool
    takeoff_mode: str | None
    bytewise_params: bool
    setpoint_timeout_param: str

    # -- modes ------------------------------------------------------------------------------
    def mode_names(self) -> list[str]:
        """Every mode name this autopilot knows (pymavlink's table)."""
        return list(_PX4_BY_NAME if self.key == "px4" else _ACM_BY_NAME)

    def mode_name(self, custom_mode: int) -> str:
        """pymavlink's name of HEARTBEAT ``custom_mode`` (``AUTO.<sub>``, ``mode<n>`` if
        unknown)."""
        cm = int(custom_mode)
        if self.key == "px4":
            main, sub = px4_pair(cm)
            name = _PX4_BY_PAIR.get((main, sub if main == _PX4_AUTO else 0))
            if name is None:
                return f"AUTO.{sub}" if main == _PX4_AUTO else f"mode{main}"
            return name
        return _ACM_BY_NUMBER.get(cm, f"mode{cm}")

    def custom_mode(self, name: str) -> int:
        """HEARTBEAT ``custom_mode`` of mode ``name`` (KeyError if this autopilot has none)."""
        if self.key == "px4":
            main, sub = _PX4_BY_NAME[name]
            return (main << 16) | (sub << 24)
        return _ACM_BY_NAME[name]

    def is_mode(self, custom_mode: int, name: str) -> bool:
        """Whether ``custom_mode`` is mode ``name`` (for PX4 the sub mode counts only in AUTO)."""
        return self.mode_name(custom_mode) == name

    def set_mode_params(self, name: str) -> tuple[float, float, float]:
        """MAV_CMD_DO_SET_MODE param1..3 that ask for mode ``name``."""
        flag = float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        if self.key == "px4":
            main, sub = _PX4_BY_NAME[name]
            return flag, float(main), float(sub)
        return flag, float(_ACM_BY_NAME[name]), 0.0

    def mode_from_command(self, p1: int, p2: int, p3: int) -> int | None:
        """The ``custom_mode`` MAV_CMD_DO_SET_MODE with params 1..3 asks for, or None if it
        names no mode of this autopilot (or lacks MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)."""
        if not int(p1) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        if self.key == "px4":
            main, sub = int(p2), int(p3)
            name = _PX4_BY_PAIR.get((main, sub if main == _PX4_AUTO else 0))
            return None if name is None else self.custom_mode(name)
        return int(p2) if int(p2) in _ACM_BY_NUMBER else None

    def mode_from_set_mode(self, base_mode: int, custom_mode: int) -> int | None:
        """The ``custom_mode`` a SET_MODE message asks for (None: no mode of ours)."""
        if self.key == "px4":
            return self.mode_from_command(base_mode, *px4_pair(custom_mode))
        return self.mode_from_command(base_mode, custom_mode, 0)

    def takeoff_param7(self, alt_above_home_m: float, home_amsl_m: float) -> float:
        """MAV_CMD_NAV_TAKEOFF param7 for a target ``alt_above_home_m`` above a home at
        ``home_amsl_m`` AMSL."""
        return alt_above_home_m + home_amsl_m if self.takeoff_amsl else alt_above_home_m


PX4 = Autopilot(key="px4", label="PX4", autopilot=M.MAV_AUTOPILOT_PX4,
                companion_mode="OFFBOARD", hold_mode="LOITER", takeoff_amsl=True, takeoff_mode=None,
                bytewise_params=True, setpoint_timeout_param="COM_OF_LOSS_T")
ARDUPILOT = Autopilot(key="ardupilot", label="ArduPilot", autopilot=M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                      companion_mode="GUIDED", hold_mode="LOITER", takeoff_amsl=False,
                      takeoff_mode="GUIDED",
                      bytewise_params=False, setpoint_timeout_param="GUID_TIMEOUT")
#: Command-line name -> personality.
AUTOPILOTS: dict[str, Autopilot] = {a.key: a for a in (PX4, ARDUPILOT)}
_BY_MAV_AUTOPILOT = {a.autopilot: a for a in AUTOPILOTS.values()}


def px4_pair(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a PX4 ``custom_mode`` (main mode bits 16-23, sub mode bits 24-31)."""
    cm = int(custom_mode)
    return (cm >> 16) & 0xFF, (cm >> 24) & 0xFF


def of_heartbeat(msg: object) -> Autopilot | None:
    """The personality a HEARTBEAT's ``autopilot`` field names (None: neither PX4 nor
    ArduPilot, e.g. a ground station or an onboard computer)."""
    return _BY_MAV_AUTOPILOT.get(getattr(msg, "autopilot", None))


def parse_autopilots(text: str, vehicles: int) -> tuple[Autopilot, ...]:
    """``--autopilot`` value -> one personality per vehicle: one name for all (``px4``,
    ``ardupilot``), or a comma-separated list repeated over the fleet (``px4,ardupilot``:
    odd sysids PX4, even ones ArduPilot). Raises ValueError naming the bad entry."""
    names = [t.strip().lower() for t in text.split(",")]
    bad = [n for n in names if n not in AUTOPILOTS]
    if bad or not names:
        raise ValueError(f"unknown autopilot {bad[0] if bad else text!r}: expected "
                         f"{' or '.join(AUTOPILOTS)}, or a comma-separated list of them")
    return tuple(AUTOPILOTS[names[i % len(names)]] for i in range(vehicles))
