"""Issue 15 point 1: ArduPilot Copter vehicles in ``mfswarm sim --autopilot ardupilot``.

In process and on simulated time (the world of tests/test_hardening_mavsim.py, stepped by hand):
the HEARTBEAT, the modes from pymavlink's table, arming refusals, MAV_CMD_NAV_TAKEOFF in GUIDED,
GUIDED velocity and GUID_TIMEOUT, WPNAV_SPEED, FS_GCS_ENABLE and the parameter set. The shared
personality (mfbase.autopilots) is checked against pymavlink's tables. MAVProxy and MAVSDK
against a simulator process are in tests/test_ardupilot_clients.py.
"""

from __future__ import annotations

import math

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M
from test_hardening_mavsim import command, feed, mark, run, sent
from test_hardening_mavsim import make_world as hardening_world

from mfbase.autopilots import ARDUPILOT, PX4, of_heartbeat, parse_autopilots
from sim.mavsim import World
from sim.mavsim.ardupilot import PARAMS as AP_PARAMS
from sim.mavsim.params import decode_param, encode_param

ACM = mavutil.mode_mapping_byname(M.MAV_TYPE_QUADROTOR)
FAILED, ACCEPTED = M.MAV_RESULT_FAILED, M.MAV_RESULT_ACCEPTED
VEL_ONLY = 3527


def make_world(autopilot: str = "ardupilot", vehicles: int = 2) -> World:
    return hardening_world(vehicles, autopilot=autopilot)


def heartbeat(w: World, sysid: int = 1) -> M.MAVLink_message:
    return w.vehicles[sysid - 1].msg_heartbeat(w.sim_t)


def set_mode(w: World, name: str, sysid: int = 1) -> int:
    return command(w, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ACM[name],
                   sysid=sysid)


def velocity(w: World, vn: float, ve: float, vd: float = 0.0, sysid: int = 1) -> None:
    feed(w, M.MAVLink_set_position_target_local_ned_message(
        0, sysid, 1, M.MAV_FRAME_LOCAL_NED, VEL_ONLY, 0, 0, 0, vn, ve, vd, 0, 0, 0, 0, 0), sysid)


def airborne(w: World, alt: float = 15.0, sysid: int = 1,
             gcs_hb: M.MAVLink_message | None = None) -> None:
    """GUIDED, arm, take off to ``alt`` m and wait until there (feeding ``gcs_hb`` every
    second if given)."""
    assert set_mode(w, "GUIDED", sysid) == ACCEPTED
    assert command(w, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, sysid=sysid) == ACCEPTED
    assert command(w, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, alt,
                   sysid=sysid) == ACCEPTED
    for _ in range(int(alt / 2.5 + 4.0)):
        if gcs_hb is not None:
            feed(w, gcs_hb, sysid)
        run(w, 1.0)
    assert w.alt[sysid - 1] == pytest.approx(alt, abs=0.2)


def test_personality_tables_are_pymavlinks() -> None:
    """Mode names and numbers come from pymavlink's mavutil, both ways, for both autopilots."""
    for num, name in mavutil.mode_mapping_acm.items():
        assert ARDUPILOT.mode_name(num) == name and ARDUPILOT.custom_mode(name) == num
    for name, (_base, main, sub) in mavutil.px4_map.items():
        cm = PX4.custom_mode(name)
        assert cm == (main << 16) | (sub << 24 if main == 4 else 0)
        assert PX4.mode_name(cm) == mavutil.interpret_px4_mode(0, cm) == name
    assert ARDUPILOT.set_mode_params("GUIDED") == (1.0, 4.0, 0.0)
    assert PX4.set_mode_params("OFFBOARD") == (1.0, 6.0, 0.0)
    assert ARDUPILOT.mode_from_command(1, 4, 0) == 4 and ARDUPILOT.mode_from_command(0, 4, 0) \
        is None and ARDUPILOT.mode_from_command(1, 12, 0) is None  # 12 is no ArduCopter mode
    assert ARDUPILOT.takeoff_param7(15.0, 100.0) == 15.0 and PX4.takeoff_param7(15, 100) == 115
    assert [a.key for a in parse_autopilots("px4,ardupilot", 5)] == \
        ["px4", "ardupilot", "px4", "ardupilot", "px4"]
    with pytest.raises(ValueError, match="unknown autopilot 'apm'"):
        parse_autopilots("px4,apm", 2)


