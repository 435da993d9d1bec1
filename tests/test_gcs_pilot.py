"""Ground station pilot tests (``App.run_test``) against a real ``mfswarm sim`` process.

Loopback UDP on free ports, bounded waits. The main flight test also runs the real onboard nodes
(``mfswarm onboard --sim N``); the ack-sweep edge cases (retries, silence, denial, repertoire id
mismatch) use :class:`tests.test_gcs_fakes.FakeOnboard`, which honours the same contract.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from pymavlink import mavutil
from support import PUBLISHED, ROOT, SimProcess, onboard_nodes  # tests/ on sys.path
from test_gcs_fakes import FakeOnboard

from gcs.app import ConfirmScreen, GcsApp, HelpScreen
from gcs.link import parse_url
from gcs.repertoire_view import LabelScreen, QueryScreen, RepertoireView
from gcs.widgets.fleet_table import FleetTable
from gcs.widgets.swarm_map import SwarmMap
from repertoires.repertoire import Repertoire
from sim.flighttest import free_port as free_udp_port

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def rep() -> Repertoire:
    return Repertoire.load(PUBLISHED)


async def wait_for(pilot, cond: Callable[[], bool], timeout: float = 15.0,  # noqa: ANN001
                   what: str = "condition") -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        await pilot.pause(0.1)


def make_app(rep: Repertoire, port: int, base: int, tmp: Path, **kw) -> GcsApp:
    return GcsApp(endpoint=parse_url(f"udpin:127.0.0.1:{port}"),
                  swarm_endpoint=parse_url(f"udpout:127.0.0.1:{base}"), repertoire=rep,
                  tlog_path=tmp / "gcs.tlog", audit_path=tmp / "gcs.audit.jsonl",
                  retry_s=0.3, timeout_s=kw.pop("timeout_s", 4.0), **kw)


def acks_of(app: GcsApp, short: str) -> dict[int, str]:
    return {v.sysid: v.ack.state for v in app.fleet.vehicles.values()
            if v.ack is not None and v.ack.command == short}


async def wait_acked(pilot, app: GcsApp, short: str, n: int, timeout: float,  # noqa: ANN001
                     what: str, state: str = "ok") -> None:
    """Wait until the acknowledgement of sweep ``short`` (TKO, SEL, ENG...) is ``state`` for
    each of vehicles 1..n and for no other."""
    await wait_for(pilot, lambda: acks_of(app, short) == dict.fromkeys(range(1, n + 1), state),
                   timeout, what)


async def test_fly_with_the_real_onboard_nodes(rep: Repertoire, tmp_path: Path) -> None:
    """Take off, query the repertoire, pick the best match, engage: every vehicle acknowledges
    each step and flies OFFBOARD; emergency land needs a confirmation naming the count; the
    tlog reads back with pymavlink and the audit log has every command and ack. The simulator
    and the nodes run in lockstep at up to 4x (the app, in wall time, is not a participant; a
    higher cap lets RTL land the vehicles before a loaded test gets to its emergency land)."""
    n = 4
    port = free_udp_port()
    with (SimProcess("--lockstep", vehicles=n, gcs_port=port, speed=4.0) as sim,
          onboard_nodes(n, sim, "--lockstep")):
        app = make_app(rep, port, sim.base, tmp_path)
        async with app.run_test(size=(120, 32)) as pilot:
            await wait_for(pilot, lambda: len(app.fleet) == n and all(
                v.onboard_last is not None for v in app.fleet.vehicles.values()),
                20, "vehicles and onboard nodes")
            app.refresh_view()
            await pilot.pause()
            table = app.query_one(FleetTable)
            assert table.row_count == n
            await pilot.press("T")
            await wait_acked(pilot, app, "TKO", n, 15, "take-off acks")
            # the take-off is over once the autopilots say "in the air" (EXTENDED_SYS_STATE,
            # the message the nodes judge an engage by): engaging a vehicle still climbing is
            # refused ("not airborne"), so an engage before that could be denied
            in_air = mavutil.mavlink.MAV_LANDED_STATE_IN_AIR
            await wait_for(pilot, lambda: all(v.landed_state == in_air
                                              for v in app.fleet.vehicles.values()),
                           30, "take-off finished")
            # repertoire: query, pick the best match
            await pilot.press("3")
            await pilot.press("slash")
            assert isinstance(app.screen, QueryScreen)
            await pilot.press(*"network >= 0.7, most exploration")
            await pilot.press("enter")
            await pilot.pause(0.2)
            results = app.screen.query_one("#results")
            assert results.option_count > 0 and results.has_focus
            await pilot.press("enter")  # the best match
            assert not isinstance(app.screen, QueryScreen)
            view = app.query_one(RepertoireView)
            cell = view.cursor
            elite = rep.cell(cell)
            assert elite.expected[1] >= 0.7  # the prediction mean where there is one
            await pilot.press("enter")  # fly it
            await wait_acked(pilot, app, "SEL", n, 15, "select acks")
            await wait_for(pilot, lambda: all(v.active_cell == elite.index for v in
                                              app.fleet.vehicles.values()), 10,
                           "onboard heartbeats with the new cell")
            await pilot.press("1", "E")
            await wait_acked(pilot, app, "ENG", n, 15, "engage acks")
            await wait_for(pilot, lambda: all(v.mode == "OFFBRD" for v in
                                              app.fleet.vehicles.values()), 15, "OFFBOARD")
            assert "engage: 4/4 acknowledged" in app.status
            # the table shows the primitive and the ack
            app.refresh_view()
            await pilot.pause()
            row = [str(c) for c in table.get_row("1")]
            assert row[9] == str(elite.index)[:6] and row[10] == "ENG ok"
            # return: the onboard nodes are disengaged first, then RTL is acknowledged
            await pilot.press("R")
            await wait_acked(pilot, app, "RTL", n, 15, "RTL acks")
            await wait_for(pilot, lambda: all(v.mode == "RTL" for v in
                                              app.fleet.vehicles.values()), 10, "RTL mode")
            assert [sw.spec.short for sw in app.dispatcher.history[-2:]] == ["DIS", "RTL"]
            # disarm in the air is refused by the autopilots: shown per vehicle
            await pilot.press("D")
            await wait_acked(pilot, app, "DSRM", n, 15, "disarm denied", state="rejected")
            app.refresh_view()
            await pilot.pause()
            assert str(table.get_row("2")[10]) == "DSRM DENY"
            assert "rejected 1,2,3,4 (DENIED)" in app.status
            # emergency land: a confirmation that names the count; n cancels
            await pilot.press("exclamation_mark")
            assert isinstance(app.screen, ConfirmScreen)
            assert f"LAND ALL {n} VEHICLES" in app.screen.question
            app.refresh_view()  # the model keeps flowing to the widgets under a dialog
            await pilot.press("n")
            assert not isinstance(app.screen, ConfirmScreen)
            await pilot.press("exclamation_mark", "y")
            await wait_for(pilot, lambda: all(v.mode == "LAND" for v in
                                              app.fleet.vehicles.values()), 15, "LAND")
            await wait_for(pilot, lambda: not app.dispatcher.active, 10, "sweeps done")
    m = mavutil.mavlink_connection(str(tmp_path / "gcs.tlog"))
    types: dict[str, int] = {}
    while (x := m.recv_match()) is not None:
        types[x.get_type()] = types.get(x.get_type(), 0) + 1
    assert types.get("GLOBAL_POSITION_INT", 0) > 50 and types.get("COMMAND_LONG", 0) >= 3 * n
    assert types.get("COMMAND_ACK", 0) >= 3 * n
    events = [json.loads(x) for x in (tmp_path / "gcs.audit.jsonl").read_text().splitlines()]
    done = {e["name"]: e for e in events if e["event"] == "done"}
    assert set(done) >= {"arm", "take off", f"select primitive {elite.index}", "engage", "land",
                         "return", "disengage", "disarm"}
    assert done["engage"]["accepted"] == list(range(1, n + 1))
    assert sum(e["event"] == "ack" for e in events) >= 5 * n
    # the post-flight report reads this flight back from the ground station's own records
    from gcs.report import make_report

    page, flight = make_report(tmp_path / "gcs.tlog", tmp_path / "report", repertoire=rep,
                               audit_path=tmp_path / "gcs.audit.jsonl")
    names = [sw.name for sw in flight.sweeps]
    for name in ("ARM", "NAV_TAKEOFF", "SELECT_PRIMITIVE", "ENGAGE", "DISENGAGE",
                 "NAV_RETURN_TO_LAUNCH", "NAV_LAND"):
        assert name in names, names
    for name in ("SELECT_PRIMITIVE", "ENGAGE"):
        sw = next(s for s in flight.sweeps if s.name == name)
        assert sw.counts() == {"ACCEPTED": n}, (name, sw.targets)
    assert sorted(flight.tracks) == list(range(1, n + 1))
    assert [seg.cell for seg in flight.swarm_segments] == [elite.index]
    assert all(v.segments for v in flight.tracks.values())
    assert "select primitive" in page.read_text() and (tmp_path / "report" /
                                                        "trajectories.png").exists()


async def test_ack_sweep_retries_silence_denial_and_selection(rep: Repertoire,
                                                               tmp_path: Path) -> None:
    """Fake onboard nodes drop the first 2 commands (so only retries get through), vehicle 3
    never answers: the table shows who has not acknowledged; a repertoire id mismatch is
    DENIED and named in the UI; a partial selection only addresses the selected vehicles."""
    n = 4
    port = free_udp_port()
    cell = int(rep.elites.index[0])
    with SimProcess(vehicles=n, gcs_port=port, speed=4.0) as sim:
        fake = await FakeOnboard(n, sim.base, rep.repertoire_id, {cell}, drop_first=2,
                                 silent={3}).start()
        app = make_app(rep, port, sim.base, tmp_path, timeout_s=3.0)
        try:
            async with app.run_test(size=(120, 32)) as pilot:
                await wait_for(pilot, lambda: len(app.fleet) == n and all(
                    v.onboard_last is not None for v in app.fleet.vehicles.values()), 15,
                    "vehicles")
                assert app.fly(cell)
                await wait_for(pilot, lambda: not app.dispatcher.active and
                               app.dispatcher.history, 10, "sweep end")
                assert acks_of(app, "SEL") == {1: "ok", 2: "ok", 3: "timeout", 4: "ok"}
                # the first two are dropped, so only a retry (the 3rd send or, on a host slow
                # to deliver that ack within --retry, a later one) can be acknowledged
                assert app.fleet.get(1).ack.attempts >= 3
                assert "NO ACK from 3" in app.status
                table = app.query_one(FleetTable)
                app.refresh_view()
                await pilot.pause()
                assert str(table.get_row("3")[10]) == "SEL no ack"
                assert str(table.get_row("2")[10]) == "SEL ok"
                # selection: only vehicles 2 and 4
                table.focus()
                await pilot.press("u")
                table.move_cursor(row=1)
                await pilot.press("space")
                table.move_cursor(row=3)
                await pilot.press("space")
                assert app.targets() == [2, 4] and "2 (2,4)" in app.selection_text()
                fake.log.clear()
                await pilot.press("X")  # disengage the selection
                await wait_for(pilot, lambda: not app.dispatcher.active and
                               app.dispatcher.history[-1].spec.short == "DIS", 10, "dis")
                assert {s for s, *_ in fake.log} == {2, 4}
                assert all(e[1] == 31011 and e[2] == 0.0 for e in fake.log)
                # repertoire id mismatch: the drones fly another repertoire
                fake.repertoire_id = (rep.repertoire_id + 1) % 2**24
                fake.drop_first = 0
                await pilot.press("a")
                assert app.fly(cell)
                await wait_for(pilot, lambda: not app.dispatcher.active and
                               app.dispatcher.history[-1].spec.short == "SEL", 10, "sel 2")
                assert acks_of(app, "SEL") == {1: "rejected", 2: "rejected", 3: "timeout",
                                               4: "rejected"}
                notes = " ".join(str(n_.message) for n_ in app._notifications)
                assert "DENIED" in notes and f"0x{rep.repertoire_id:06x}" in notes
        finally:
            await fake.stop()


async def test_screens_help_palette_map_labels(rep: Repertoire, tmp_path: Path) -> None:
    """Every screen opens and closes: help lists every key, the palette has the commands, the
    map zooms and pans, labels jump the cursor, an empty cell cannot be flown."""
    n = 3
    port = free_udp_port()
    # vehicle 3 falls silent at 6 s wall: its telemetry link and its swarm radio fail
    with SimProcess("--fault", "24@link:3", "--fault", "24@radio:3", vehicles=n, gcs_port=port,
                    speed=4.0) as sim:
        fake = await FakeOnboard(n, sim.base, rep.repertoire_id, set(), emit=(480.0, 520.0)
                                 ).start()
        # the ground station's clock, frozen by the test once vehicle 3 is silent (below)
        frozen: list[float] = []
        app = make_app(rep, port, sim.base, tmp_path,
                       clock=lambda: frozen[0] if frozen else time.monotonic())
        try:
            async with app.run_test(size=(80, 24)) as pilot:
                await wait_for(pilot, lambda: len(app.fleet) == n, 15, "vehicles")
                await pilot.press("question_mark")
                assert isinstance(app.screen, HelpScreen)
                text = " ".join(f"{k} {d}" for _t, rows in app.screen.sections for k, d in rows)
                for key in ("T", "L", "R", "E", "X", "A", "D", "P", "!", "space", "/", "g",
                            "+", "-", "0", "ctrl+p", "1", "2", "3", "a", "u", "q"):
                    assert f"{key} " in text, key
                await pilot.press("escape")
                assert not isinstance(app.screen, HelpScreen)
                titles = [c.title for c in app.get_system_commands(app.screen)]
                assert {"Take off", "Engage", "EMERGENCY LAND ALL", "Query the repertoire"} <= \
                    set(titles)
                await pilot.press("ctrl+p")
                await pilot.pause(0.2)
                assert app.screen.__class__.__name__ == "CommandPalette"
                await pilot.press("escape")
                # map
                await pilot.press("2")
                m = app.query_one("#map", SwarmMap)
                await wait_for(pilot, lambda: any(v.emit_xy for v in app.fleet.vehicles.values()),
                               10, "emitter predictions")
                await pilot.pause(0.4)
                lines = [m.render_line(y).text for y in range(m.size.height)]
                assert any("x" in line for line in lines)  # the prediction
                assert sum(ch in "123" for line in lines for ch in line) >= 1
                s0 = m._scale()
                await pilot.press("plus", "plus", "left", "up")
                assert m._scale() < s0 and m.center != (500.0, 500.0)
                await pilot.press("0")
                assert m._scale() == s0
                # labels
                await pilot.press("3", "g")
                assert isinstance(app.screen, LabelScreen)
                await pilot.press("enter")
                view = app.query_one(RepertoireView)
                first = next(iter(rep.labels.values()))
                assert view.cursor == first
                # an empty cell cannot be flown
                view.cursor = (10, 0, 10)
                await pilot.press("enter")
                await pilot.pause(0.1)
                assert not app.dispatcher.history and not app.dispatcher.active
                assert any("empty" in str(n_.message) for n_ in app._notifications)
                # a vehicle that falls silent is dimmed, then counted stale in the summary
                await pilot.press("1")
                v = {s: app.fleet.get(s) for s in (1, 2, 3)}
                # silent: 1 and 2 heard 2.5 s after 3's last message (received in order, so a
                # late reader does not make 3 look silent); then judge 5 s after its last one,
                # stale (3 s) but not lost (10 s) however long the steps above took
                await wait_for(pilot, lambda: min(v[1].last_heard, v[2].last_heard)
                               - v[3].last_heard > 2.5, 60, "vehicle 3 silent, 1 and 2 not")
                frozen.append(v[3].last_heard + 5.0)
                assert v[3].health_reason(app.clock())[1].startswith("stale")
                app.refresh_view()
                await pilot.pause()
                table = app.query_one(FleetTable)
                assert "dim" in str(table.get_row("3")[0].style)
                assert "dim" not in str(table.get_row("1")[0].style)
                # (1 and 2 may show a few % link loss when this machine is starved of CPU: the
                # kernel drops datagrams the GCS reads late; they must not be stale)
                reasons = {v.sysid: v.health_reason(app.clock()) for v in
                           app.fleet.vehicles.values()}
                assert 3 in app.fleet.buckets()["WARN"], reasons
                assert not any(reasons[s][1].startswith("stale") for s in (1, 2)), reasons
        finally:
            await fake.stop()


async def test_busy_port_is_a_clear_error_not_a_traceback(rep: Repertoire,
                                                          tmp_path: Path) -> None:
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    try:
        app = GcsApp(endpoint=parse_url(f"udpin:127.0.0.1:{port}"), repertoire=rep)
        async with app.run_test() as pilot:
            await pilot.pause(0.1)
        assert app.return_code == 2 and "cannot listen" in app.fatal
    finally:
        s.close()


def _cli(*args: str, timeout: float = 30) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mfswarm_cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout)


def test_cli_bad_input_one_line_exit_2(tmp_path: Path) -> None:
    import socket

    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    busy_port = busy.getsockname()[1]
    corrupt = tmp_path / "bad.npz"
    corrupt.write_bytes(PUBLISHED.read_bytes()[:5000])
    cases = [
        (["gcs", "--repertoire", str(tmp_path / "missing.npz")], "no such file"),
        (["gcs", "--repertoire", str(corrupt)], "corrupt"),
        (["gcs", "--connect", "udpin:localhost"], "HOST:PORT"),
        (["gcs", "--connect", "tcp:1.2.3.4:5"], "unknown scheme"),
        (["demo", "--vehicles", "0"], "--vehicles"),
        (["demo", "--gcs", "udpout:1.2.3.4:5"], "--gcs"),
        (["demo", "--gcs", f"udp:127.0.0.1:{busy_port}"], "cannot listen"),
        (["gcs", "--ack-timeout", "0"], "--ack-timeout"),
    ]
    try:
        for args, needle in cases:
            r = _cli(*args)
            assert r.returncode == 2, (args, r.stderr)
            lines = r.stderr.strip().splitlines()
            assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, \
                r.stderr
    finally:
        busy.close()
