"""mfswarm sim's swarm radio (range, loss, failed radios, latency and jitter) and its robustness:
garbage and mutated frames are dropped and counted while valid clients are still served; with a
signing key, unsigned and wrongly signed messages are refused.
"""

from __future__ import annotations

import random
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M
from support import Link, SimProcess  # tests/ on sys.path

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
