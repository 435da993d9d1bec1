"""mfswarm sim flown by a pymavlink ground station (:class:`support.Link`): telemetry on the
simulated clock, capabilities, parameters, missions, message intervals, take-off, velocity and
position offboard control, the offboard-loss failsafe, landing, and the fast clock.
"""

from __future__ import annotations

import math
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M
from support import Link, LockstepStreamer, SimProcess  # tests/ on sys.path

from sim.mavsim import px4


class Streamer:
    """Streams one setpoint to a vehicle every ``period`` wall seconds from its own thread, as an
    offboard client does: the stream must not depend on how busy the receiving loop is (at
    ``--speed 8`` the 1-s COM_OF_LOSS_T is 125 ms of wall time, so a slow ``wait`` loop on a
    loaded CI machine would otherwise trip the offboard-loss failsafe)."""

    def __init__(self, link: Link, period: float = 0.02) -> None:
        self._link, self._period = link, period
        self._data: bytes | None = None
        self._addr: tuple[str, int] = ("127.0.0.1", 0)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def set(self, msg: M.MAVLink_message | None, addr: tuple[str, int] | None = None) -> None:
        """Stream ``msg`` to ``addr`` from now on (None pauses the stream); sends it once now."""
        with self._lock:
            self._addr = addr or self._addr
            self._data = None if msg is None else msg.pack(self._link.mav)
            if self._data is not None:
                self._link.send_raw(self._data, self._addr)

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            with self._lock:
                if self._data is not None:
                    self._link.send_raw(self._data, self._addr)

    def __enter__(self) -> Streamer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def is_mode(m: M.MAVLink_message, sysid: int, mode: tuple[int, int]) -> bool:
    return (m.get_type() == "HEARTBEAT" and m.get_srcSystem() == sysid
            and px4.decode_custom_mode(m.custom_mode) == mode)


def flight_state(link: Link, sysid: int = 1) -> str:
    """What a failed wait should report: the vehicle's mode, position and its STATUSTEXTs."""
    hb = link.last.get((sysid, "HEARTBEAT"))
    lp = link.last.get((sysid, "LOCAL_POSITION_NED"))
    texts = [m.text for m in link.log if m.get_type() == "STATUSTEXT"][-6:]
    mode = px4.decode_custom_mode(hb.custom_mode) if hb else None
    where = (round(lp.x, 2), round(lp.y, 2), round(lp.z, 2)) if lp else None
    return f"mode {mode}, local position {where}, STATUSTEXT {texts}"


