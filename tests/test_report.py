"""``mfswarm report``: the tlog reader (what is refused, what is a warning), the analysis of a
hand-built flight with known answers, a real MAVProxy tlog, the page, and the descriptor series.

The MAVProxy log (tests/data/mavproxy-px4-sim.tlog) was recorded by MAVProxy 1.8.75 against
mfswarm's simulator (tests/data/make_mavproxy_tlog.sh): MAVProxy's own tlog writer and format.
The ground station's own tlog of a real flight is reported in
tests/test_gcs_pilot.py::test_fly_with_the_real_onboard_nodes.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M
from support import PUBLISHED, ROOT  # tests/ on sys.path

from gcs.link import TlogWriter
from gcs.report import analyse, make_report
from gcs.report.analysis import lost_vehicles
from mfbase.geo import area_to_latlon
from mfbase.mavlink import TlogError, read_tlog
from repertoires.repertoire import Repertoire
from sim import Scenario
from sim.flightlog import FlightLog, descriptor_series, flight_descriptors

DATA = ROOT / "tests" / "data"
MAVPROXY = DATA / "mavproxy-px4-sim.tlog"
T0 = 1.7e9
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
OFFBOARD = 6 << 16
HOLD = (4 << 16) | (3 << 24)


class Writer:
    """A tlog written message by message, each source with its own sequence numbers."""

    def __init__(self, path: Path) -> None:
        self.w = TlogWriter(path, lambda: T0)
        self.mav: dict[tuple[int, int], M.MAVLink] = {}

    def put(self, t: float, src: int, comp: int, msg: M.MAVLink_message,
            skip_seq: int = 0) -> None:
        mav = self.mav.setdefault((src, comp), M.MAVLink(None, src, comp))
        mav.seq = (mav.seq + skip_seq) & 0xFF
        self.w.write(msg.pack(mav), T0 + t)
        mav.seq = (mav.seq + 1) & 0xFF  # pack() does not advance it

    def close(self) -> None:
        self.w.close()


def synthetic_flight(path: Path, cell: int, rep_id: int) -> None:
    """Three PX4 vehicles for 100 s, telemetry at 5 Hz; their nodes select ``cell`` at 8 s and
    fly it engaged from 10 to 70 s. Vehicle 2 loses 10 of its packets (sequence gaps) around
    30 s; vehicle 3 falls silent from 40 to 52 s and reports a failsafe at 39.5 s. The GCS
    (255) sends SELECT (broadcast, then retries to 3) at 8 s: 1 and 2 accept, 3 never answers;
    ENGAGE to each at 10 s: 1 accepts, 2 DENIED, 3 accepts after one retry."""
    w = Writer(path)
    cmd = [
        (8.0, M.MAVLink_command_long_message(0, 191, 31010, 0, cell, rep_id, 0, 0, 0, 0, 0)),
        (8.5, M.MAVLink_command_long_message(3, 191, 31010, 1, cell, rep_id, 0, 0, 0, 0, 0)),
        (9.0, M.MAVLink_command_long_message(3, 191, 31010, 2, cell, rep_id, 0, 0, 0, 0, 0)),
        (10.0, M.MAVLink_command_long_message(1, 191, 31011, 0, 1, 0, 0, 0, 0, 0, 0)),
        (10.0, M.MAVLink_command_long_message(2, 191, 31011, 0, 1, 0, 0, 0, 0, 0, 0)),
        (10.0, M.MAVLink_command_long_message(3, 191, 31011, 0, 1, 0, 0, 0, 0, 0, 0)),
        (10.5, M.MAVLink_command_long_message(3, 191, 31011, 1, 1, 0, 0, 0, 0, 0, 0)),
    ]
    acks = [(8.1, 1, 31010, 0), (8.2, 2, 31010, 0), (10.05, 1, 31011, 0),
            (10.1, 2, 31011, M.MAV_RESULT_DENIED), (10.6, 3, 31011, 0)]
    events = []
    for t, m in cmd:
        events.append((t, 255, 190, m, 0))
    for t, s, c, r in acks:
        events.append((t, s, 191, M.MAVLink_command_ack_message(c, r, 0, 0, 255, 190), 0))
    events.append((39.5, 3, 1, M.MAVLink_statustext_message(
        M.MAV_SEVERITY_WARNING, b"Failsafe: offboard signal lost, holding position"), 0))
    for k in range(500):
        t = 0.2 * k
        for s in (1, 2, 3):
            if s == 3 and 40.0 <= t < 52.0:
                continue
            engaged = 10.0 <= t < 70.0
            mode = OFFBOARD if engaged else HOLD
            x, y = 100.0 * s + 2.0 * t, 300.0 + 3.0 * t
            lat, lon = area_to_latlon(x, y, 59.89, 10.62)
            skip = 10 if (s == 2 and k == 150) else 0
            if k % 5 == 0:
                events.append((t, s, 1, M.MAVLink_heartbeat_message(
                    M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, ARMED, mode, 4, 3), skip))
                skip = 0
                active = cell if t >= 8.0 else 0xFFFFFFFF
                events.append((t, s, 191, M.MAVLink_heartbeat_message(
                    M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, active,
                    M.MAV_STATE_ACTIVE if engaged else M.MAV_STATE_STANDBY, 3), 0))
            events.append((t, s, 1, M.MAVLink_global_position_int_message(
                int(t * 1000), int(lat * 1e7), int(lon * 1e7), 20000, 20000, 200, 300, 0, 0),
                skip))
    events.sort(key=lambda e: e[0])
    for t, s, c, m, skip in events:
        w.put(t, s, c, m, skip)
    w.close()


@pytest.fixture(scope="module")
def rep() -> Repertoire:
    """The published repertoire without its prediction block: the known-flight tests check the
    fallback band (the filed mean ± std, said so); the block's band is checked on its own."""
    return Repertoire.load(PUBLISHED).with_predictions(None)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory, rep: Repertoire) -> Path:  # noqa: ANN001
    p = tmp_path_factory.mktemp("syn") / "flight.tlog"
    synthetic_flight(p, int(rep.elites.index[0]), rep.repertoire_id)
    return p


