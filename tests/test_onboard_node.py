"""The onboard node against a scripted autopilot and a scripted swarm, in one event loop."""

import asyncio
import math
import os
import socket

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from mfbase.geo import area_to_latlon
from mfbase.scenario import Scenario
from onboard.node import (
    CMD_ENGAGE,
    CMD_SELECT,
    TYPE_MASK_VELOCITY,
    NodeConfig,
    OnboardNode,
)
from onboard.repfile import NO_PRIMITIVE, read_flight_repertoire

REP = read_flight_repertoire(os.path.join(os.path.dirname(__file__), "..", "repertoires",
                                          "frontiers2020-published.npz"))
SCN = Scenario.from_yaml(REP.scenario_yaml)
SPEED = 5.0


class Peer:
    """A UDP socket speaking MAVLink as (sysid, compid)."""

    def __init__(self, sysid: int, compid: int) -> None:
        self.mav = M.MAVLink(None, sysid, compid)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.addr = None
        self.got: list = []

    def send(self, msg) -> None:
        if self.addr is not None:
            self.sock.sendto(msg.pack(self.mav), self.addr)

    def raw(self, data: bytes) -> None:
        if self.addr is not None:
            self.sock.sendto(data, self.addr)

    def drain(self) -> list:
        parser = M.MAVLink(None)
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except BlockingIOError:
                break
            self.addr = addr
            for m in parser.parse_buffer(data) or []:
                self.got.append(m)
        return self.got

    def of(self, kind: str) -> list:
        return [m for m in self.drain() if m.get_type() == kind]


class Autopilot(Peer):
    """Vehicle 3's scripted PX4: armed or not, in the air or not, at a given position."""

    def __init__(self) -> None:
        super().__init__(3, 1)
        self.armed = True
        self.in_air = True
        self.mode = (4 << 16) | (3 << 24)  # AUTO.LOITER
        self.xy = (500.0, 500.0)
        self.alive = True

    def tick(self) -> None:
        self.drain()
        for m in self.got:
            if (m.get_type() == "COMMAND_LONG" and m.command == M.MAV_CMD_DO_SET_MODE):
                self.mode = int(m.param2) << 16 | int(m.param3) << 24
        if not self.alive:
            return
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (
            M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                              self.mode, M.MAV_STATE_ACTIVE, 3))
        lat, lon = area_to_latlon(*self.xy, SCN.area.origin_lat_deg, SCN.area.origin_lon_deg)
        self.send(M.MAVLink_global_position_int_message(0, int(lat * 1e7), int(lon * 1e7),
                                                        20000, 20000, 0, 0, 0, 0))
        self.send(M.MAVLink_extended_sys_state_message(
            0, M.MAV_LANDED_STATE_IN_AIR if self.in_air else M.MAV_LANDED_STATE_ON_GROUND))
        self.send(M.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 0, 0, 0, 0, 10))


@pytest.fixture
async def rig():
    ap, sw = Autopilot(), Peer(255, 190)
    node = OnboardNode(SCN, REP, f"udpout:127.0.0.1:{ap.port}", f"udpout:127.0.0.1:{sw.port}",
                       NodeConfig(sysid=3, speed=SPEED, seed=1))
    await node.start()
    stop = asyncio.Event()

    async def autopilot_loop():
        while not stop.is_set():
            ap.tick()
            await asyncio.sleep(0.2 / SPEED)

    task = asyncio.create_task(autopilot_loop())
    await wait(lambda: node.status.position_ok and sw.drain())
    yield node, ap, sw
    stop.set()
    await task
    await node.stop()


async def wait(pred, timeout=5.0):
    end = asyncio.get_running_loop().time() + timeout
    while asyncio.get_running_loop().time() < end:
        if pred():
            return
        await asyncio.sleep(0.01)
    raise AssertionError("condition not reached")


def command(sw, target, cmd, p1=0.0, p2=0.0, compid=191):
    sw.send(M.MAVLink_command_long_message(target, compid, cmd, 0, p1, p2, 0, 0, 0, 0, 0))


def acks(sw, cmd):
    return [m.result for m in sw.of("COMMAND_ACK") if m.command == cmd]


async def test_heartbeat_reports_no_primitive_then_the_selected_one(rig):
    node, ap, sw = rig
    hb = [m for m in sw.of("HEARTBEAT") if m.get_srcComponent() == 191]
    assert hb and hb[-1].type == M.MAV_TYPE_ONBOARD_CONTROLLER
    assert hb[-1].autopilot == M.MAV_AUTOPILOT_INVALID and hb[-1].custom_mode == NO_PRIMITIVE
    flat = int(REP.index[7])
    command(sw, 0, CMD_SELECT, flat, REP.repertoire_id)  # broadcast
    await wait(lambda: acks(sw, CMD_SELECT) == [M.MAV_RESULT_ACCEPTED])
    sw.got.clear()
    await wait(lambda: any(m.get_srcComponent() == 191 and m.custom_mode == flat
                           for m in sw.of("HEARTBEAT")), timeout=3)


