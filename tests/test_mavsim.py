"""mfswarm sim (issue 4): the MAVLink vehicle simulator driven by MAVSDK and pymavlink.

Every test starts the simulator as a separate process (`python -m sim.mavsim`) on loopback UDP
with a random port base, and bounds its time. Helpers first, then the tests. One file (about 960
lines) because the tests share those helpers (the pymavlink client Link, the setpoint Streamer, the
PX4 mode checks), which exist for this simulator's protocol only.
"""

from __future__ import annotations

import json
import math
import random
import select
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M
from support import SimProcess  # tests/ on sys.path

from mfbase.mavlink import Encoder
from mfbase.ports import autopilot_port, check_plan, swarm_port
from sim.flighttest import free_port as free_udp_port
from sim.mavsim import px4
from sim.mavsim.config import parse_fault

ROOT = Path(__file__).resolve().parents[1]


class Link:
    """A pymavlink endpoint on a UDP socket (a GCS, an onboard node or a radio member)."""

    def __init__(self, sysid: int = 255, compid: int = 190, port: int = 0,
                 key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.port = self.sock.getsockname()[1]
        self.enc = Encoder(sysid, compid, key)  # sequence numbers, signing with ``key``
        self.mav = self.enc.mav
        # received with pymavlink's own parser: an oracle independent of mfbase.mavlink's
        self.rx = M.MAVLink(None, 0, 0)
        self.rx.robust_parsing = True
        self.addr: dict[int, tuple[str, int]] = {}
        self.last: dict[tuple[int, str], M.MAVLink_message] = {}
        self.log: list[M.MAVLink_message] = []
        self.pending: list[M.MAVLink_message] = []  # received but not yet examined by wait()

    def send(self, msg: M.MAVLink_message, addr: tuple[str, int]) -> None:
        self.sock.sendto(self.enc.pack(msg), addr)

    def send_raw(self, data: bytes, addr: tuple[str, int]) -> None:
        self.sock.sendto(data, addr)

    def pump(self, seconds: float) -> list[M.MAVLink_message]:
        """Receive for ``seconds``; return the messages."""
        out = []
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            r, _, _ = select.select([self.sock], [], [], left)
            if not r:
                break
            data, a = self.sock.recvfrom(65535)
            for m in self.rx.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    continue
                self.addr.setdefault(m.get_srcSystem(), a)
                self.last[(m.get_srcSystem(), m.get_type())] = m
                out.append(m)
        self.log.extend(out)
        return out

    def wait(self, pred: Callable[[M.MAVLink_message], bool], timeout: float = 10.0,
             tick: Callable[[], None] | None = None) -> M.MAVLink_message:
        """Receive until a message satisfies ``pred``; ``tick`` runs every 50 ms meanwhile."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if tick is not None:
                tick()
            batch = self.pending + self.pump(0.05)
            self.pending = []
            for i, m in enumerate(batch):
                if pred(m):
                    self.pending = batch[i + 1:]
                    return m
        raise AssertionError("timed out waiting for a message")

    def command(self, sysid: int, cmd: int, *params: float, addr: tuple[str, int] | None = None,
                timeout: float = 5.0, compid: int = 1) -> int:
        """COMMAND_LONG to ``sysid``; return the COMMAND_ACK result."""
        p = list(params) + [0.0] * (7 - len(params))
        self.send(M.MAVLink_command_long_message(sysid, compid, cmd, 0, *p),
                  addr or self.addr[sysid])
        ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd
                        and m.get_srcSystem() == sysid, timeout)
        return ack.result

    def close(self) -> None:
        self.sock.close()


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


def custom_mode(main: int, sub: int = 0) -> int:
    return px4.custom_mode(main, sub)


def is_mode(m: M.MAVLink_message, sysid: int, mode: tuple[int, int]) -> bool:
    return (m.get_type() == "HEARTBEAT" and m.get_srcSystem() == sysid
            and px4.decode_custom_mode(m.custom_mode) == mode)


# ------------------------------------------------------------------------------------ unit tests


def test_gcs_destination_parsing() -> None:
    """--gcs goes through the one connection-string parser; only UDP destinations pass, and
    each refusal names the text and the form to use."""
    from mfbase.errors import MfswarmError
    from sim.mavsim.config import parse_endpoint

    assert parse_endpoint("udp:127.0.0.1:14550") == ("127.0.0.1", 14550)
    assert parse_endpoint("udpout:10.0.0.2:14551") == ("10.0.0.2", 14551)
    assert parse_endpoint(" localhost:14550 ") == ("127.0.0.1", 14550)  # resolved once
    for bad, why in (("udp:nohost", "missing HOST:PORT"), ("udp::14550", "no HOST"),
                     ("localhost:x", "'x' is not a number"), ("udp:h:99999", "outside 1..65535"),
                     ("udpin:0.0.0.0:14550", "sends telemetry there"),
                     ("serial:/dev/ttyS0", "sends telemetry there")):
        with pytest.raises(MfswarmError) as e:
            parse_endpoint(bad)
        assert why in str(e.value) and repr(bad) in str(e.value) and "udp:HOST:PORT" in str(e.value)


def test_port_plan_has_no_collisions_up_to_250() -> None:
    ports = {autopilot_port(s) for s in range(1, 251)} | {swarm_port()}
    assert len(ports) == 251
    assert 14550 not in ports
    check_plan(14600, 250, [14550])
    with pytest.raises(Exception, match="collides"):
        check_plan(14500, 250, [14550])
    with pytest.raises(ValueError):
        autopilot_port(251)


def test_custom_mode_encoding_and_fault_spec() -> None:
    assert px4.custom_mode(px4.MAIN_OFFBOARD, 0) == 6 << 16
    assert px4.decode_custom_mode(px4.custom_mode(4, 3)) == (4, 3)
    f = parse_fault("30@link=5:2-3", 4)
    assert (f.at_s, f.kind, f.sysids, f.value) == (30.0, "link", (2, 3), 5.0)
    assert parse_fault("battery:all", 2).value == 0.06
    with pytest.raises(Exception, match="KIND"):
        parse_fault("explode:1", 2)
    assert px4.decode_param(px4.encode_param(7, px4.INT32), px4.INT32) == 7


def test_cli_rejects_bad_input_with_exit_code_2() -> None:
    for bad, word in ((["--vehicles", "300"], "--vehicles"), (["--gcs", "udp:nohost"], "--gcs"),
                      (["--fault", "boom:1"], "--fault"), (["--speed", "0"], "--speed"),
                      (["--signing-key", "/nonexistent/key"], "--signing-key")):
        r = subprocess.run([sys.executable, "-m", "sim.mavsim", *bad], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (bad, r.stderr)
        assert word in r.stderr and "error" in r.stderr


# ------------------------------------------------------------------------------------ pymavlink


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
def test_onboard_port_rss_and_faults() -> None:
    gcs = Link()
    with SimProcess("--speed", "4", "--rss-hz", "2", vehicles=3, gcs_port=gcs.port,
                    ) as sim:
        onboard = Link(sysid=2, compid=191)
        ap = ("127.0.0.1", sim.port(2))
        onboard.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER,
                                                 M.MAV_AUTOPILOT_INVALID, 0, 0xFFFFFFFF, 0, 3), ap)
        rss = onboard.wait(lambda m: m.get_type() == "DEBUG_VECT" and m.name == "RSS")
        gp = onboard.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT")
        assert {m.get_srcSystem() for m in onboard.log} == {2}
        assert math.isfinite(rss.z) and -60 < rss.z < 25
        assert 0 <= rss.x <= 1000 and 0 <= rss.y <= 1000 and gp.lat > 0
        # the onboard node's heartbeat is forwarded to the GCS (PX4 MAVLink routing)
        gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191)
        # a command to the onboard node (compid 191) through the vehicle's link is routed to it
        gcs.send(M.MAVLink_command_long_message(2, 191, 31010, 0, 655, 1234, 0, 0, 0, 0, 0),
                 gcs.addr[2])
        cmd = onboard.wait(lambda m: m.get_type() == "COMMAND_LONG" and m.command == 31010)
        assert (cmd.target_component, cmd.param1, cmd.get_srcSystem()) == (191, 655, 255)
        # GPS loss through MAV_CMD_INJECT_FAILURE (420) on the onboard port
        assert onboard.command(2, M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SENSOR_GPS,
                               M.FAILURE_TYPE_OFF, addr=ap) == 0
        onboard.wait(lambda m: m.get_type() == "GPS_RAW_INT" and m.fix_type < 2)
        st = onboard.wait(lambda m: m.get_type() == "SYS_STATUS")
        assert not st.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_GPS
        assert onboard.command(2, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, addr=ap) == \
            M.MAV_RESULT_DENIED
        # low battery
        assert onboard.command(2, M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_BATTERY,
                               M.FAILURE_TYPE_WRONG, 0, 0.1, addr=ap) == 0
        onboard.wait(lambda m: m.get_type() == "BATTERY_STATUS" and m.battery_remaining <= 10)
        # kill vehicle 3 from the GCS: it goes silent
        assert gcs.command(3, M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR,
                           M.FAILURE_TYPE_OFF) == 0
        gcs.pump(0.3)
        assert not [m for m in gcs.pump(1.0) if m.get_srcSystem() == 3]
        assert [m for m in gcs.log[-50:] if m.get_srcSystem() == 1]
        onboard.close()
    gcs.close()


@pytest.mark.timeout(60)
def test_fault_flags_link_loss() -> None:
    gcs = Link()
    with SimProcess("--speed", "4", "--fault", "2@link=6:1", vehicles=2, gcs_port=gcs.port):
        gcs.wait(lambda m: m.get_srcSystem() == 1)
        # between t=2 and t=8 s simulated (0.5 .. 2 s wall) vehicle 1 is mute
        gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 2
                 and gcs.last.get((2, "GLOBAL_POSITION_INT")) is not None
                 and gcs.last[(2, "GLOBAL_POSITION_INT")].time_boot_ms > 3000)
        silent = [m for m in gcs.pump(0.8) if m.get_srcSystem() == 1]
        assert not silent
        gcs.wait(lambda m: m.get_srcSystem() == 1, timeout=5)  # the link comes back
    gcs.close()


# ------------------------------------------------------------------------------------ radio


@pytest.mark.timeout(60)
def test_swarm_radio_range_loss_and_link_failure(tmp_path: Path) -> None:
    with SimProcess("--speed", "2", "--radio-loss", "0.3", "--radio-telemetry-hz", "5",
                    "--seed", "3", "--radio-fail", "4", vehicles=4,
                    stats=tmp_path / "s.json") as sim:
        radio = ("127.0.0.1", sim.radio_port)
        a = Link(sysid=1, compid=191)
        b = Link(sysid=2, compid=191)
        gcs = Link(sysid=255, compid=190)
        d = Link(sysid=4, compid=191)
        for link in (a, b, gcs, d):
            link.send(M.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3), radio)
        gcs.pump(1.5)
        got = {m.get_srcSystem() for m in gcs.log if m.get_type() == "GLOBAL_POSITION_INT"}
        assert got == {1, 2, 3}  # vehicle 4's radio has failed
        assert not [m for m in d.pump(0.5) if m.get_type() == "GLOBAL_POSITION_INT"]
        # member traffic reaches the other members, with ~30 % loss
        for i in range(100):
            a.send(M.MAVLink_named_value_int_message(i, b"SEQ", i), radio)
        time.sleep(0.5)
        rx = [m for m in b.pump(0.5) if m.get_type() == "NAMED_VALUE_INT"]
        assert 50 <= len(rx) <= 90
        assert not [m for m in a.pump(0.2) if m.get_type() == "NAMED_VALUE_INT"]
        sim.stop()
        st = sim.read_stats()["radio"]
        assert st["members"] == 4 and st["dropped_loss"] > 0 and st["dropped_link"] > 0
        for link in (a, b, gcs, d):
            link.close()


@pytest.mark.timeout(60)
def test_swarm_radio_range() -> None:
    with SimProcess("--speed", "2", "--radio-range", "1", vehicles=3) as sim:
        radio = ("127.0.0.1", sim.radio_port)
        a = Link(sysid=1, compid=191)
        gcs = Link(sysid=255, compid=190)
        a.send(M.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3), radio)
        gcs.send(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3), radio)
        gcs.pump(2.0)
        a.pump(0.2)
        # vehicles start far apart (> 1 m): node 1 hears only its own vehicle; the GCS hears all
        assert {m.get_srcSystem() for m in a.log if m.get_type() == "GLOBAL_POSITION_INT"} == {1}
        assert {m.get_srcSystem() for m in gcs.log
                if m.get_type() == "GLOBAL_POSITION_INT"} == {1, 2, 3}
        a.close()
        gcs.close()


# ------------------------------------------------------------------------------------ robustness


@pytest.mark.timeout(60)
def test_fuzz_garbage_is_dropped_and_counted(tmp_path: Path) -> None:
    rng = random.Random(7)
    gcs = Link()
    with SimProcess("--speed", "2", vehicles=3, gcs_port=gcs.port,
                    stats=tmp_path / "s.json") as sim:
        gcs.wait(lambda m: m.get_srcSystem() == 3)
        valid = [M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
                 M.MAVLink_set_position_target_local_ned_message(0, 1, 1, 1, 3527, *[0.0] * 11),
                 M.MAVLink_param_set_message(1, 1, b"MPC_XY_VEL_MAX", 1e30, 9),
                 M.MAVLink_mission_count_message(1, 1, 65535, 0),
                 M.MAVLink_command_long_message(0, 0, 511, 0, 33, -5, 0, 0, 0, 0, 0)]
        seeds = [m.pack(gcs.mav) for m in valid]
        fuzz = Link()
        ports = [sim.radio_port] + [sim.port(s) for s in (1, 2, 3)]
        end = time.monotonic() + 2.5
        n = 0
        while time.monotonic() < end:
            kind = rng.random()
            if kind < 0.4:
                data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
            elif kind < 0.8:
                b = bytearray(rng.choice(seeds))
                for _ in range(rng.randrange(1, 4)):
                    b[rng.randrange(len(b))] = rng.randrange(256)
                data = bytes(b)
            else:  # truncated, or frames glued to junk
                s = rng.choice(seeds)
                data = s[:rng.randrange(1, len(s))] + bytes([0xFD]) * rng.randrange(3) + s
            fuzz.send_raw(data, ("127.0.0.1", rng.choice(ports)))
            n += 1
            if n % 50 == 0:
                time.sleep(0.002)
        # still serving valid clients (UDP: the flood may have overflowed socket buffers, so
        # drain ours and allow a client's usual retries)
        assert sim.proc.poll() is None
        gcs.pump(0.5)
        for attempt in range(3):
            try:
                assert gcs.command(2, M.MAV_CMD_REQUEST_MESSAGE,
                                   M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout=2.0) == 0
                break
            except AssertionError:
                if attempt == 2:
                    raise
        gcs.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION" and m.get_srcSystem() == 2)
        gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 3)
        sim.stop()
        st = sim.read_stats()
        assert st["rx"]["garbage_bytes"] > 1000 and st["rx"]["bad_frames"] > 10
        assert st["counters"].get("handler_errors", 0) == 0, st["counters"]
        assert st["radio"]["rx"]["garbage_bytes"] > 100
        fuzz.close()
    gcs.close()


@pytest.mark.timeout(60)
def test_signing_rejects_unsigned_and_accepts_signed(tmp_path: Path) -> None:
    key_file = tmp_path / "key"
    key_file.write_text("correct horse battery staple\n")
    import hashlib

    key = hashlib.sha256(b"correct horse battery staple").digest()
    wrong = hashlib.sha256(b"wrong").digest()
    gcs = Link(key=key)
    with SimProcess("--signing-key", str(key_file), vehicles=1, gcs_port=gcs.port,
                    stats=tmp_path / "s.json") as sim:
        gcs.rx.signing.secret_key = key  # verify the vehicle's signatures too
        hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT")
        assert hb.get_signed() if hasattr(hb, "get_signed") else True
        ap = ("127.0.0.1", sim.port(1))
        plain = Link()
        plain.send(M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), ap)
        bad = Link(key=wrong)
        bad.send(M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0), ap)
        time.sleep(0.5)
        assert not [m for m in gcs.pump(0.5) + plain.pump(0.1) + bad.pump(0.1)
                    if m.get_type() == "COMMAND_ACK"]
        assert gcs.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, addr=ap) == 0
        sim.stop()
        st = sim.read_stats()["rx"]
        assert st["unsigned_rejected"] >= 1 and st["bad_signature_rejected"] >= 1
        plain.close()
        bad.close()
    gcs.close()


# ------------------------------------------------------------------------------------ MAVSDK


@pytest.mark.timeout(120)
async def test_mavsdk_discovers_flies_offboard_and_fails_safe() -> None:
    import asyncio

    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.offboard import OffboardAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
    from mavsdk.plugins.offboard import VelocityNedYaw

    port = free_udp_port()
    speed = 4.0
    with SimProcess("--speed", str(speed), vehicles=3, gcs_port=port):
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            for _ in range(100):
                if await mavsdk.system_count() >= 3:
                    break
                await asyncio.sleep(0.1)
            systems = {await s.get_system_id(): s for s in await mavsdk.get_systems()}
            assert set(systems) == {1, 2, 3}
            drone = systems[2]
            assert await drone.has_autopilot()
            tel, act, off = TelemetryAsync(drone), ActionAsync(drone), OffboardAsync(drone)
            for _ in range(50):
                health = await tel.health()
                if health.is_global_position_ok and health.is_home_position_ok:
                    break
                await asyncio.sleep(0.1)
            assert health.is_global_position_ok and health.is_home_position_ok
            assert health.is_armable
            pos = await tel.position()
            assert 59.89 <= pos.latitude_deg <= 59.90 and 10.62 <= pos.longitude_deg <= 10.64
            assert (await tel.battery()).remaining_percent > 90
            # parameters and the (empty) mission through MAVSDK's own plugins
            param = ParamAsync(drone)
            assert await param.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
            await param.set_param_float("MPC_XY_VEL_MAX", 8.0)
            assert await param.get_param_float("MPC_XY_VEL_MAX") == pytest.approx(8.0)
            assert await param.get_param_int("SYS_FAILURE_EN") == 1
            assert list(await MissionRawAsync(drone).download_mission()) == []
            await act.arm()
            await act.takeoff()
            for _ in range(100):
                if (await tel.position()).relative_altitude_m > 2.4:
                    break
                await asyncio.sleep(0.05)
            assert await tel.in_air()
            await off.set_velocity_ned(VelocityNedYaw(0.0, 3.0, 0.0, 90.0))
            await off.start()
            t0 = time.monotonic()
            speeds = []
            while time.monotonic() - t0 < 5.0 / speed:
                v = await tel.velocity_ned()
                speeds.append(((time.monotonic() - t0) * speed, v.east_m_s))
                await asyncio.sleep(0.02)
            assert await tel.flight_mode() == FlightMode.OFFBOARD
            # the accel limit (1 m/s^2): no faster than a*t (+ heartbeat/telemetry latency)
            for t, ve in speeds:
                assert ve <= 1.0 * t + 0.6
            for _ in range(100):
                if (await tel.velocity_ned()).east_m_s > 2.9:
                    break
                await asyncio.sleep(0.05)
            assert (await tel.velocity_ned()).east_m_s == pytest.approx(3.0, abs=0.1)
            # stop streaming (the plugin goes away): failsafe hold after COM_OF_LOSS_T
            off.destroy()
            for _ in range(60):
                if await tel.flight_mode() == FlightMode.HOLD:
                    break
                await asyncio.sleep(0.05)
            assert await tel.flight_mode() == FlightMode.HOLD
            for _ in range(100):
                if abs((await tel.velocity_ned()).east_m_s) < 0.05:
                    break
                await asyncio.sleep(0.05)
            assert abs((await tel.velocity_ned()).east_m_s) < 0.05
            await act.land()
            for _ in range(100):
                if not await tel.armed():
                    break
                await asyncio.sleep(0.1)
            assert not await tel.armed()
            assert (await tel.position()).relative_altitude_m < 0.1
            assert not await TelemetryAsync(systems[1]).armed()


def test_world_is_seeded_and_rss_follows_model_4_3() -> None:
    import numpy as np

    from mfbase.scenario import Scenario
    from sim.mavsim import SimConfig, World

    scn = Scenario.load("default")

    def world(seed: int) -> World:
        return World(SimConfig(vehicles=5, scenario=scn, gcs=[], seed=seed, quiet=True))

    a, b, c = world(1), world(1), world(2)
    assert np.array_equal(a.pos, b.pos) and not np.array_equal(a.pos, c.pos)
    assert np.all(a.pos == np.round(a.pos)) and a.pos.min() >= 0 and a.pos.max() <= 1000
    v = a.vehicles[0]
    ex, ey = scn.emitters[0]
    a.pos[0] = (ex + 30.0, ey + 40.0)  # d = 50 m
    r = np.array([a.rss(v) for _ in range(4000)])
    expect = scn.rf.tx_power_db - 10 * scn.rf.path_loss_exponent * math.log10(50.0)
    assert abs(r.mean() - expect) < 0.15 and abs(r.std() - scn.rf.noise_std_db) < 0.15
    a.pos[0] = (ex, ey)
    assert abs(np.mean([a.rss(v) for _ in range(2000)]) - scn.rf.tx_power_db) < 0.2
    rb = [b.rss(b.vehicles[0]) for _ in range(3)]
    b2 = world(1)
    assert rb == [b2.rss(b2.vehicles[0]) for _ in range(3)]


def flight_state(link: Link, sysid: int = 1) -> str:
    """What a failed wait should report: the vehicle's mode, position and its STATUSTEXTs."""
    hb = link.last.get((sysid, "HEARTBEAT"))
    lp = link.last.get((sysid, "LOCAL_POSITION_NED"))
    texts = [m.text for m in link.log if m.get_type() == "STATUSTEXT"][-6:]
    mode = px4.decode_custom_mode(hb.custom_mode) if hb else None
    where = (round(lp.x, 2), round(lp.y, 2), round(lp.z, 2)) if lp else None
    return f"mode {mode}, local position {where}, STATUSTEXT {texts}"


@pytest.mark.timeout(60)
def test_offboard_position_setpoint_local_ned() -> None:
    """Position setpoints in LOCAL_NED, then GLOBAL_INT (relative altitude), flown to within
    0.5 m. The setpoints stream from a lockstep participant (one setpoint per tick, --speed 8
    a cap), so PX4's offboard-loss failsafe keeps its default 1 s however loaded the machine
    is: this test is about position control (the failsafe itself is tested by
    test_pymavlink_flight_offboard_failsafe_params_mission)."""
    gcs = Link()
    with SimProcess("--lockstep", "--lockstep-participants", "1", "--speed", "8", vehicles=1,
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


@pytest.mark.timeout(60)
def test_swarm_radio_latency_and_jitter() -> None:
    with SimProcess("--radio-latency", "0.3", "--radio-jitter", "0.2", "--radio-telemetry-hz",
                    "0", vehicles=2) as sim:
        radio = ("127.0.0.1", sim.radio_port)
        a = Link(sysid=1, compid=191)
        b = Link(sysid=2, compid=191)
        for link in (a, b):
            link.send(M.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3), radio)
        b.pump(0.8)
        sent = {}
        for i in range(20):
            sent[i] = time.monotonic()
            a.send(M.MAVLink_named_value_int_message(i, b"SEQ", i), radio)
            time.sleep(0.01)
        delays = []
        end = time.monotonic() + 2.0
        while time.monotonic() < end and len(delays) < 20:
            for m in b.pump(0.02):
                if m.get_type() == "NAMED_VALUE_INT":
                    delays.append(time.monotonic() - sent[m.value])
        assert len(delays) == 20
        assert min(delays) >= 0.29 and max(delays) <= 0.6
        assert max(delays) - min(delays) > 0.05  # jitter
        a.close()
        b.close()


def test_frame_decoder_survives_any_bytes_and_finds_valid_frames() -> None:
    from hypothesis import given, settings
    from hypothesis import strategies as hs

    from mfbase.mavlink import FrameDecoder, LinkStats

    enc = M.MAVLink(None, 7, 1)
    frame = M.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(enc)

    @settings(max_examples=300, deadline=None)
    @given(hs.binary(max_size=400), hs.binary(max_size=50))
    def check(junk: bytes, tail: bytes) -> None:
        stats = LinkStats()
        dec = FrameDecoder(None, stats)
        dec.decode(junk)  # never raises
        assert stats.garbage_bytes <= len(junk)
        # a valid frame after junk that cannot swallow it is always found
        if 0xFD not in junk and 0xFE not in junk:
            got = dec.decode(junk + frame + tail)
            assert any(m.get_type() == "COMMAND_LONG" and m.get_srcSystem() == 7
                       for m, _ in got)

    check()


# ------------------------------------------------------------------------------------ lockstep


class Participant(Link):
    """A scripted lockstep participant (an onboard computer, compid 191) on vehicle ``sysid``'s
    autopilot port: it joins by asking for SYSTEM_TIME and echoing it (docs/mavsim.md)."""

    def __init__(self, sysid: int, port: int) -> None:
        super().__init__(sysid, 191)
        self.vehicle = ("127.0.0.1", port)

    def join(self, timeout: float = 10.0) -> M.MAVLink_message:
        self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER,
                                              M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3), self.vehicle)
        self.send(M.MAVLink_command_long_message(0, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                                 M.MAVLINK_MSG_ID_SYSTEM_TIME, 0, 0, 0, 0, 0,
                                                 0), self.vehicle)
        tick = self.tick(timeout)
        self.done(tick)
        return tick

    def tick(self, timeout: float = 10.0) -> M.MAVLink_message:
        return self.wait(lambda m: m.get_type() == "SYSTEM_TIME", timeout)

    def done(self, tick: M.MAVLink_message) -> None:
        self.send(M.MAVLink_system_time_message(tick.time_unix_usec, tick.time_boot_ms),
                  self.vehicle)