# ------------------------------------------------------------------------------ the reader

def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mfswarm_cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("kind,needle", [
    ("empty", "is empty"), ("random", "not MAVLink telemetry"), ("npz", "zip archive"),
    ("text", "text file"), ("dataflash", "DataFlash"), ("missing", "no such file")])
def test_foreign_files_are_refused_in_one_line(tmp_path: Path, kind: str, needle: str) -> None:
    p = tmp_path / "x.tlog"
    if kind == "random":
        p.write_bytes(np.random.default_rng(1).bytes(100_000))
    elif kind == "npz":
        p.write_bytes(PUBLISHED.read_bytes())
    elif kind == "text":
        p.write_text('{"t": 1, "event": "send"}\n' * 200)
    elif kind == "dataflash":
        p.write_bytes((b"\xa3\x95\x80\x80" + bytes(85)) * 300)
    elif kind == "empty":
        p.write_bytes(b"")
    with pytest.raises(TlogError, match=needle):
        read_tlog(p)
    r = _cli("report", str(p), "--out", str(tmp_path / "out"))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, r.stderr
    assert not (tmp_path / "out" / "report.html").exists()


def test_a_log_cut_mid_packet_is_read_with_a_warning(tmp_path: Path, synthetic: Path) -> None:
    """Power loss: the last packet is incomplete. Everything before it is reported, the page
    and stderr say so, exit 0."""
    whole = read_tlog(synthetic)
    cut = tmp_path / "cut.tlog"
    data = synthetic.read_bytes()
    cut.write_bytes(data[:-7])
    t = read_tlog(cut)
    assert len(t) == len(whole) - 1 and t.tail_bytes > 0
    assert any("incomplete packet" in w for w in t.warnings)
    r = _cli("report", str(cut), "--repertoire", str(PUBLISHED), "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    assert "warning: the log ends in an incomplete packet" in r.stderr
    assert "incomplete packet" in (tmp_path / "o" / "report.html").read_text()


def test_corrupt_bytes_inside_are_skipped_with_a_warning(tmp_path: Path,
                                                         synthetic: Path) -> None:
    data = synthetic.read_bytes()
    mid = len(data) // 2
    bad = tmp_path / "bad.tlog"
    bad.write_bytes(data[:mid] + b"\x00\xff" * 50 + data[mid:])
    t = read_tlog(bad)
    assert len(t) >= len(read_tlog(synthetic)) - 3
    assert any("corrupt bytes" in w for w in t.warnings)


# ------------------------------------------------------------------------------ analysis

def test_analysis_of_a_known_flight(synthetic: Path, rep: Repertoire) -> None:
    cell = int(rep.elites.index[0])
    f = analyse(read_tlog(synthetic), rep)
    assert sorted(f.tracks) == [1, 2, 3] and f.ground == [255]
    assert f.frame == "area" and f.clock_rate == 1.0
    assert not any("repertoire" in w for w in f.warnings + f.notes)  # flown from this one
    assert abs(f.duration_s - 99.8) < 1e-6
    # commands: one SELECT sweep (broadcast + 2 retries to 3), one ENGAGE sweep (3 sends at
    # once, a retry to 3)
    assert [s.name for s in f.sweeps] == ["SELECT_PRIMITIVE", "ENGAGE"]
    sel, eng = f.sweeps
    assert sel.broadcast and sel.compid == 191
    assert {s: (r.result, r.attempts) for s, r in sel.targets.items()} == {
        1: ("ACCEPTED", 1), 2: ("ACCEPTED", 1), 3: ("", 3)}
    assert abs(sel.targets[1].latency_s - 0.1) < 1e-6
    assert {s: r.result for s, r in eng.targets.items()} == {1: "ACCEPTED", 2: "DENIED",
                                                              3: "ACCEPTED"}
    assert eng.targets[3].attempts == 2 and abs(eng.targets[3].latency_s - 0.6) < 1e-6
    # link: vehicle 2 lost exactly the 10 packets it skipped; 3 was silent 40-52 s
    assert f.tracks[2].lost == 10 and f.tracks[1].lost == 0
    assert f.tracks[3].lost == 0  # a silence with sequence numbers carrying on is not a gap
    assert [(round(a, 1), round(b, 1)) for a, b in f.tracks[3].silences] == [(39.8, 52.0)]
    assert lost_vehicles(f) == [3]
    # modes and the failsafe
    assert [m for _t, m in f.tracks[1].modes] == ["HOLD", "OFFBRD", "HOLD"]
    fs = [e for e in f.events if e.failsafe]
    assert len(fs) == 1 and fs[0].sysid == 3 and "offboard signal lost" in fs[0].text
    # primitives: each node selected the cell at 8 s, engaged 10-70 s; the swarm segment
    segs = f.tracks[1].segments
    assert [(s.cell, s.engaged) for s in segs] == [(None, False), (cell, False), (cell, True),
                                                   (cell, False)]
    (sw,) = f.swarm_segments
    assert sw.cell == cell and sw.vehicles == [1, 2, 3]
    assert 9.0 <= sw.t0 <= 11.0 and 69.0 <= sw.t1 <= 71.0
    assert len(sw.tau) and sw.final is None and "of the 800 s" in sw.note
    assert sw.band is not None and "no prediction block" in sw.band_kind
    assert "3 vehicles flew it" in sw.note
    # the shipped file has predictions: the band is the cell's q10 / mean / q90 of one flight
    full = Repertoire.load(PUBLISHED)
    (sw2,) = analyse(read_tlog(synthetic), full).swarm_segments
    p = full.flat(cell).prediction
    assert "prediction block, 100 simulations" in sw2.band_kind
    np.testing.assert_array_equal(np.asarray(sw2.band)[:, [0, 2]], np.stack([p.q10, p.q90], 1))


def test_engage_then_disengage_within_a_second_are_two_sweeps() -> None:
    """ENGAGE and DISENGAGE share a command id (param1 1 / 0), as ARM and DISARM do: an
    operator who disengages right after engaging (well inside SWEEP_JOIN_S) sends a second
    command, and its acknowledgements belong to it, not to the engage (the ground-station pilot
    flight once lost its DISENGAGE sweep this way on a fast machine)."""
    from gcs.commands import MAV_CMD_ENGAGE
    from gcs.report.analysis import SWEEP_JOIN_S, Track, _sweeps

    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    up = M.MAVLink(None, srcSystem=1, srcComponent=191)
    dt = SWEEP_JOIN_S / 4

    def cmd(p1: float, target: int) -> M.MAVLink_command_long_message:
        m = M.MAVLink_command_long_message(target, 191, MAV_CMD_ENGAGE, 0, p1, 0, 0, 0, 0, 0, 0)
        m.pack(mav)
        return m

    def ack(sysid: int, result: int) -> M.MAVLink_command_ack_message:
        m = M.MAVLink_command_ack_message(MAV_CMD_ENGAGE, result)
        up.srcSystem = sysid
        m.pack(up)
        return m

    commands = [(0.0, cmd(1, 1)), (0.0, cmd(1, 2)), (dt, cmd(0, 1)), (dt, cmd(0, 2)),
                (2 * dt, cmd(1, 1)), (2 * dt, cmd(1, 2))]  # engage again: joins the first
    acks = [(0.5 * dt, ack(1, M.MAV_RESULT_ACCEPTED)), (0.5 * dt, ack(2, M.MAV_RESULT_ACCEPTED)),
            (1.5 * dt, ack(1, M.MAV_RESULT_ACCEPTED)), (1.5 * dt, ack(2, M.MAV_RESULT_DENIED))]
    tracks = {i: Track(i) for i in (1, 2)}
    sweeps = _sweeps(commands, acks, tracks)
    assert [s.name for s in sweeps] == ["ENGAGE", "DISENGAGE"]
    eng, dis = sweeps
    assert {i: r.result for i, r in eng.targets.items()} == {1: "ACCEPTED", 2: "ACCEPTED"}
    assert {i: r.result for i, r in dis.targets.items()} == {1: "ACCEPTED", 2: "DENIED"}
    assert eng.targets[1].attempts == 2 and dis.targets[1].attempts == 1
    # two selections of different cells, half a second apart: two sweeps; a retry (the same
    # arguments, confirmation 1) joins its own
    from gcs.commands import MAV_CMD_SELECT_PRIMITIVE

    def sel(cell: float, conf: int = 0) -> M.MAVLink_command_long_message:
        m = M.MAVLink_command_long_message(1, 191, MAV_CMD_SELECT_PRIMITIVE, conf, cell, 7.0,
                                           0, 0, 0, 0, 0)
        m.pack(mav)
        return m

    sweeps = _sweeps([(0.0, sel(101)), (dt, sel(202)), (2 * dt, sel(101, 1))], [], tracks)
    assert [(s.name, s.t) for s in sweeps] == [("SELECT_PRIMITIVE", 0.0),
                                               ("SELECT_PRIMITIVE", dt)]
    assert sweeps[0].targets[1].attempts == 2 and sweeps[1].targets[1].attempts == 1


def test_vehicle_clock_rate_is_measured(tmp_path: Path) -> None:
    """A simulator at --speed 4: the vehicles' time_boot runs 4x the log's; descriptors go by
    the vehicles' clock."""
    w = Writer(tmp_path / "fast.tlog")
    for k in range(200):
        t = 0.25 * k
        w.put(t, 1, 1, M.MAVLink_global_position_int_message(int(4000 * t), 598900000,
                                                             106200000, 0, 0, 0, 0, 0, 0))
    w.close()
    f = analyse(read_tlog(tmp_path / "fast.tlog"))
    assert abs(f.clock_rate - 4.0) < 1e-6
    assert any("4.00 x the log's" in n for n in f.notes)


def test_descriptor_series_ends_where_the_flight_descriptors_are() -> None:
    """At the end snapshot the series gives the scenario's exploration and localization (the
    network series is one snapshot, the final value the mean of two); exploration never
    decreases."""
    from sim.trace import simulate_trace

    scn = Scenario.load("default")
    lo, hi = scn.bounds_arrays()
    g = np.random.default_rng(3).uniform(lo, hi)
    tr = simulate_trace(g, scn, seed=3)
    log = FlightLog()
    for t in range(len(tr.positions)):
        for a in range(scn.agents):
            log.add_position(a + 1, float(t), *tr.positions[t, a])
            if t % scn.localization.prediction_period_steps == 0:
                log.add_prediction(a + 1, t + 0.01, *tr.predictions[t, a])
    end_t = (scn.time.n_snapshots - 1) * scn.time.snapshot_period_s
    times = np.arange(50.0, end_t + 1e-9, 50.0)
    s = descriptor_series(log, scn, times)
    final = flight_descriptors(log, scn)
    assert s[-1, 0] == pytest.approx(final[0]) and s[-1, 2] == pytest.approx(final[2])
    assert (np.diff(s[:, 0]) >= 0).all()
    mid = np.searchsorted(times, end_t / 2)
    assert min(1.0, 0.5 * (s[mid, 1] + s[-1, 1])) == pytest.approx(final[1], abs=0.05)


# ------------------------------------------------------------------------------ the page

def _self_contained(html: str) -> None:
    assert not re.search(r"""(src|href)=["'](?!data:|#)""", html), "external resource"
    assert "<script" not in html


def test_page_of_the_known_flight(tmp_path: Path, synthetic: Path, rep: Repertoire) -> None:
    page, f = make_report(synthetic, tmp_path / "r", repertoire=rep, repertoire_text="pub")
    html = page.read_text()
    _self_contained(html)
    for png in ("trajectories.png", "timeline.png", "link.png", "descriptors-1.png"):
        assert (tmp_path / "r" / png).stat().st_size > 5000
        assert f"also {png}" in html
    assert html.count("data:image/png;base64,") == 4
    for needle in ("SELECT_PRIMITIVE", "ENGAGE", "DENIED", "Failsafe: offboard signal lost",
                   "no prediction block", "vehicles silent &gt; 10 s at some point"):
        assert needle in html, needle
    assert not list((tmp_path / "r").glob(".*.tmp"))


def test_report_of_a_mavproxy_tlog(tmp_path: Path) -> None:
    """MAVProxy's log of mfswarm's simulator: 3 PX4 vehicles, MAVProxy (sysid 255) arms,
    takes off, returns, sets a mode and lands vehicle 1, each acknowledged."""
    r = _cli("report", str(MAVPROXY), "--out", str(tmp_path / "mp"))
    assert r.returncode == 0, r.stderr
    assert "3 vehicles" in r.stdout and "5 command sweep(s)" in r.stdout
    f = analyse(read_tlog(MAVPROXY))
    assert sorted(f.tracks) == [1, 2, 3] and {v.autopilot for v in f.tracks.values()} == {"PX4"}
    assert [s.name for s in f.sweeps] == ["ARM", "NAV_TAKEOFF", "NAV_RETURN_TO_LAUNCH",
                                          "DO_SET_MODE", "NAV_LAND"]
    assert all(s.counts() == {"ACCEPTED": 1} and list(s.targets) == [1] for s in f.sweeps)
    modes = [m for _t, m in f.tracks[1].modes]
    assert {"TAKEOFF", "RTL", "LAND"} <= set(modes)
    assert max(f.tracks[1].alt) > 10.0
    html = (tmp_path / "mp" / "report.html").read_text()
    _self_contained(html)
    assert "NAV_RETURN_TO_LAUNCH" in html and "Takeoff complete" in html


def test_report_cli_default_out_dir_and_bad_out(tmp_path: Path) -> None:
    import shutil

    t = tmp_path / "f.tlog"
    shutil.copy(MAVPROXY, t)
    r = _cli("report", str(t))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "f.report" / "report.html").exists()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = _cli("report", str(t), "--out", str(blocker / "sub"))
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "--out" in r.stderr