async def test_select_refuses_unknown_cell_and_other_repertoire(rig):
    node, ap, sw = rig
    empty = next(i for i in range(10**5) if REP.genome_of(i) is None)
    command(sw, 3, CMD_SELECT, empty, REP.repertoire_id)
    command(sw, 3, CMD_SELECT, int(REP.index[0]), (REP.repertoire_id + 1) % 2**24)
    await wait(lambda: acks(sw, CMD_SELECT) == [M.MAV_RESULT_DENIED] * 2)
    assert node.active == NO_PRIMITIVE
    command(sw, 4, CMD_SELECT, int(REP.index[0]), REP.repertoire_id)  # another vehicle's node
    await asyncio.sleep(0.3)
    assert acks(sw, CMD_SELECT) == [M.MAV_RESULT_DENIED] * 2


async def test_engage_checks_then_streams_velocity_setpoints_in_offboard(rig):
    node, ap, sw = rig
    command(sw, 3, CMD_ENGAGE, 1)  # nothing selected
    ap.armed = False
    await wait(lambda: acks(sw, CMD_ENGAGE) == [M.MAV_RESULT_DENIED])
    command(sw, 3, CMD_SELECT, int(REP.index[100]), REP.repertoire_id)
    await wait(lambda: acks(sw, CMD_SELECT) == [M.MAV_RESULT_ACCEPTED])
    await wait(lambda: not node.status.armed)
    command(sw, 3, CMD_ENGAGE, 1)  # not armed
    await wait(lambda: acks(sw, CMD_ENGAGE) == [M.MAV_RESULT_DENIED] * 2)
    ap.armed = True
    await wait(lambda: node.status.armed)
    command(sw, 3, CMD_ENGAGE, 1)
    await wait(lambda: acks(sw, CMD_ENGAGE)[-1:] == [M.MAV_RESULT_ACCEPTED])
    await wait(lambda: (ap.mode >> 16) & 0xFF == 6, timeout=5)  # the node asked for OFFBOARD
    await wait(lambda: len(ap.of("SET_POSITION_TARGET_LOCAL_NED")) > 10)
    for m in ap.of("SET_POSITION_TARGET_LOCAL_NED"):
        assert m.type_mask == TYPE_MASK_VELOCITY and m.coordinate_frame == M.MAV_FRAME_LOCAL_NED
        assert m.target_system == 3 and m.target_component == 1
        assert all(math.isfinite(v) for v in (m.vx, m.vy, m.vz))
        assert math.hypot(m.vx, m.vy) <= SCN.vehicle.max_speed_mps + 1e-6
    # disengage: the node stops streaming and asks the autopilot to hold
    command(sw, 3, CMD_ENGAGE, 0)
    await wait(lambda: acks(sw, CMD_ENGAGE)[-1:] == [M.MAV_RESULT_ACCEPTED] and
               (ap.mode >> 16) & 0xFF == 4)
    await asyncio.sleep(0.2)
    n = len(ap.of("SET_POSITION_TARGET_LOCAL_NED"))
    await asyncio.sleep(0.5)
    assert len(ap.of("SET_POSITION_TARGET_LOCAL_NED")) == n


async def test_stops_commanding_when_the_autopilot_goes_silent(rig):
    node, ap, sw = rig
    command(sw, 3, CMD_SELECT, int(REP.index[100]), REP.repertoire_id)
    command(sw, 3, CMD_ENGAGE, 1)
    await wait(lambda: node.engaged and len(ap.of("SET_POSITION_TARGET_LOCAL_NED")) > 3)
    ap.alive = False
    await wait(lambda: not node.status.autopilot_ok, timeout=5)
    await asyncio.sleep(0.1)
    n = len(ap.of("SET_POSITION_TARGET_LOCAL_NED"))
    await asyncio.sleep(0.5)
    assert len(ap.of("SET_POSITION_TARGET_LOCAL_NED")) == n
    assert any("autopilot link LOST" in t for t in node.status.messages)


