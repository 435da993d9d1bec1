"""Issue 16, simulator items 1-6: each probe that broke ``mfswarm sim``, kept fixed; and a seeded,
bounded fuzz of the simulator (a fixed number of datagrams through its real decode and handler
path, in process and on simulated time, so it does not depend on how busy the machine is).

The 30 s fuzz of a running simulator over UDP is ``bench/fuzz_mavsim.py``.
"""

from __future__ import annotations

import asyncio
import hashlib
import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from mfbase.cliutil import standalone
from mfbase.errors import MfswarmError
from mfbase.mavlink import FLOAT32_MAX, Encoder, clamp_fields, read_signing_key
from mfbase.scenario import Scenario
from sim import cli_mavsim
from sim.mavsim import SimConfig, World, px4
from sim.mavsim.config import parse_endpoint
from sim.mavsim.fuzz import HostileTraffic

GCS = ("127.0.0.1", 14550)
CLIENT = ("127.0.0.1", 40001)


class Capture:
    """Stands in for a datagram transport: keeps what is sent."""

    def __init__(self) -> None:
        self.sent: list[tuple[bytes, object]] = []

    def sendto(self, data: bytes, addr: object = None) -> None:
        self.sent.append((data, addr))

    def is_closing(self) -> bool:
        return False


class SimTime:
    """The world's clock reading the world's own simulated time (no wall clock at all)."""

    def __init__(self, world: World) -> None:
        self.w = world

    def now(self) -> float:
        return self.w.sim_t

    def wall_delay(self, s: float) -> float:
        return 0.0

    def time_boot_ms(self, t: float | None = None) -> int:
        return int((self.w.sim_t if t is None else t) * 1000) & 0xFFFFFFFF

    def time_usec(self, t: float | None = None) -> int:
        return int((self.w.sim_t if t is None else t) * 1e6)


def make_world(vehicles: int = 2, seed: int = 0, autopilot: str = "px4") -> World:
    """An in-process world on its own simulated clock, its sockets replaced by captures."""
    w = World(SimConfig(vehicles=vehicles, scenario=Scenario.load("default"), gcs=[GCS],
                        seed=seed, quiet=True, autopilot=autopilot))
    w.clock = SimTime(w)
    for v in w.vehicles:
        v.transport = Capture()
    w.radio.transport = Capture()
    w._schedule_initial()
    return w


_client = M.MAVLink(None, 255, 190)


def feed(w: World, msg: M.MAVLink_message, sysid: int = 1) -> None:
    """Deliver ``msg`` from a GCS (sysid 255) to vehicle ``sysid``'s autopilot port."""
    buf = msg.pack(_client)
    _client.seq = (_client.seq + 1) & 0xFF
    w.vehicle_rx(w.vehicles[sysid - 1], buf, CLIENT)


def sent(w: World, sysid: int = 1, start: int = 0, to: object = CLIENT
         ) -> list[M.MAVLink_message]:
    """Decoded messages vehicle ``sysid`` sent to ``to`` (None: anywhere) from its
    ``start``-th datagram on."""
    rx = M.MAVLink(None, 0, 0)
    out = []
    for data, addr in w.vehicles[sysid - 1].transport.sent[start:]:
        if to is None or addr == to:
            out.extend(m for m in rx.parse_buffer(data) or [] if m.get_type() != "BAD_DATA")
    return out


def mark(w: World, sysid: int = 1) -> int:
    return len(w.vehicles[sysid - 1].transport.sent)


def run(w: World, seconds: float) -> None:
    """Advance the world ``seconds`` of simulated time (physics and telemetry)."""
    for _ in range(round(seconds / w.dt)):
        t = w.sim_t + w.dt
        w.step(t, w.dt)
        w.send_due(t)


def command(w: World, cmd: int, *p: float, sysid: int = 1) -> int:
    """COMMAND_LONG; return the COMMAND_ACK result."""
    m0 = mark(w, sysid)
    feed(w, M.MAVLink_command_long_message(sysid, 1, cmd, 0, *p, *[0.0] * (7 - len(p))), sysid)
    acks = [m for m in sent(w, sysid, m0) if m.get_type() == "COMMAND_ACK" and m.command == cmd]
    assert len(acks) == 1, acks
    return acks[0].result


