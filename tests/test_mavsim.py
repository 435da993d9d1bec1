"""mfswarm sim (issue 4), the MAVLink vehicle simulator: its parsers, port plan, mode and fault
encodings and command line, injected faults on a running simulator, the world's seeded state and
RSS model, the frame decoder.

The other tests of the simulator, by topic: ``test_mavsim_pymavlink.py`` (flights driven by a
pymavlink ground station), ``test_mavsim_radio.py`` (the swarm radio, hostile input, signing),
``test_mavsim_mavsdk.py`` (MAVSDK), ``test_mavsim_lockstep.py`` (lockstep). Every test that
starts the simulator runs it as a separate process (``python -m sim.mavsim``, through
:class:`support.SimProcess`) on loopback UDP with a random port base, and bounds its time; the
pymavlink client they share is :class:`support.Link`.
"""

from __future__ import annotations

import math
import socket
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M
from support import Link, SimProcess, sim_refuses  # tests/ on sys.path

from mfbase.ports import autopilot_port, check_plan, swarm_port
from sim.mavsim import px4
from sim.mavsim.config import parse_fault
from sim.simprocess import (
    PORT_BASES,
    SINGLE_PORTS,
    block_free,
    draw_port_base,
    free_port,
    port_bases,
)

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


def _ephemeral_low() -> int:
    """The lowest port the kernel hands to a socket bound to port 0 (Linux's configured range;
    elsewhere the IANA dynamic range, 49152, which macOS and Windows use)."""
    try:
        return int(Path("/proc/sys/net/ipv4/ip_local_port_range").read_text().split()[0])
    except OSError:
        return 49152


def test_test_port_bases_lie_outside_the_ephemeral_ports_and_split_between_workers(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The simulator's port blocks and the single ports of tests and benches (sim.simprocess)
    never meet a port the kernel gives to a socket bound to port 0: before 2026-12-25 the
    flight tests drew their base from those ports, so any process's port-0 socket could take a
    vehicle's port before the simulator bound it, and the flight waited 60 s for a simulator
    that had exited. And the workers of one xdist session draw from disjoint shares that
    together are all of them."""
    low = _ephemeral_low()
    assert all(b + 256 <= low for b in PORT_BASES), (PORT_BASES, low)
    assert PORT_BASES[-1] + 256 <= SINGLE_PORTS[0] and SINGLE_PORTS[-1] < low
    assert all(free_port() in SINGLE_PORTS for _ in range(20))
    monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", "2")
    shares = []
    for w in ("gw0", "gw1"):
        monkeypatch.setenv("PYTEST_XDIST_WORKER", w)
        shares.append(set(port_bases()))
    assert shares[0].isdisjoint(shares[1]) and shares[0] | shares[1] == set(PORT_BASES)
    monkeypatch.delenv("PYTEST_XDIST_WORKER")
    assert port_bases() == list(PORT_BASES)


def test_draw_port_base_skips_a_taken_block(monkeypatch: pytest.MonkeyPatch) -> None:
    """A block with one port taken (the last vehicle's) is never drawn; with no free block the
    error says so. The two bases are above the tests' ports (PORT_BASES' blocks, SINGLE_PORTS)
    and below the ephemeral ones, so no test's socket and no socket bound to port 0 is on them."""
    import sim.simprocess as sp

    taken, free = 32704, 32720
    assert max(SINGLE_PORTS) < taken and free + 11 <= _ephemeral_low()
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        busy.bind(("127.0.0.1", taken + 10))
    except OSError:
        pytest.fail(f"port {taken + 10} is in use on this machine: choose other PORT_BASES")
    try:
        assert block_free(free, 11), f"port block {free}..{free + 10} is in use on this machine"
        monkeypatch.setattr(sp, "port_bases", lambda: [taken, free])
        assert {draw_port_base(10) for _ in range(20)} == {free}
        assert draw_port_base(9) in (taken, free)  # the taken port is outside a 10-port block
        monkeypatch.setattr(sp, "port_bases", lambda: [taken])
        with pytest.raises(RuntimeError, match="no free block of 11 UDP ports"):
            draw_port_base(10)
    finally:
        busy.close()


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
        err = sim_refuses(*bad)
        assert word in err and "error" in err, err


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


# ------------------------------------------------------------------------------------ faults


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