def test_the_ground_station_does_not_import_matplotlib() -> None:
    """The figures are drawn by the report only; the terminal UI (and the replay) never pay for
    importing matplotlib."""
    r = subprocess.run([sys.executable, "-c", "import sys, gcs.app, gcs.cli, gcs.report, "
                        "mfbase.mavlink; print('matplotlib' in sys.modules)"], cwd=ROOT,
                       capture_output=True, text=True, timeout=120)
    assert r.stdout.strip() == "False", r.stdout + r.stderr


# ------------------------------------------------------------------------------ which repertoire

def test_a_flight_from_another_repertoire_is_not_read_against_the_one_given(
        tmp_path: Path, rep: Repertoire) -> None:
    """The log's accepted selections carry the repertoire id they were made from: a report
    given another file says so and draws no labels, descriptors or predictions from it
    (they would describe other controllers), while the flight itself is still reported."""
    p = tmp_path / "other.tlog"
    other_id = (rep.repertoire_id + 1) % (1 << 24)
    synthetic_flight(p, int(rep.elites.index[0]), other_id)
    f = analyse(read_tlog(p), rep)
    assert any(f"the onboard nodes flew repertoire 0x{other_id:06x}, not the one given "
               f"(0x{rep.repertoire_id:06x})" in w for w in f.warnings), f.warnings
    (sw,) = f.swarm_segments
    assert sw.label == "" and sw.band is None and len(sw.tau) == 0 and sw.final is None
    assert "another repertoire" in sw.note
    assert [s.name for s in f.sweeps] == ["SELECT_PRIMITIVE", "ENGAGE"]  # the flight is there