def param_set(w: World, name: str, value: float, sysid: int = 1) -> list[M.MAVLink_message]:
    m0 = mark(w, sysid)
    ptype = w.vehicles[sysid - 1].param_types[name]
    feed(w, M.MAVLink_param_set_message(sysid, 1, name.encode(), px4.encode_param(value, ptype)
                                        if ptype == px4.INT32 else value, ptype), sysid)
    return sent(w, sysid, m0)


# ------------------------------------------------------------------ item 1: parameters, packing


def test_param_set_outside_px4_range_is_refused_and_the_old_value_echoed() -> None:
    w = make_world()
    v = w.vehicles[0]
    for name in ("MPC_TKO_SPEED", "MPC_ACC_UP_MAX", "MPC_Z_VEL_MAX_UP"):
        old = v.params[name]
        out = param_set(w, name, 1000.0)
        err = [m for m in out if m.get_type() == "PARAM_ERROR"]
        val = [m for m in out if m.get_type() == "PARAM_VALUE"]
        assert len(err) == 1 and err[0].error == M.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
        assert err[0].param_id == name and err[0].target_system == 255
        assert len(val) == 1 and val[0].param_id == name and val[0].param_value == old
        assert v.params[name] == old
        assert any(m.get_type() == "STATUSTEXT" and "outside" in m.text for m in out)
    for bad in (math.nan, math.inf, -1.0, 1e30):
        param_set(w, "COM_OF_LOSS_T", bad)
        assert v.params["COM_OF_LOSS_T"] == 1.0
    # in range: taken and echoed
    val = [m for m in param_set(w, "MPC_TKO_SPEED", 5.0) if m.get_type() == "PARAM_VALUE"]
    assert v.params["MPC_TKO_SPEED"] == 5.0 and val[0].param_value == 5.0
    # read-only and integer parameters
    err = [m for m in param_set(w, "MAV_SYS_ID", 7) if m.get_type() == "PARAM_ERROR"]
    assert err[0].error == M.MAV_PARAM_ERROR_READ_ONLY and v.params["MAV_SYS_ID"] == 1
    param_set(w, "SYS_FAILURE_EN", 2)
    assert v.params["SYS_FAILURE_EN"] == 1
    param_set(w, "SYS_FAILURE_EN", 0)
    assert v.params["SYS_FAILURE_EN"] == 0
    assert w.counters["param_set_refused"] == 3 + 4 + 2


def test_every_parameter_has_a_range_holding_its_default() -> None:
    w = make_world()
    v = w.vehicles[0]
    for name, spec in px4.PARAMS.items():
        lo, hi = v.param_ranges[name]
        assert lo <= v.params[name] <= hi, name
        assert lo <= spec.lo and hi >= spec.hi
    # the paper's 1 m/s^2 vehicles are below PX4's MPC_ACC_HOR minimum: the range widens
    assert v.params["MPC_ACC_HOR"] == 1.0 and v.param_ranges["MPC_ACC_HOR"] == (1.0, 15.0)