class LockstepStreamer:
    """An offboard client as a lockstep participant: from its own thread, on each tick of
    vehicle ``sysid`` it sends the current setpoint (if any) and then answers, so the stream
    runs on simulated time and can never lapse because the host is slow."""

    def __init__(self, sysid: int, port: int) -> None:
        self.p = Participant(sysid, port)
        self._msg: M.MAVLink_message | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def set(self, msg: M.MAVLink_message | None) -> None:
        """Send ``msg`` on every tick from now on (None: nothing)."""
        with self._lock:
            self._msg = msg

    def _run(self) -> None:
        self.p.join(30)
        while not self._stop.is_set():
            try:
                tick = self.p.tick(1.0)
            except AssertionError:  # no tick within a second: look at the stop flag again
                continue
            self.p.log.clear()
            with self._lock:
                if self._msg is not None:
                    self.p.send(self._msg, self.p.vehicle)
            self.p.done(tick)

    def __enter__(self) -> LockstepStreamer:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.p.close()


@pytest.mark.timeout(90)
def test_lockstep_waits_for_its_participant_drops_it_and_takes_it_back(tmp_path: Path) -> None:
    """--lockstep with a scripted participant: time is held at 0 until it joins (the ground
    station meanwhile gets each vehicle's telemetry of t = 0 once a second); each step is
    one physics tick, taken only after its answer, and what it sends before answering is acted
    on (and answered) before the next tick; held answers hold the simulation; a participant
    silent for --lockstep-timeout is dropped with a STATUSTEXT and the simulation goes on;
    answering a tick brings it back; SYSTEM_TIME 0 leaves; the exit summary lists who left."""
    gcs = Link()
    # --speed 10 caps the rate once no one holds it back (the GCS socket must keep up)
    with SimProcess("--lockstep", "--lockstep-participants", "1", "--speed", "10",
                    "--lockstep-timeout", "2", "--rate", "ATTITUDE=0", vehicles=2,
                    gcs_port=gcs.port, stats=tmp_path / "s.json") as sim:
        # held at 0 until it joins: the ground station sees the vehicles (t = 0, once a second)
        waiting = [m for m in gcs.pump(1.2) if m.get_type() == "GLOBAL_POSITION_INT"]
        assert {m.get_srcSystem() for m in waiting} == {1, 2}, waiting
        assert {m.time_boot_ms for m in waiting} == {0}
        p = Participant(1, sim.port(1))
        tick = p.join()
        assert tick.time_boot_ms == 0 and tick.get_srcSystem() == 1
        for k in range(1, 21):
            tick = p.tick()
            assert tick.time_boot_ms == 50 * k  # one 20 Hz physics step per answer
            if k == 5:  # sent before the answer: handled, and answered, before the next tick
                p.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                      1, 0, 0, 0, 0, 0, 0), p.vehicle)
                p.done(tick)
                m = p.wait(lambda m: m.get_type() in ("COMMAND_ACK", "SYSTEM_TIME"))
                assert m.get_type() == "COMMAND_ACK" and m.result == M.MAV_RESULT_ACCEPTED
                continue
            p.done(tick)
        # held: the same tick again (resent), and no telemetry from beyond it
        tick = p.tick()
        held = p.pump(0.8) + gcs.pump(0.1)
        assert {m.time_boot_ms for m in held if m.get_type() == "SYSTEM_TIME"} <= {
            tick.time_boot_ms}
        assert all(m.time_boot_ms <= tick.time_boot_ms for m in held
                   if m.get_type() == "GLOBAL_POSITION_INT")
        p.done(tick)
        assert p.tick().time_boot_ms == tick.time_boot_ms + 50
        # silent for 2 s wall: dropped, said so, and the simulation goes on without it
        t_drop = p.log[-1].time_boot_ms
        gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and "Lockstep: 1/191 dropped" in m.text,
                 10)
        gcs.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT"
                 and m.time_boot_ms > t_drop + 5000, 10)
        # answering an (invitation) tick takes it back: the steps wait for it again
        p.pending.clear()
        p.pump(0.3)
        tick = p.tick(5)
        p.done(tick)
        first = p.tick()
        p.done(first)
        assert p.tick().time_boot_ms == first.time_boot_ms + 50
        p.send(M.MAVLink_system_time_message(0, 0), p.vehicle)  # leave
        gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and "Lockstep: 1/191 left" in m.text, 10)
        err = sim.stop()
    st = json.loads((tmp_path / "s.json").read_text())
    left = st["lockstep"]["left"]
    assert [x["reason"] for x in left] == ["no answer for 2 s", "left"], left
    assert all(x["vehicle"] == 1 and x["participant"] == "1/191" for x in left)
    assert left[0]["at_s"] == pytest.approx(t_drop / 1000, abs=0.06)
    summary = json.loads(err.split("mfswarm sim: stopped: ")[1])  # the exit summary says it too
    assert summary["lockstep"]["left"] == left
    p.close()
    gcs.close()


