"""Ground station pieces without a UI: URLs, the tlog, the fleet model, sweeps and the query
grammar (the live descriptors: tests/test_gcs_live.py)."""

from __future__ import annotations

import asyncio
import json
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from gcs import commands as cmd
from gcs import query as q
from gcs.fleet import Fleet, px4_mode_name
from gcs.link import USED_MSGIDS, MavLink, TlogWriter, parse_url
from mfbase.errors import MfswarmError
from mfbase.geo import area_to_latlon


@pytest.mark.parametrize("url,kind,host,port", [
    ("udpin:0.0.0.0:14550", "udpin", "0.0.0.0", 14550),
    ("udp:127.0.0.1:14551", "udpin", "127.0.0.1", 14551),
    ("udpout:10.0.0.2:14550", "udpout", "10.0.0.2", 14550),
    ("/dev/ttyUSB0:57600", "serial", "/dev/ttyUSB0", 57600),
    ("serial:/dev/ttyACM0:115200", "serial", "/dev/ttyACM0", 115200),
])
def test_parse_url_accepts_pymavlink_forms(url: str, kind: str, host: str, port: int) -> None:
    ep = parse_url(url)
    assert (ep.kind, ep.host, ep.baud if kind == "serial" else ep.port) == (kind, host, port)
    assert ep.url == url


@pytest.mark.parametrize("url,needle", [
    ("", "empty"), ("tcp:1.2.3.4:5", "unknown scheme"), ("udpin:14550", "HOST:PORT"),
    ("udp:host:port", "not a number"), ("udp:1.2.3.4:70000", "outside"),
    ("/dev/ttyUSB0:12345", "baud"), ("udpmcast:239.1.2.3:14600", "multicast"),
])
def test_parse_url_rejects_malformed_with_a_clear_message(url: str, needle: str) -> None:
    with pytest.raises(MfswarmError, match=needle):
        parse_url(url)


async def test_unbindable_and_unresolvable_urls_are_errors() -> None:
    link = MavLink(parse_url("udpin:192.0.2.77:14550"), lambda *a: None)
    with pytest.raises(MfswarmError, match="cannot listen"):
        await link.open()
    link = MavLink(parse_url("udpout:no-such-host.invalid:14550"), lambda *a: None)
    with pytest.raises(MfswarmError, match="cannot resolve"):
        await link.open()
    link = MavLink(parse_url("/dev/does-not-exist:57600"), lambda *a: None)
    with pytest.raises(MfswarmError, match="cannot open"):
        await link.open()


def test_tlog_reads_back_with_pymavlink(tmp_path: Path) -> None:
    path = tmp_path / "x.tlog"
    tl = TlogWriter(path)
    mav = M.MAVLink(None, 3, 1)
    for i in range(5):
        tl.write(M.MAVLink_heartbeat_message(2, 12, 0, i, 4, 3).pack(mav), 1.7e9 + i)
    tl.close()
    m = mavutil.mavlink_connection(str(path))
    got = []
    while (x := m.recv_match()) is not None:
        got.append((x.get_type(), x.custom_mode, round(x._timestamp, 3)))
    assert got == [("HEARTBEAT", i, 1.7e9 + i) for i in range(5)]


def _gpi(mav: M.MAVLink, x: float, y: float, alt: float = 10.0) -> M.MAVLink_message:
    lat, lon = area_to_latlon(x, y, 59.89, 10.62)
    msg = M.MAVLink_global_position_int_message(1000, int(lat * 1e7), int(lon * 1e7),
                                                int((5 + alt) * 1000), int(alt * 1000), 300, 400,
                                                0, 0)
    msg.pack(mav)
    return msg


def _decoded(mav: M.MAVLink, msg: M.MAVLink_message) -> M.MAVLink_message:
    return M.MAVLink(None, 0, 0).decode(bytearray(msg.pack(mav)))