def test_huge_takeoff_after_refused_parameters_keeps_the_simulator_alive() -> None:
    """The probe of issue 16 item 1: PARAM_SET 1000 x3, arm, NAV_TAKEOFF param7 = 5000."""
    w = make_world()
    for name in ("MPC_TKO_SPEED", "MPC_ACC_UP_MAX", "MPC_Z_VEL_MAX_UP"):
        param_set(w, name, 1000.0)
    assert command(w, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == M.MAV_RESULT_ACCEPTED
    assert command(w, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan,
                   5000.0) == M.MAV_RESULT_ACCEPTED
    m0 = mark(w)
    run(w, 20.0)
    gpi = [m for m in sent(w, 1, m0) if m.get_type() == "GLOBAL_POSITION_INT"]
    assert len(gpi) >= 90 and min(m.vz for m in gpi) == -150  # climbing at MPC_TKO_SPEED 1.5
    assert w.vehicles[0].h == pytest.approx(20 * 1.5, abs=2.0)
    assert w.counters["handler_errors"] == 0


def test_packing_clips_every_field_to_its_wire_type() -> None:
    enc = Encoder(1, 1)
    rx = M.MAVLink(None, 0, 0)
    msg = M.MAVLink_global_position_int_message(2**33, 900_000_000, -2**40, 5000 * 1000,
                                                3.7, 100_000, -100_000, 1e12, 99999)
    out = rx.decode(bytearray(enc.pack(msg)))
    assert (out.time_boot_ms, out.lat, out.lon, out.relative_alt) == (
        2**32 - 1, 900_000_000, -2**31, 4)
    assert (out.vx, out.vy, out.vz, out.hdg) == (32767, -32768, 32767, 65535)
    assert enc.clamped == {f"GLOBAL_POSITION_INT.{f}": 1
                           for f in ("time_boot_ms", "lon", "relative_alt", "vx", "vy", "vz",
                                     "hdg")}
    # arrays, small types, NaN in integers, floats beyond float32; the sequence advanced once
    bat = M.MAVLink_battery_status_message(0, 0, 0, 32767, [70000, -5] + [65535] * 8, 0, 0, -1,
                                           200, math.nan, 0, [0] * 4, 0, 0)
    b = rx.decode(bytearray(enc.pack(bat)))
    assert b.voltages[:2] == [65535, 0] and b.battery_remaining == 127 and b.time_remaining == 0
    att = M.MAVLink_attitude_message(0, 1e39, -1e300, math.inf, math.nan, 0.0, 0.0)
    a = rx.decode(bytearray(enc.pack(att)))
    assert a.roll == pytest.approx(FLOAT32_MAX, rel=1e-7) and a.pitch < -3e38
    assert a.yaw == math.inf and math.isnan(a.rollspeed)
    assert enc.mav.seq == 3
    assert clamp_fields(M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3)) == []


def test_a_vehicle_beyond_the_wire_range_still_reports_on_both_paths() -> None:
    """Direct (autopilot port) and radio paths pack through the same Encoder: an absurd climb
    rate is sent clipped, counted, logged once, and nothing raises."""
    w = make_world()
    w.radio.members[("127.0.0.1", 40002)] = [255, 0.0]
    v = w.vehicles[0]
    w.alt[0] = 3000.0
    w.vz[0] = 1000.0  # 100,000 cm/s: beyond int16
    v.send(v.msg_global_position_int(w.sim_t))
    w.radio.deliver(v.enc.pack(v.msg_global_position_int(w.sim_t)), v.sysid, None)
    gpi = [m for m in sent(w, to=GCS) if m.get_type() == "GLOBAL_POSITION_INT"]
    assert gpi[-1].vz == -32768 and gpi[-1].relative_alt == 3_000_000
    assert w.radio.transport.sent and w.stats()["fields_clamped"] == 2


# ------------------------------------------------------------------ items 2-3: TIMESYNC, intervals


def test_timesync_request_is_answered() -> None:
    w = make_world()
    run(w, 1.0)
    m0 = mark(w)
    feed(w, M.MAVLink_timesync_message(0, 123456789))
    ts = [m for m in sent(w, 1, m0) if m.get_type() == "TIMESYNC"]
    assert len(ts) == 1 and ts[0].ts1 == 123456789
    assert ts[0].tc1 == pytest.approx(w.sim_t * 1e9, rel=1e-6)
    m0 = mark(w)
    feed(w, M.MAVLink_timesync_message(5, 6))  # a reply, not a request: no answer
    assert not [m for m in sent(w, 1, m0) if m.get_type() == "TIMESYNC"]
    assert w.counters["handler_errors"] == 0


@pytest.mark.parametrize("us", [3e9, 1e30, -1e30, -5.0, math.nan, math.inf, 61e6])
def test_absurd_message_intervals_are_denied_and_streams_keep_going(us: float) -> None:
    w = make_world()
    for msgid in (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_ATTITUDE):
        assert command(w, M.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, us) == M.MAV_RESULT_DENIED
    m0 = mark(w)
    run(w, 3.0)
    types = [m.get_type() for m in sent(w, 1, m0)]
    assert types.count("HEARTBEAT") == 3 and types.count("ATTITUDE") == 30