def test_only_accepted_selections_name_the_repertoire_flown() -> None:
    """A selection every node DENIED (another repertoire's id), or that nobody answered, does
    not say what was flown; an ACCEPTED one (from compid 191, before the next selection)
    does."""
    from gcs.report.analysis import flown_repertoire_ids

    def sel(rid: int) -> M.MAVLink_command_long_message:
        return M.MAVLink_command_long_message(0, 191, 31010, 0, 5, rid, 0, 0, 0, 0, 0)

    def ack(result: int, comp: int = 191) -> M.MAVLink_command_ack_message:
        a = M.MAVLink_command_ack_message(31010, result, 0, 0, 255, 190)
        a.pack(M.MAVLink(None, 1, comp))  # sets the source (system 1, component comp)
        return a

    commands = [(1.0, sel(0xAAAAAA)), (5.0, sel(0xBBBBBB)), (9.0, sel(0xCCCCCC)),
                (30.0, sel(0xDDDDDD))]
    acks = [(1.1, ack(M.MAV_RESULT_DENIED)),       # AAAAAA refused
            (5.1, ack(M.MAV_RESULT_ACCEPTED)),     # BBBBBB flown
            (9.1, ack(M.MAV_RESULT_ACCEPTED, 1)),  # an autopilot's ack: not the node's
            (45.0, ack(M.MAV_RESULT_ACCEPTED))]    # DDDDDD: too late (over 10 s)
    assert flown_repertoire_ids(commands, acks) == {0xBBBBBB}