def test_fleet_model_health_and_positions() -> None:
    t = [100.0]
    fleet = Fleet((59.89, 10.62), clock=lambda: t[0])
    mav = M.MAVLink(None, 7, 1)
    hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                     M.MAV_MODE_FLAG_SAFETY_ARMED, (6 << 16), 4, 3)
    fleet.handle(_decoded(mav, hb))
    fleet.handle(_decoded(mav, _gpi(mav, 250.0, 750.0)))
    v = fleet.get(7)
    assert v.armed and v.mode == "OFFBRD"
    assert abs(v.x_m - 250.0) < 0.05 and abs(v.y_m - 750.0) < 0.05
    assert abs(v.alt_m - 10.0) < 1e-6 and abs(v.home_amsl_m - 5.0) < 1e-6
    assert abs(v.speed_mps - 5.0) < 1e-9
    assert fleet.buckets()["OK"] == [7]
    st = M.MAVLink_sys_status_message(0xFFFF, 0xFFFF, 0xFFFF & ~M.MAV_SYS_STATUS_SENSOR_GPS, 0,
                                      15000, 0, 8, 0, 0, 0, 0, 0, 0)
    fleet.handle(_decoded(mav, st))
    assert v.health_reason(t[0])[0] == "CRIT"
    t[0] += 4.0
    t[0] += 10.0
    assert fleet.buckets()["LOST"] == [7]
    assert px4_mode_name((4 << 16) | (6 << 24)) == "LAND"
    assert v.landed_state is None  # none heard yet
    for state in (M.MAV_LANDED_STATE_TAKEOFF, M.MAV_LANDED_STATE_IN_AIR):
        fleet.handle(_decoded(mav, M.MAVLink_extended_sys_state_message(0, state)))
        assert v.landed_state == state
    assert M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE in USED_MSGIDS  # the link decodes it


def test_fleet_link_loss_from_sequence_gaps_ignores_relayed_copies() -> None:
    """Copies (relayed over the swarm) and late packets (reordered between the two links) are
    not losses; numbers never seen within the window are."""
    fleet = Fleet(clock=lambda: 0.0)
    mav = M.MAVLink(None, 2, 1)
    fleet.handle(_decoded(mav, M.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3)))
    seqs = [1, 3, 2, 3, 2, 6, 7]  # 2 late, 3 and 2 copies; 4 and 5 never arrive
    seqs += [(8 + k) & 0xFF for k in range(300)]  # wraps around; pushes 4, 5 out of the window
    for seq in seqs:
        fleet.track_seq(2, 1, seq, 0)
    fleet.roll_link_window()
    heard = 5 + 300
    assert fleet.get(2).loss_pct == pytest.approx(100 * 2 / (heard + 2))

async def test_sweep_broadcast_then_retries_until_everyone_acks(tmp_path: Path) -> None:
    """Broadcast once; vehicle 2 answers the broadcast, 3 only its 2nd targeted retry, 4 never;
    DENIED is final. Every send and ack lands in the audit log."""
    sent: list[tuple[int, int]] = []
    audit = cmd.AuditLog(tmp_path / "a.jsonl")
    disp = cmd.Dispatcher(lambda m, s: sent.append((s, m.confirmation)) or 1, audit,
                          retry_s=0.05, timeout_s=0.5)
    spec = cmd.select_primitive(4667, 0x619A99, broadcast=True)
    sweep = disp.new_sweep(spec, [2, 3, 4, 5])

    class Ack:
        def __init__(self, result: int) -> None:
            self.command, self.result, self.target_system = 31010, result, 255

    async def acks() -> None:
        await asyncio.sleep(0.01)
        disp.on_ack(2, 191, Ack(M.MAV_RESULT_ACCEPTED))
        disp.on_ack(5, 191, Ack(M.MAV_RESULT_DENIED))
        while sum(1 for s, _ in sent if s == 3) < 2:
            await asyncio.sleep(0.01)
        disp.on_ack(3, 1, Ack(M.MAV_RESULT_ACCEPTED))  # wrong component: ignored
        disp.on_ack(3, 191, Ack(M.MAV_RESULT_ACCEPTED))

    task = asyncio.create_task(acks())
    summ = await disp.run(sweep)
    await task
    assert summ == {"ok": [2, 3], "pending": [], "rejected": [5], "timeout": [4]}
    assert sent[0] == (0, 0)  # the broadcast
    assert all(s in (3, 4) for s, _ in sent[1:])
    assert [c for s, c in sent if s == 4][:3] == [1, 2, 3]  # confirmation counts up
    assert sweep.states[4].text() == "SEL no ack" and sweep.states[5].text() == "SEL DENY"
    audit.close()
    events = [json.loads(x) for x in (tmp_path / "a.jsonl").read_text().splitlines()]
    kinds = [e["event"] for e in events]
    assert kinds[0] == "command" and kinds[-1] == "done"
    acks = [e for e in events if e["event"] == "ack"]
    assert len(acks) == 4 and sum(bool(e.get("unsolicited")) for e in acks) == 1  # compid 1
    assert events[-1]["no_ack"] == [4] and events[-1]["rejected"] == [5]
    assert events[1]["params"][:2] == [4667.0, float(0x619A99)]