def test_message_interval_limits_and_get_reports_them() -> None:
    w = make_world()
    hb, att = M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_ATTITUDE

    def get(msgid: int) -> int:
        m0 = mark(w)
        assert command(w, M.MAV_CMD_GET_MESSAGE_INTERVAL, msgid) == M.MAV_RESULT_ACCEPTED
        iv = [m for m in sent(w, 1, m0) if m.get_type() == "MESSAGE_INTERVAL"]
        assert len(iv) == 1 and iv[0].message_id == msgid
        return iv[0].interval_us

    assert get(hb) == 1_000_000
    assert command(w, M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 60e6) == M.MAV_RESULT_ACCEPTED
    assert get(att) == 60_000_000
    assert command(w, M.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1) == M.MAV_RESULT_ACCEPTED
    assert get(att) == -1
    assert command(w, M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 1) == M.MAV_RESULT_ACCEPTED
    assert get(att) == 50_000  # served at the physics step
    assert command(w, M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0) == M.MAV_RESULT_ACCEPTED
    assert get(att) == 100_000  # the default, 10 Hz
    # HEARTBEAT: faster is fine, slower than 1 Hz or off is not
    assert command(w, M.MAV_CMD_SET_MESSAGE_INTERVAL, hb, 500_000) == M.MAV_RESULT_ACCEPTED
    assert get(hb) == 500_000
    for us in (-1, 2e6):
        assert command(w, M.MAV_CMD_SET_MESSAGE_INTERVAL, hb, us) == M.MAV_RESULT_DENIED
    assert get(hb) == 500_000


# ------------------------------------------------------------------ items 4-6: flags, summary


def test_gcs_host_that_does_not_resolve_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(MfswarmError, match="cannot resolve host 'no.such.host.invalid'"):
        parse_endpoint("udp:no.such.host.invalid:5000")
    assert parse_endpoint("localhost:14550") == ("127.0.0.1", 14550)
    assert standalone(cli_mavsim.register, ["sim", "--gcs", "udp:no.such.host.invalid:5000"]
                      ) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cannot resolve host" in err and "ready" not in err