async def test_routes_autopilot_traffic_out_and_vehicle_traffic_in(rig):
    node, ap, sw = rig
    assert any(m.get_srcSystem() == 3 and m.get_srcComponent() == 1
               for m in sw.of("HEARTBEAT"))  # the autopilot's heartbeat reached the swarm
    sw.send(M.MAVLink_param_request_read_message(3, 1, b"COM_OF_LOSS_T", -1))
    sw.send(M.MAVLink_param_request_read_message(7, 1, b"COM_OF_LOSS_T", -1))  # not ours
    await wait(lambda: len(ap.of("PARAM_REQUEST_READ")) >= 1)
    await asyncio.sleep(0.3)
    assert [m.target_system for m in ap.of("PARAM_REQUEST_READ")] == [3]


async def test_neighbours_from_the_swarm_and_dropped_when_silent(rig):
    node, ap, sw = rig
    other = M.MAVLink(None, 8, 1)
    lat, lon = area_to_latlon(600.0, 500.0, SCN.area.origin_lat_deg, SCN.area.origin_lon_deg)
    sw.raw(M.MAVLink_global_position_int_message(0, int(lat * 1e7), int(lon * 1e7), 0, 20000,
                                                 0, 0, 0, 0).pack(other))
    await wait(lambda: 8 in node.tracks)
    assert node.tracks[8].x == pytest.approx(600.0, abs=0.05)
    assert node.counts.sum() >= 2  # both vehicles' cells counted
    await wait(lambda: 8 not in node.tracks, timeout=2 + node._timeout(3.0) / SPEED)


async def test_garbage_on_both_links_does_not_stop_the_node(rig):
    node, ap, sw = rig
    rng = np.random.default_rng(0)
    good = M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(M.MAVLink(None, 255, 190))
    for _ in range(300):
        blob = bytes(rng.integers(0, 256, rng.integers(1, 300), dtype=np.uint8))
        if rng.random() < 0.5:  # mutate a valid frame
            b = bytearray(good)
            b[rng.integers(0, len(b))] ^= 1 << int(rng.integers(0, 8))
            blob = bytes(b)
        sw.raw(blob)
        ap.raw(blob)
    await asyncio.sleep(0.3)
    assert node.swarm.stats.garbage_bytes + node.swarm.stats.bad_frames > 0
    command(sw, 3, CMD_SELECT, int(REP.index[3]), REP.repertoire_id)
    await wait(lambda: M.MAV_RESULT_ACCEPTED in acks(sw, CMD_SELECT))
    assert node.status.autopilot_ok


async def test_multicast_swarm_segment_shared_by_nodes_of_one_process():
    """Two nodes on a multicast swarm segment (one shared socket): each hears the other, and a
    ground station member's broadcast selection is acknowledged by both."""
    import struct

    group, port = "239.255.14.61", Peer(0, 0).port  # a free port number
    aps = [Autopilot(), Autopilot()]
    aps[1].mav = M.MAVLink(None, 4, 1)
    aps[1].xy = (520.0, 480.0)
    url = f"udpmcast:{group}:{port}:127.0.0.1"
    nodes = [OnboardNode(SCN, REP, f"udpout:127.0.0.1:{ap.port}", url,
                         NodeConfig(sysid=3 + i, speed=SPEED)) for i, ap in enumerate(aps)]
    for n in nodes:
        await n.start()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    gcs.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    gcs.bind(("", port))
    lo = socket.inet_aton("127.0.0.1")
    gcs.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                   struct.pack("4s4s", socket.inet_aton(group), lo))
    gcs.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, lo)
    gcs.setblocking(False)
    try:
        for _ in range(40):
            for ap in aps:
                ap.tick()
            await asyncio.sleep(0.02)
        assert 4 in nodes[0].tracks and 3 in nodes[1].tracks
        mav = M.MAVLink(None, 255, 190)
        gcs.sendto(M.MAVLink_command_long_message(0, 191, CMD_SELECT, 0, int(REP.index[5]),
                                                  REP.repertoire_id, 0, 0, 0, 0, 0).pack(mav),
                   (group, port))
        await wait(lambda: all(n.active == int(REP.index[5]) for n in nodes))
        await asyncio.sleep(0.1)
        parser = M.MAVLink(None)
        got = []
        while True:
            try:
                data, _ = gcs.recvfrom(65536)
            except BlockingIOError:
                break
            got += parser.parse_buffer(data) or []
        acked = {m.get_srcSystem() for m in got if m.get_type() == "COMMAND_ACK"
                 and m.command == CMD_SELECT and m.result == M.MAV_RESULT_ACCEPTED}
        assert acked == {3, 4}
    finally:
        for n in nodes:
            await n.stop()
        gcs.close()