def test_a_log_without_selections_says_the_repertoire_is_unchecked(rep: Repertoire) -> None:
    f = analyse(read_tlog(MAVPROXY), rep)
    assert any("cannot check that the repertoire given is the one flown" in n
               for n in f.notes), f.notes


def test_report_reads_the_repertoire_the_audit_session_names(tmp_path: Path,
                                                             rep: Repertoire) -> None:
    """Without --repertoire, ``mfswarm report`` reads the file the ground station's audit log
    says the operator flew (its session line), not the default of the day; a session file that
    is gone is said on stderr, and the default is then read (and found not to be the one
    flown)."""
    import json

    from gcs.commands import AuditLog

    flight = tmp_path / "f.tlog"
    synthetic_flight(flight, int(rep.elites.index[0]), rep.repertoire_id)
    audit = tmp_path / "f.audit.jsonl"
    log = AuditLog(audit)
    rec = log.write_session(rep, PUBLISHED)
    log.close()
    assert rec["repertoire"] == str(PUBLISHED.resolve())
    assert rec["repertoire_id"] == rep.repertoire_id and rec["software"].startswith("mfswarm ")
    r = _cli("report", str(flight), "--out", str(tmp_path / "a"))
    assert r.returncode == 0, r.stderr
    assert "not the one given" not in r.stderr, r.stderr
    html = (tmp_path / "a" / "report.html").read_text()
    assert f"{PUBLISHED.name} 0x{rep.repertoire_id:06x}" in html
    # the session's file is gone: said, and the default (another repertoire) is not used
    gone = dict(json.loads(audit.read_text().splitlines()[0]), repertoire=str(tmp_path / "x.npz"))
    audit.write_text(json.dumps(gone) + "\n")
    r = _cli("report", str(flight), "--out", str(tmp_path / "b"))
    assert r.returncode == 0, r.stderr
    assert f"session flew {tmp_path / 'x.npz'}, which is not there any more" in r.stderr
    default_id = Repertoire.load(ROOT / "repertoires" / "default.npz").repertoire_id
    assert default_id != rep.repertoire_id
    assert f"not the one given (0x{default_id:06x})" in r.stderr, r.stderr