def test_gcs_off_the_machine_needs_a_non_loopback_bind(capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    assert standalone(cli_mavsim.register, ["sim", "--gcs", "udp:10.1.2.3:14550"]) == 2
    err = capsys.readouterr().err
    assert "not reachable from --bind 127.0.0.1" in err and "--bind 0.0.0.0" in err
    cfg = SimConfig(vehicles=1, scenario=Scenario.load("default"), gcs=[("10.1.2.3", 14550)],
                    bind="0.0.0.0")
    cfg.validate()


def test_signing_key_file_forms(tmp_path: Path) -> None:
    raw = bytes(range(32))
    f = tmp_path / "k"
    f.write_bytes(raw)
    assert read_signing_key(f) == (raw, "32 raw bytes")
    f.write_text(raw.hex() + "\n")
    assert read_signing_key(f) == (raw, "64 hex digits")
    f.write_text("correct horse battery staple\n")
    assert read_signing_key(f) == (hashlib.sha256(b"correct horse battery staple").digest(),
                                   "passphrase")
    for content, why in ((raw[:31], "31 bytes of binary data"),
                         (raw + b"\x00", "33 bytes of binary data"),
                         (raw.hex()[:63].encode(), "63 hex digits"),
                         (b"\n \n", "is empty")):
        f.write_bytes(content)
        with pytest.raises(MfswarmError, match=why):
            read_signing_key(f)


def test_sim_says_which_signing_key_form_it_read(tmp_path: Path, monkeypatch,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "k"
    f.write_bytes(bytes(range(31)))
    assert standalone(cli_mavsim.register, ["sim", "--signing-key", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "31 bytes of binary data" in err

    async def fake_serve(cfg: SimConfig) -> dict:
        return {"sim_time_s": 1.0, "wall_time_s": 1.0, "cpu_fraction": 0.1, "tx_packets": 5,
                "overruns": 0, "lag_max_s": 0.0, "counters": {"handler_errors": 3},
                "fields_clamped": 2, "radio": {"rx": {"garbage_bytes": 0}},
                "rx": {"packets": 1, "garbage_bytes": 0, "bad_frames": 0,
                       "unsigned_rejected": 0, "bad_signature_rejected": 0}}

    monkeypatch.setattr("sim.mavsim.world.serve", fake_serve)
    f.write_text("a passphrase\n")
    assert standalone(cli_mavsim.register, ["sim", "--signing-key", str(f), "--gcs", "none"]
                      ) == 0
    err = capsys.readouterr().err
    assert f"signing key: {f} read as passphrase" in err
    # item 6: the exit summary names handler errors (and clipped fields)
    assert '"handler_errors": 3' in err and '"fields_clamped": 2' in err


def test_node_link_counts_handler_exceptions_apart_from_bad_frames(
        capsys: pytest.CaptureFixture[str]) -> None:
    from mfbase.mavlink import make_link

    def handler(msg: object, raw: bytes) -> None:
        raise ZeroDivisionError("boom")

    link = make_link("udpin:127.0.0.1:9", handler, "autopilot")  # never opened
    buf = M.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(M.MAVLink(None, 1, 1))
    link._feed(buf)
    link._feed(buf)
    assert link.stats.handler_errors == 2 and link.stats.bad_frames == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ZeroDivisionError('boom')" in err and "autopilot link" in err
    assert "HEARTBEAT" in err


# ------------------------------------------------------------------ the seeded fuzz


@pytest.mark.parametrize("seed", [0])
def test_seeded_fuzz_of_the_simulator(seed: int) -> None:
    """8000 hostile datagrams (huge finite parameters, absurd intervals and takeoffs, hostile
    field values, corrupt and random bytes) to 3 vehicles' autopilot ports and the radio,
    interleaved with 40 s of simulated flight: no handler raises, nothing escapes the physics
    or the telemetry, and afterwards every vehicle still streams HEARTBEAT and answers
    PARAM_REQUEST_READ."""
    n = 3
    w = make_world(vehicles=n, seed=seed)
    traffic = HostileTraffic(seed, n)

    async def fuzz() -> None:  # in a loop: the mission upload's retry timers need one
        for i in range(8000):
            data, target = traffic.datagram()
            addr = ("127.0.0.1", 40000 + i % 5)
            if target == 0:
                w.radio.datagram_received(data, addr)
            else:
                w.vehicle_rx(w.vehicles[target - 1], data, addr)
            if i % 10 == 9:
                run(w, w.dt)
                await asyncio.sleep(0)

    asyncio.run(fuzz())
    assert w.sim_t == pytest.approx(40.0)
    assert w.counters["handler_errors"] == 0, dict(w.counters)
    assert traffic.counts["sequence"] > 20 and w.counters["param_set_refused"] > 50
    assert w.rx.garbage_bytes > 10_000 and w.rx.bad_frames > 100
    for v in w.vehicles:
        feed(w, M.MAVLink_command_long_message(v.sysid, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                               M.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0),
             v.sysid)
    m0 = [mark(w, s) for s in range(1, n + 1)]
    run(w, 3.0)
    for s in range(1, n + 1):
        feed(w, M.MAVLink_param_request_read_message(s, 1, b"COM_OF_LOSS_T", -1), s)
        out = sent(w, s, m0[s - 1])
        assert sum(m.get_type() == "HEARTBEAT" for m in out) >= 3, s
        pv = [m for m in out if m.get_type() == "PARAM_VALUE"]
        assert pv and pv[-1].param_id == "COM_OF_LOSS_T", s
        assert 0 <= pv[-1].param_value <= 60


def test_mission_item_that_is_not_a_position_ends_the_upload() -> None:
    w = make_world()
    for x, y, err in ((math.nan, 0.0, M.MAV_MISSION_INVALID_PARAM5_X),
                      (47.0, math.inf, M.MAV_MISSION_INVALID_PARAM6_Y),
                      (91.0, 8.0, M.MAV_MISSION_INVALID_PARAM5_X)):
        feed(w, M.MAVLink_mission_count_message(1, 1, 2, 0))
        m0 = mark(w)
        feed(w, M.MAVLink_mission_item_message(1, 1, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                                               M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, x, y,
                                               20.0))
        acks = [m for m in sent(w, 1, m0) if m.get_type() == "MISSION_ACK"]
        assert [a.type for a in acks] == [err] and w.vehicles[0].upload is None
    assert w.counters["handler_errors"] == 0