async def test_commands_forwarded_by_the_autopilot_are_answered_there(rig):
    """A ground station on the vehicle's own telemetry radio: PX4 forwards its command for
    compid 191 to the companion link; the node answers on that link."""
    node, ap, sw = rig
    gcs = M.MAVLink(None, 255, 190)
    ap.raw(M.MAVLink_command_long_message(3, 191, CMD_SELECT, 0, int(REP.index[9]),
                                          REP.repertoire_id, 0, 0, 0, 0, 0).pack(gcs))
    await wait(lambda: any(m.get_type() == "COMMAND_ACK" and m.command == CMD_SELECT
                           and m.target_system == 255 for m in ap.drain()))
    assert node.active == int(REP.index[9])


async def test_lockstep_node_runs_on_the_ticks_and_answers_each():
    """In lockstep the node's clock is its autopilot's SYSTEM_TIME ticks: it asks for one to
    join, answers each once handled (the step's setpoints before the answer, stamped with the
    tick's time) with the time of its next job due (the 10 Hz setpoint stream's next slot: it
    needs no tick before), runs nothing while the ticks are held, and leaves (SYSTEM_TIME 0)
    on stop."""
    ap, sw = Autopilot(), Peer(255, 190)
    flat = int(REP.index[100])
    node = OnboardNode(SCN, REP, f"udpout:127.0.0.1:{ap.port}", f"udpout:127.0.0.1:{sw.port}",
                       NodeConfig(sysid=3, lockstep=True, auto_engage=True, seed=1),
                       primitive=flat)
    await node.start()
    epoch_us = 1_700_000_000_000_000
    try:
        await wait(lambda: any(m.command == M.MAV_CMD_REQUEST_MESSAGE and m.param1 == 2
                               for m in ap.of("COMMAND_LONG")))
        assert node.now() == 0.0 and node.ticks == 0

        async def step(ms: int) -> list:
            """Telemetry, then the tick at ``ms``; what the node sent up to its answer."""
            ap.got.clear()
            ap.tick()
            ap.send(M.MAVLink_system_time_message(epoch_us + 1000 * ms, ms))
            await wait(lambda: any(m.get_type() == "SYSTEM_TIME" for m in ap.drain()))
            out = list(ap.got)
            answer = [m for m in out if m.get_type() == "SYSTEM_TIME"]
            ahead = (ms // 100 + 1) * 100  # the next 100 ms slot (jobs phased at t = 0)
            assert [(m.time_unix_usec, m.time_boot_ms) for m in answer] == [
                (epoch_us + 1000 * ahead, ahead)] and answer[0].get_srcComponent() == 191
            return out[:out.index(answer[0])]

        setpoints = []
        for k in range(0, 60):  # 3 s of simulated time at 20 Hz
            before = await step(50 * k)
            assert node.now() == pytest.approx(0.05 * k)
            setpoints += [(50 * k, m) for m in before
                          if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
        # --engage engaged on the node's clock; the setpoint stream runs at 10 Hz of it
        assert node.engaged
        assert 15 <= len(setpoints) <= 30
        assert all(m.time_boot_ms == ms for ms, m in setpoints)
        assert {ms % 100 for ms, _ in setpoints} == {setpoints[0][0] % 100}
        # ticks held: the node's clock stands still, nothing streams
        ap.drain()
        ap.got.clear()
        await asyncio.sleep(0.6)
        assert not ap.of("SET_POSITION_TARGET_LOCAL_NED")
        assert node.now() == pytest.approx(2.95)
        # an old tick sent again is answered again without running anything
        ap.send(M.MAVLink_system_time_message(epoch_us + 2950_000, 2950))
        await wait(lambda: ap.of("SYSTEM_TIME"))
        assert not ap.of("SET_POSITION_TARGET_LOCAL_NED")
        assert [m.time_boot_ms for m in ap.of("SYSTEM_TIME")] == [3000]
    finally:
        await node.stop()
    await asyncio.sleep(0.1)
    assert [(m.time_unix_usec, m.time_boot_ms) for m in ap.of("SYSTEM_TIME")][-1] == (0, 0)


async def test_the_node_says_which_repertoire_it_carries(rig):
    """NAMED_VALUE_INT ``REP_ID`` = the repertoire id on the swarm, with every 5th heartbeat
    (a ground station holding another file must not read the node's cell index as its own)."""
    node, ap, sw = rig

    def named(name: str) -> list:
        return [m for m in sw.of("NAMED_VALUE_INT") if m.get_srcComponent() == 191
                and m.name.split("\x00", 1)[0] == name]

    await wait(lambda: len(named("REP_ID")) >= 2, timeout=15)
    assert {m.value for m in named("REP_ID")} == {REP.repertoire_id}
    assert len(named("NBRS")) >= 4 * (len(named("REP_ID")) - 1)