@pytest.mark.timeout(120)
def test_pymavlink_flight_offboard_failsafe_params_mission(tmp_path: Path) -> None:
    gcs = Link()
    speed = 5.0
    with SimProcess("--speed", str(speed), vehicles=2, gcs_port=gcs.port,
                    stats=tmp_path / "stats.json") as sim, Streamer(gcs) as streamer:
        hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 2)
        assert hb.autopilot == M.MAV_AUTOPILOT_PX4 and hb.type == M.MAV_TYPE_QUADROTOR
        assert hb.get_srcComponent() == 1 and hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        gcs.pump(1.0)
        for name in ("SYS_STATUS", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE",
                     "GPS_RAW_INT", "HOME_POSITION", "EXTENDED_SYS_STATE", "BATTERY_STATUS",
                     "ALTITUDE"):
            assert (1, name) in gcs.last, name
        assert gcs.addr[1] == ("127.0.0.1", sim.port(1))  # sent from its autopilot port
        st = gcs.last[(1, "SYS_STATUS")]
        assert st.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
        # the simulated clock runs `speed` times faster
        g1 = gcs.last[(1, "GLOBAL_POSITION_INT")].time_boot_ms
        gcs.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcSystem() == 1
                 and m.time_boot_ms > g1 + 4000, timeout=3)
        # AUTOPILOT_VERSION capabilities via REQUEST_MESSAGE
        assert gcs.command(1, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
        av = gcs.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION")
        for cap in ("MAVLINK2", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED", "PARAM_FLOAT",
                    "MISSION_INT"):
            assert av.capabilities & getattr(M, f"MAV_PROTOCOL_CAPABILITY_{cap}"), cap
        # parameters: read, set, list
        gcs.send(M.MAVLink_param_request_read_message(1, 1, b"COM_OF_LOSS_T", -1), gcs.addr[1])
        pv = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OF_LOSS_T")
        assert pv.param_value == pytest.approx(1.0)
        gcs.send(M.MAVLink_param_set_message(1, 1, b"MIS_TAKEOFF_ALT", 4.0,
                                             M.MAV_PARAM_TYPE_REAL32), gcs.addr[1])
        pv = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT")
        assert pv.param_value == pytest.approx(4.0)
        gcs.send(M.MAVLink_param_request_list_message(1, 1), gcs.addr[1])
        pv = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE")
        gcs.pump(0.5)
        names = {m.param_id for m in gcs.log if m.get_type() == "PARAM_VALUE"}
        assert len(names) == pv.param_count and {"MPC_XY_VEL_MAX", "MPC_ACC_HOR"} <= names
        # mission: empty, then an upload of one item
        gcs.send(M.MAVLink_mission_request_list_message(1, 1, 0), gcs.addr[1])
        assert gcs.wait(lambda m: m.get_type() == "MISSION_COUNT").count == 0
        gcs.send(M.MAVLink_mission_count_message(1, 1, 1, 0), gcs.addr[1])
        req = gcs.wait(lambda m: m.get_type() == "MISSION_REQUEST_INT")
        assert req.seq == 0
        gcs.send(M.MAVLink_mission_item_int_message(1, 1, 0, 6, 16, 0, 1, 0, 0, 0, 0, 598900000,
                                                    106200000, 10.0, 0), gcs.addr[1])
        assert gcs.wait(lambda m: m.get_type() == "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
        gcs.send(M.MAVLink_mission_count_message(1, 1, 0, 0), gcs.addr[1])
        assert gcs.wait(lambda m: m.get_type() == "MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
        # SET_MESSAGE_INTERVAL: ATTITUDE off
        assert gcs.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1) == 0
        gcs.pump(0.3)
        assert not [m for m in gcs.pump(0.6) if m.get_type() == "ATTITUDE"
                    and m.get_srcSystem() == 1]
        # arm, take off (COMMAND_INT for takeoff), to MIS_TAKEOFF_ALT = 4 m
        assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
        gcs.send(M.MAVLink_command_int_message(1, 1, 0, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0,
                                               math.nan, 0, 0, math.nan), gcs.addr[1])
        assert gcs.wait(lambda m: m.get_type() == "COMMAND_ACK").result == 0
        gcs.wait(lambda m: is_mode(m, 1, px4.HOLD) and m.base_mode & 128, timeout=10)
        alt = gcs.last[(1, "GLOBAL_POSITION_INT")].relative_alt
        assert 3500 < alt < 4500
        # OFFBOARD is refused without setpoints
        assert gcs.command(1, M.MAV_CMD_DO_SET_MODE, 1, px4.MAIN_OFFBOARD, 0) == \
            M.MAV_RESULT_TEMPORARILY_REJECTED
        # stream velocity setpoints (north 4 m/s) and switch
        sp = M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 3527, 0, 0, 0, 4.0, 0, 0, 0, 0, 0, 0, 0)
        streamer.set(sp, gcs.addr[1])
        gcs.pump(0.05)
        assert gcs.command(1, M.MAV_CMD_DO_SET_MODE, 1, px4.MAIN_OFFBOARD, 0) == 0
        samples = []
        end = time.monotonic() + 6.0 / speed + 0.5
        while time.monotonic() < end:
            for m in gcs.pump(0.05):
                if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 1:
                    samples.append((m.time_boot_ms / 1000.0, m.vx))
        ptl = gcs.last[(1, "POSITION_TARGET_LOCAL_NED")]
        assert ptl.type_mask == 3527 and ptl.vx == pytest.approx(4.0)
        # accel limit 1 m/s^2 (scenario): v(t) <= v(t0) + a (t - t0); reaches the command
        t0, v0 = samples[0]
        for t, v in samples:
            assert v <= v0 + 1.0 * (t - t0) + 0.15
        assert samples[-1][1] > 3.0
        assert gcs.last[(2, "LOCAL_POSITION_NED")].vx == 0.0  # vehicle 2 untouched
        while samples[-1][1] < 3.95:
            for m in gcs.pump(0.05):
                if m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 1:
                    samples.append((m.time_boot_ms / 1000.0, m.vx))
        # stop streaming: failsafe to hold after COM_OF_LOSS_T, and the vehicle brakes
        streamer.set(None)
        t_stop = samples[-1][0]
        hb = gcs.wait(lambda m: is_mode(m, 1, px4.HOLD), timeout=5)
        lp = gcs.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 1)
        assert 1.0 <= lp.time_boot_ms / 1000 - t_stop < 3.0
        gcs.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 1
                 and abs(m.vx) < 0.1, timeout=8)
        assert any(m.get_type() == "STATUSTEXT" and "offboard" in m.text.lower()
                   for m in gcs.log)
        # body-frame velocity offboard: yaw 0 -> body x = north
        sp = M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, M.MAV_FRAME_BODY_NED, 3527, 0, 0, 0, 0.0, 2.0, 0, 0, 0, 0, 0, 0)
        streamer.set(sp)
        gcs.pump(0.05)
        assert gcs.command(1, M.MAV_CMD_DO_SET_MODE, 1, px4.MAIN_OFFBOARD, 0) == 0
        gcs.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.get_srcSystem() == 1
                 and m.vy > 1.5, timeout=8)
        streamer.set(None)
        # land: auto-disarm after touchdown
        assert gcs.command(1, M.MAV_CMD_NAV_LAND) == 0
        gcs.wait(lambda m: is_mode(m, 1, px4.LAND) and not m.base_mode & 128, timeout=20)
        assert gcs.last[(1, "EXTENDED_SYS_STATE")].landed_state in (
            M.MAV_LANDED_STATE_ON_GROUND, M.MAV_LANDED_STATE_LANDING)
        # RTL command is accepted only when armed
        assert gcs.command(2, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) == \
            M.MAV_RESULT_TEMPORARILY_REJECTED
        sim.stop()
        stats = sim.read_stats()
        assert stats["rx"]["packets"] > 50 and stats["rx"]["garbage_bytes"] == 0
    gcs.close()