def test_lockstep_flags_are_checked() -> None:
    for bad, word in ((["--speed", "max"], "--lockstep"),
                      (["--lockstep", "--lockstep-timeout", "0"], "--lockstep-timeout"),
                      (["--lockstep", "--autostart", "0.1"], "--autostart"),
                      (["--speed", "fast"], "--speed")):
        r = subprocess.run([sys.executable, "-m", "sim.mavsim", *bad], cwd=ROOT,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 2, (bad, r.stderr)
        assert word in r.stderr and "error" in r.stderr, r.stderr


@pytest.mark.timeout(60)
def test_lockstep_answer_ahead_skips_the_ticks_until_then() -> None:
    """A done may carry a later time than its tick ("nothing to do before then"): the
    simulator steps on without waiting for that participant and ticks it again at the first
    step at or after that time; a plain echo gets the very next step."""
    with SimProcess("--lockstep", "--lockstep-participants", "1", "--speed", "20",
                    "--rate", "ATTITUDE=0", vehicles=1) as sim:
        p = Participant(1, sim.port(1))
        tick = p.join()
        for _ in range(3):
            tick = p.tick()
            ahead = tick.time_boot_ms + 730  # not on a step: the next step at or after it
            p.send(M.MAVLink_system_time_message(tick.time_unix_usec + 730_000, ahead),
                   p.vehicle)
            nxt = p.tick()
            assert nxt.time_boot_ms == (ahead + 49) // 50 * 50, (tick.time_boot_ms, ahead, nxt)
            p.done(nxt)
            assert p.tick().time_boot_ms == nxt.time_boot_ms + 50
            steps = [m.time_boot_ms for m in p.log if m.get_type() == "LOCAL_POSITION_NED"]
            assert max(steps) > tick.time_boot_ms  # telemetry went on meanwhile
        sim.stop()
    p.close()