def test_flown_repertoire_for_the_report_and_the_replay(tmp_path: Path, rep: Repertoire,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    """``--repertoire`` wins; else the audit session's file (the replay reads the audit log
    beside its tlog the same way); else None, the default. A session file whose id changed
    since the flight is read all the same, with a warning saying so."""
    import json

    from gcs.cli import _flown_repertoire
    from gcs.commands import AuditLog

    audit = tmp_path / "f.audit.jsonl"
    log = AuditLog(audit)
    log.write_session(rep, PUBLISHED)
    log.close()
    mine = tmp_path / "mine.npz"
    assert _flown_repertoire(mine, audit) == mine
    assert _flown_repertoire(None, audit) == PUBLISHED.resolve()
    assert _flown_repertoire(None, None) is None
    changed = dict(json.loads(audit.read_text()), repertoire_id=1)
    audit.write_text(json.dumps(changed) + "\n")
    assert _flown_repertoire(None, audit) == PUBLISHED.resolve()
    assert "has changed since the flight" in capsys.readouterr().err
    audit.write_text('{"t": 1, "event": "link"}\n')  # an audit log of before the session line
    assert _flown_repertoire(None, audit) is None


def test_the_nodes_own_repertoire_id_names_the_repertoire_flown(tmp_path: Path,
                                                                rep: Repertoire) -> None:
    """A log with the nodes' ``REP_ID`` but no selection (they were started with
    ``--primitive``, or another ground station selected) is still checked against the file
    given."""
    p = tmp_path / "repid.tlog"
    other = (rep.repertoire_id + 1) % (1 << 24)
    w = Writer(p)
    for k in range(20):
        w.put(float(k), 1, 191, M.MAVLink_named_value_int_message(k * 1000, b"REP_ID", other))
        w.put(float(k), 1, 1, M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, ARMED, HOLD, 4, 3))
    w.close()
    f = analyse(read_tlog(p), rep)
    assert any(f"the onboard nodes flew repertoire 0x{other:06x}, not the one given" in x
               for x in f.warnings), f.warnings