def test_select_primitive_params_are_float32_exact() -> None:
    spec = cmd.select_primitive(2**24 - 1, 2**24 - 1, False)
    p = np.array(spec.params_for(1), dtype=np.float32)
    assert int(p[0]) == 2**24 - 1 and int(p[1]) == 2**24 - 1
    with pytest.raises(MfswarmError):
        cmd.select_primitive(2**24, 1, False)


def test_query_grammar_and_ranking() -> None:
    d = np.array([[0.1, 0.8, 0.5], [0.6, 0.75, 0.2], [0.9, 0.5, 0.3], [0.6, 0.9, 0.9]])
    f = np.array([0.5, 0.4, 0.9, 0.7])
    rows = q.run(q.parse("network >= 0.7, most exploration"), d, f)
    assert rows.tolist() == [3, 1, 0]  # 3 and 1 tie on exploration: fitness decides
    assert q.run(q.parse("net>=0.7 and least loc"), d, f).tolist() == [1, 0, 3]
    assert q.run(q.parse("e ~ 0.55"), d, f).tolist()[:2] == [3, 1]
    assert q.run(q.parse("fitness > 0.8"), d, f).tolist() == [2]
    assert q.run(q.parse("localisation = 0.3"), d, f).tolist() == [2]
    assert q.parse("most exploration, network >= 0.7").describe() == \
        "network >= 0.7, most exploration"
    for bad, needle in [("", "empty"), ("network >> 3", "cannot read"),
                        ("most speed", "unknown name"), ("most", "cannot read")]:
        with pytest.raises(q.QueryError, match=needle):
            q.parse(bad)


def test_query_on_predictions_and_single_flight_bands() -> None:
    """With predictions the query goes by the prediction means; 'surely' by the band."""
    d = np.array([[0.1, 0.8, 0.5], [0.6, 0.75, 0.2], [0.9, 0.5, 0.3]])
    f = np.array([0.5, 0.4, 0.9])
    q10 = d - np.array([[0.05, 0.02, 0.1], [0.1, 0.2, 0.1], [0.1, 0.1, 0.1]])
    q90 = d + 0.1
    both = q.parse("surely network >= 0.7")
    assert both.needs_band and both.describe() == "surely network >= 0.7"
    assert q.run(both, d, f, q10=q10, q90=q90).tolist() == [0]  # row 1's band reaches 0.55
    assert q.run(q.parse("network >= 0.7"), d, f, q10=q10, q90=q90).tolist() == [0, 1]
    assert q.run(q.parse("reliably loc < 0.45"), d, f, q10=q10, q90=q90).tolist() == [2, 1]
    assert q.run(q.parse("surely e = 0.55"), d, f, q10=q10, q90=q90).tolist() == [1]
    assert q.run(q.parse("surely e > 0.5, most network"), d, f, q10=q10, q90=q90).tolist() \
        == [2]
    with pytest.raises(q.QueryError, match="'surely' needs single-flight predictions.*"
                                           "repertoire predict"):
        q.run(both, d, f)
    for bad in ("surely fitness > 0.5", "surely net ~ 0.5"):
        with pytest.raises(q.QueryError, match="takes a comparison"):
            q.parse(bad)