def test_heartbeat_boot_mode_and_base_mode_as_arducopter() -> None:
    w = make_world()
    hb = heartbeat(w)
    assert of_heartbeat(hb) is ARDUPILOT
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == M.MAV_TYPE_QUADROTOR
    assert mavutil.mode_string_v10(hb) == "STABILIZE" and hb.system_status == M.MAV_STATE_STANDBY
    assert hb.base_mode == (M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                            | M.MAV_MODE_FLAG_STABILIZE_ENABLED
                            | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)
    assert set_mode(w, "GUIDED") == ACCEPTED
    assert command(w, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    hb = heartbeat(w)
    assert mavutil.mode_string_v10(hb) == "GUIDED" and hb.system_status == M.MAV_STATE_ACTIVE
    assert hb.base_mode & M.MAV_MODE_FLAG_GUIDED_ENABLED and hb.base_mode & \
        M.MAV_MODE_FLAG_SAFETY_ARMED
    # a mixed fleet: vehicle 2 is PX4 (its own HEARTBEAT, modes and parameters)
    mixed = make_world("ardupilot,px4")
    assert of_heartbeat(heartbeat(mixed, 1)) is ARDUPILOT
    hb2 = heartbeat(mixed, 2)
    assert of_heartbeat(hb2) is PX4 and mavutil.mode_string_v10(hb2) == "LOITER"
    assert "GUID_TIMEOUT" in mixed.vehicles[0].params and "COM_OF_LOSS_T" in \
        mixed.vehicles[1].params


def test_arming_refused_outside_armable_modes_and_without_position() -> None:
    """ArduCopter refuses to arm in RTL, LAND and AUTO (FAILED + 'Arm: Mode not armable'),
    and in GUIDED without a position estimate; arming in STABILIZE or GUIDED works."""
    w = make_world()
    for mode in ("RTL", "LAND"):
        assert set_mode(w, mode) == ACCEPTED
        m0 = mark(w)
        assert command(w, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == FAILED
        texts = [m.text for m in sent(w, 1, m0, None) if m.get_type() == "STATUSTEXT"]
        assert "Arm: Mode not armable" in texts
    assert set_mode(w, "AUTO") == FAILED  # no mission
    assert set_mode(w, "STABILIZE") == ACCEPTED
    assert command(w, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    assert command(w, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == ACCEPTED
    v = w.vehicles[0]
    v.inject("gps", 0.0, w.sim_t)
    assert set_mode(w, "GUIDED") == FAILED  # GUIDED needs a position
    assert command(w, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == FAILED  # pre-arm: no position
    assert command(w, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 2989) == ACCEPTED  # ArduPilot's force


def test_takeoff_only_in_guided_to_param7_above_home() -> None:
    w = make_world()
    assert command(w, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED  # STABILIZE
    assert command(w, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 15) == FAILED  # not GUIDED
    assert command(w, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == ACCEPTED
    assert set_mode(w, "GUIDED") == ACCEPTED
    assert command(w, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 15) == FAILED  # not armed
    airborne(w, 15.0)
    assert mavutil.mode_string_v10(heartbeat(w)) == "GUIDED"  # the takeoff stays in GUIDED
    assert command(w, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 30) == FAILED  # already flying
    assert command(w, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == FAILED  # not landed
    run(w, 10.0)
    assert w.alt[0] == pytest.approx(15.0, abs=0.2)  # and holds there


def test_guided_velocity_lapses_after_guid_timeout_and_wpnav_speed_limits() -> None:
    w = make_world()
    v = w.vehicles[0]
    velocity(w, 0.0, 3.0)  # outside GUIDED / on the ground: ignored
    assert w.counters["setpoints_ignored_not_guided"] == 1
    airborne(w)
    x0 = v.x
    for _ in range(50):  # 5 s of a 3 m/s eastward stream at 10 Hz
        velocity(w, 0.0, 3.0)
        run(w, 0.1)
    assert w.vel[0, 0] == pytest.approx(3.0, abs=0.05) and v.x > x0 + 8
    run(w, 2.5)  # within GUID_TIMEOUT (3 s): still flying the last velocity
    assert w.vel[0, 0] == pytest.approx(3.0, abs=0.05)
    run(w, 12.0)  # after it the vehicle brakes (1 m/s^2), stops and holds, still in GUIDED
    assert math.hypot(*w.vel[0]) < 0.05
    x_stop = v.x
    run(w, 5.0)
    assert abs(v.x - x_stop) < 0.1 and w.alt[0] == pytest.approx(15.0, abs=0.3)
    assert mavutil.mode_string_v10(heartbeat(w)) == "GUIDED"
    # WPNAV_SPEED [cm/s] caps the horizontal speed
    m0 = mark(w)
    feed(w, M.MAVLink_param_set_message(1, 1, b"WPNAV_SPEED", 150.0, M.MAV_PARAM_TYPE_REAL32))
    pv = [m for m in sent(w, 1, m0, None) if m.get_type() == "PARAM_VALUE"]
    assert pv and pv[-1].param_value == 150.0
    for _ in range(60):
        velocity(w, 0.0, 3.0)
        run(w, 0.1)
    assert w.vel[0, 0] == pytest.approx(1.5, abs=0.05)
    # leaving GUIDED (by SET_MODE, as older ground stations do): LOITER holds, setpoints are
    # ignored there
    feed(w, M.MAVLink_set_mode_message(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ACM["LOITER"]))
    assert mavutil.mode_string_v10(heartbeat(w)) == "LOITER"
    n = w.counters["setpoints_ignored_not_guided"]
    velocity(w, 0.0, 3.0)
    assert w.counters["setpoints_ignored_not_guided"] == n + 1


def test_fs_gcs_enable_returns_or_lands_on_ground_station_silence() -> None:
    """FS_GCS_ENABLE (0 by default, as ArduCopter): with 1 the vehicle returns (RTL) once the
    ground station (sysid 255) has been silent FS_GCS_TIMEOUT s; with 5 it lands; it is cleared
    when the HEARTBEAT comes back."""
    gcs_hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                         M.MAV_STATE_ACTIVE, 3)
    for value, mode in ((0, "GUIDED"), (1, "RTL"), (5, "LAND")):
        w = make_world()
        feed(w, M.MAVLink_param_set_message(1, 1, b"FS_GCS_ENABLE", float(value),
                                            M.MAV_PARAM_TYPE_INT8))
        assert w.vehicles[0].params["FS_GCS_ENABLE"] == value
        airborne(w, gcs_hb=gcs_hb)
        feed(w, gcs_hb)
        run(w, 4.5)  # FS_GCS_TIMEOUT is 5 s
        assert mavutil.mode_string_v10(heartbeat(w)) == "GUIDED"
        m0 = mark(w)
        run(w, 1.0)
        assert mavutil.mode_string_v10(heartbeat(w)) == mode
        texts = [m.text for m in sent(w, 1, m0, None) if m.get_type() == "STATUSTEXT"]
        if value:
            assert f"GCS Failsafe On: {mode}" in texts
            assert heartbeat(w).system_status == M.MAV_STATE_CRITICAL
            feed(w, gcs_hb)
            run(w, 0.1)
            assert heartbeat(w).system_status == M.MAV_STATE_ACTIVE
        else:
            assert not any("Failsafe" in t for t in texts)


def test_parameters_a_gcs_reads_with_ranges_and_c_cast_encoding() -> None:
    w = make_world()
    m0 = mark(w, 2)
    feed(w, M.MAVLink_param_request_list_message(2, 1), 2)
    pv = {m.param_id: m for m in sent(w, 2, m0) if m.get_type() == "PARAM_VALUE"}
    assert set(pv) == set(AP_PARAMS) and {m.param_count for m in pv.values()} == {len(AP_PARAMS)}
    for name in ("SYSID_THISMAV", "FRAME_CLASS", "ARMING_CHECK", "GUID_TIMEOUT", "FS_GCS_ENABLE",
                 "WPNAV_SPEED", "RTL_ALT"):
        assert name in pv
    # integers travel as float values (ArduPilot), not byte-wise (PX4)
    assert pv["SYSID_THISMAV"].param_value == 2.0 and pv["FRAME_CLASS"].param_value == 1.0
    assert pv["RTL_ALT"].param_value == 1500.0 and pv["GUID_TIMEOUT"].param_value == 3.0
    assert pv["WPNAV_SPEED"].param_value == pytest.approx(100.0 * w.cfg.scenario.vehicle.
                                                          max_speed_mps)
    assert decode_param(encode_param(7, M.MAV_PARAM_TYPE_INT8, False), M.MAV_PARAM_TYPE_INT8,
                        False) == 7
    # out of range, non-finite and read-only values are refused; the value is echoed unchanged
    for name, value in (("GUID_TIMEOUT", 9.0), ("FS_GCS_ENABLE", 12.0), ("RTL_ALT", -5.0),
                        ("WPNAV_SPEED", math.nan), ("SYSID_THISMAV", 7.0)):
        before = w.vehicles[0].params[name]
        m0 = mark(w)
        feed(w, M.MAVLink_param_set_message(1, 1, name.encode(), value,
                                            w.vehicles[0].param_types[name]))
        assert w.vehicles[0].params[name] == before, name
        echo = [m for m in sent(w, 1, m0, None) if m.get_type() == "PARAM_VALUE"]
        assert echo and echo[-1].param_value == float(before)
    assert w.counters["param_set_refused"] == 5
    feed(w, M.MAVLink_param_set_message(1, 1, b"RTL_ALT", 3000.0, M.MAV_PARAM_TYPE_INT32))
    assert w.vehicles[0].params["RTL_ALT"] == 3000


def test_rtl_climbs_to_rtl_alt_returns_lands_and_disarms() -> None:
    w = make_world()
    v = w.vehicles[0]
    airborne(w, 10.0)
    for _ in range(100):
        velocity(w, 2.0, 0.0)
        run(w, 0.1)
    assert math.hypot(v.x - v.home[0], v.y - v.home[1]) > 15
    assert command(w, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == ACCEPTED
    assert mavutil.mode_string_v10(heartbeat(w)) == "RTL"
    run(w, 10.0)
    assert w.alt[0] == pytest.approx(15.0, abs=0.6)  # RTL_ALT 1500 cm
    run(w, 90.0)
    assert w.alt[0] == 0.0 and math.hypot(v.x - v.home[0], v.y - v.home[1]) < 1.0
    run(w, 11.0)  # DISARM_DELAY 10 s after touchdown
    assert not v.armed


@pytest.mark.parametrize("command", ["sim", "demo"])
def test_bad_autopilot_is_refused_in_one_line(command: str,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    """``--autopilot`` of ``mfswarm sim`` and ``mfswarm demo``: an unknown name exits 2 with
    one line naming it and the accepted values, before anything starts."""
    from test_hardening_commands import one_line

    from gcs.cli import register as gcs_register
    from mfbase.cliutil import standalone
    from sim.cli_mavsim import register as sim_register

    register = sim_register if command == "sim" else gcs_register
    argv = [command, "--vehicles", "2", "--autopilot", "px4,apm"]
    if command == "demo":
        argv.append("--headless")
    assert standalone(register, argv) == 2
    one_line(capsys, "--autopilot 'px4,apm'", "unknown autopilot 'apm'", "px4 or ardupilot")