@pytest.mark.timeout(60)
def test_offboard_position_setpoint_local_ned() -> None:
    """Position setpoints in LOCAL_NED, then GLOBAL_INT (relative altitude), flown to within
    0.5 m. The setpoints stream from a lockstep participant (one setpoint per tick, --speed max:
    as fast as the two go), so PX4's offboard-loss failsafe keeps its default 1 s however loaded
    the machine is: this test is about position control (the failsafe itself is tested by
    test_pymavlink_flight_offboard_failsafe_params_mission)."""
    gcs = Link()
    with SimProcess("--lockstep", "--lockstep-participants", "1", "--speed", "max", vehicles=1,
                    gcs_port=gcs.port) as sim, LockstepStreamer(1, sim.port(1)) as streamer:
        gcs.wait(lambda m: m.get_type() == "HEARTBEAT")
        assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        # offboard take-off by setpoint: 12 m north, 5 m west, 6 m up, from home
        streamer.set(M.MAVLink_set_position_target_local_ned_message(
            0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b110111111000, 12.0, -5.0, -6.0, *[0.0] * 8))
        gcs.pump(0.2)
        assert gcs.command(1, M.MAV_CMD_DO_SET_MODE, 1, px4.MAIN_OFFBOARD, 0) == 0
        try:
            lp = gcs.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED"
                          and math.dist((m.x, m.y, m.z), (12.0, -5.0, -6.0)) < 0.5
                          and math.hypot(m.vx, m.vy) < 0.3, timeout=15)
        except AssertionError:
            raise AssertionError(f"never reached (12, -5, -6): {flight_state(gcs)}") from None
        assert lp.z == pytest.approx(-6.0, abs=0.5)
        ptl = gcs.last[(1, "POSITION_TARGET_LOCAL_NED")]
        assert (ptl.x, ptl.y, ptl.z) == pytest.approx((12.0, -5.0, -6.0))
        # SET_POSITION_TARGET_GLOBAL_INT: back over home, 3 m above it
        home = gcs.last[(1, "HOME_POSITION")]
        streamer.set(M.MAVLink_set_position_target_global_int_message(
            0, 1, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b110111111000, home.latitude,
            home.longitude, 3.0, *[0.0] * 8))
        try:
            gcs.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED"
                     and math.dist((m.x, m.y, m.z), (0.0, 0.0, -3.0)) < 0.5, timeout=15)
        except AssertionError:
            raise AssertionError(f"never got back over home: {flight_state(gcs)}") from None
        # still under offboard control: the stream never lapsed
        assert is_mode(gcs.wait(lambda m: m.get_type() == "HEARTBEAT"), 1, px4.OFFBOARD)
    gcs.close()