def test_band_against_live_values() -> None:
    from gcs.live import Band, compact

    b = Band(0.36, 0.25, 0.47, predicted=True)
    assert [b.where(x) for x in (0.1, 0.25, 0.4, 0.47, 0.9, None)] == \
        ["lo", "in", "in", "in", "hi", ""]
    assert b.text() == ".25-.47 mean .36"
    assert Band(0.5, 0.1, 0.8, wide=True, predicted=True).text().endswith(" !")
    filed = Band(0.53, std=0.012)
    assert filed.where(0.2) == "" and filed.text() == "filed 0.53±0.01"
    assert Band(0.53).text() == "filed 0.53"
    assert [compact(x) for x in (0.0, 0.364, 0.999, 1.0, 1.234)] == \
        [".00", ".36", "1.0", "1.0", "1.2"]


def test_a_live_ground_station_starts_its_audit_log_with_the_session_line(
        tmp_path: Path) -> None:
    """The first line of a live session's audit log names the software and the repertoire the
    operator picks from (file, id, size), for the post-flight report."""
    from support import PUBLISHED

    from gcs.app import GcsApp
    from mfbase.version import software_version
    from repertoires.repertoire import Repertoire

    rep = Repertoire.load(PUBLISHED)
    audit = tmp_path / "gcs.audit.jsonl"
    app = GcsApp(repertoire=rep, audit_path=audit, repertoire_path=PUBLISHED)
    app.audit.close()
    first = json.loads(audit.read_text().splitlines()[0])
    assert first["event"] == "session"
    assert first["software"] == f"mfswarm {software_version()}"
    assert (first["repertoire"], first["repertoire_id"], first["elites"]) == (
        str(PUBLISHED.resolve()), rep.repertoire_id, len(rep))


def test_no_verdict_on_a_flight_before_its_descriptors_exist() -> None:
    """Before the end snapshot a live value gets no lo / in / hi (``..``: the band is for the
    flight's descriptor, which does not exist yet; a yellow ``lo`` an operator takes for a
    failing primitive is a false alarm), except a growing value (exploration) already above the
    band, which is ``hi`` for good; the flight's descriptor is judged as before."""
    from gcs.live import Band

    b = Band(0.36, 0.25, 0.47, predicted=True)
    assert [b.where(x, pending=True) for x in (0.1, 0.3, 0.9, None)] == ["..", "..", "..", ""]
    assert [b.where(x, pending=True, growing=True) for x in (0.1, 0.3, 0.9)] == \
        ["..", "..", "hi"]
    assert [b.where(x) for x in (0.1, 0.3, 0.9)] == ["lo", "in", "hi"]


def test_a_node_carrying_another_repertoire_is_shown_as_such() -> None:
    """An onboard node's ``REP_ID`` is kept per vehicle; the fleet table shows ``other`` for a
    node flying a cell of another repertoire (its label here would name another controller),
    the cell's label for a node carrying ours."""
    from gcs.widgets.fleet_table import COLUMNS, row_values

    fleet = Fleet(clock=lambda: 0.0)
    for sysid, rid in ((1, 0xA4CF6B), (2, 0x123456)):
        node = M.MAVLink(None, sysid, 191)
        fleet.handle(_decoded(node, M.MAVLink_heartbeat_message(
            M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 4895, 4, 3)))
        fleet.handle(_decoded(node, M.MAVLink_named_value_int_message(0, b"REP_ID", rid)))
    assert (fleet.get(1).repertoire_id, fleet.get(2).repertoire_id) == (0xA4CF6B, 0x123456)
    prim = [c[0] for c in COLUMNS].index("prim")
    assert row_values(fleet.get(1), 0.0, False, {4895: "HHH"}, 0xA4CF6B)[prim] == "HHH"
    assert row_values(fleet.get(2), 0.0, False, {4895: "HHH"}, 0xA4CF6B)[prim] == "other"