@pytest.mark.timeout(60)
def test_mission_upload_and_flight() -> None:
    from mfbase.geo import EARTH_RADIUS_M

    gcs = Link()
    with SimProcess("--speed", "8", vehicles=1, gcs_port=gcs.port):
        home = gcs.wait(lambda m: m.get_type() == "HOME_POSITION")
        ap = gcs.addr[1]
        lat = home.latitude + int(round(math.degrees(20.0 / EARTH_RADIUS_M) * 1e7))
        rel = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        items = [(M.MAV_CMD_NAV_TAKEOFF, home.latitude, home.longitude),
                 (M.MAV_CMD_NAV_WAYPOINT, lat, home.longitude),
                 (M.MAV_CMD_NAV_LAND, lat, home.longitude)]
        assert gcs.command(1, M.MAV_CMD_MISSION_START) == M.MAV_RESULT_DENIED  # no mission yet
        gcs.send(M.MAVLink_mission_count_message(1, 1, len(items), 0), ap)
        assert gcs.wait(lambda m: m.get_type() == "MISSION_REQUEST_INT").seq == 0
        # unanswered, the request is repeated (as PX4 does)
        req = gcs.wait(lambda m: m.get_type() == "MISSION_REQUEST_INT", timeout=2.0)
        assert req.seq == 0
        while True:
            cmd, la, lo = items[req.seq]
            gcs.send(M.MAVLink_mission_item_int_message(1, 1, req.seq, rel, cmd, 0, 1, 0, 0, 0,
                                                        math.nan, la, lo, 5.0, 0), ap)
            req = gcs.wait(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"))
            if req.get_type() == "MISSION_ACK":
                break
        assert req.type == M.MAV_MISSION_ACCEPTED
        gcs.send(M.MAVLink_mission_request_list_message(1, 1, 0), ap)
        assert gcs.wait(lambda m: m.get_type() == "MISSION_COUNT").count == 3
        assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0
        assert gcs.command(1, M.MAV_CMD_MISSION_START) == 0
        gcs.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and abs(m.x - 20.0) < 1.0
                 and abs(m.z + 5.0) < 0.5, timeout=15)
        gcs.wait(lambda m: is_mode(m, 1, px4.LAND) and not m.base_mode & 128, timeout=15)
        assert abs(gcs.last[(1, "LOCAL_POSITION_NED")].x - 20.0) < 1.0
    gcs.close()


@pytest.mark.timeout(90)
def test_fast_clock_runs_the_900_s_scenario_on_simulated_time(tmp_path: Path) -> None:
    """--speed 120 --duration 900: the simulator stops by itself after 900 simulated seconds,
    and every MAVLink timestamp is on the simulated clock. (How fast that is in wall time is
    measured by bench/bench_mavsim.py, not asserted here.)"""
    sink = Link()
    t0 = time.monotonic()
    with SimProcess("--speed", "120", "--duration", "900", "--rate", "ATTITUDE=2", "--rate",
                    "LOCAL_POSITION_NED=1", vehicles=10, gcs_port=sink.port,
                    stats=tmp_path / "s.json") as sim:
        last = 0
        while time.monotonic() - t0 < 40:
            running = sim.proc.poll() is None
            for m in sink.pump(0.2):  # after the exit too: what is still queued in the socket
                if m.get_type() == "GLOBAL_POSITION_INT":
                    last = max(last, m.time_boot_ms)
            sink.log.clear()
            if not running:
                break
        assert sim.proc.wait(5) == 0
        st = sim.read_stats()
        wall = time.monotonic() - t0
    assert st["sim_time_s"] >= 900
    # MAVLink timestamps are on the simulated clock: the newest one heard is far beyond the
    # wall time since start, and never beyond the simulated time. Not ">= 890 s": at 120x the
    # telemetry is ~1 MB/s and a loaded test process can lose the last datagrams to a full
    # socket buffer (CI did once: 876 s).
    assert 10 * wall * 1000 < last <= st["sim_time_s"] * 1000 + 1, (last, wall)
    sink.close()
