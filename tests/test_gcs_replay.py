"""``mfswarm gcs --replay``: the ground station on a recorded flight, driven by a Textual pilot
with an injected wall clock: play, pause, speed, seek back and forth, jump; the table shows the
recorded modes, primitives and acknowledgements; command keys are disabled.

The flight is tests/test_report.py's hand-built one (known answers): 3 vehicles, their nodes
select a cell at 8 s and fly it 10-70 s, vehicle 3 silent 40-52 s, SELECT answered by 1 and 2
only, ENGAGE DENIED by 2.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from test_report import ROOT, synthetic_flight  # tests/ on sys.path

from gcs.app import GcsApp
from gcs.replay import RATES, Replay, ReplayBar, fmt_time, parse_time
from gcs.widgets.fleet_table import FleetTable
from mfbase.mavlink import read_tlog
from repertoires.repertoire import Repertoire


class Wall:
    """A wall clock the test moves."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture(scope="module")
def rep(published: Repertoire) -> Repertoire:
    return published


@pytest.fixture(scope="module")
def flight(tmp_path_factory, rep: Repertoire) -> Path:  # noqa: ANN001
    p = tmp_path_factory.mktemp("replay") / "flight.tlog"
    synthetic_flight(p, int(rep.elites.index[0]), rep.repertoire_id)
    return p


def test_parse_time_and_format() -> None:
    assert parse_time("75", 10, 100) == 75 and parse_time("1:15", 10, 100) == 75
    assert parse_time("+30", 10, 100) == 40 and parse_time("-5", 10, 100) == 5
    assert parse_time("50%", 10, 100) == 50 and parse_time("end", 10, 100) == 100
    with pytest.raises(ValueError, match="m:ss"):
        parse_time("soon", 10, 100)
    assert fmt_time(75.25) == "1:15.2" and fmt_time(3725) == "1:02:05"


def test_replay_clock_pause_speed_seek(flight: Path) -> None:
    wall = Wall()
    rp = Replay(read_tlog(flight), 2.0, wallclock=wall)
    assert rp.advance() and rp.position == 0.0
    wall.t = 5.0
    got = rp.advance()
    assert rp.position == 10.0 and all(t <= 10.0 for t, _ in got)
    rp.toggle()
    wall.t = 9.0
    assert rp.advance() == [] and rp.position == 10.0
    rp.toggle()
    rp.faster(True)
    assert rp.rate == 4.0
    rp.faster(False)
    rp.faster(False)
    assert rp.rate == 1.0
    assert rp.seek(3.0) is True and rp.next == 0  # back: rebuild
    assert rp.seek(50.0) is False
    wall.t = 1000.0
    rp.advance()
    assert rp.position == rp.duration and rp.paused
    rp.toggle()  # play again at the end: from the start
    assert rp.position == 0.0 and not rp.paused
    assert RATES[0] < 1 < RATES[-1]


async def test_replay_in_the_ground_station(flight: Path, rep: Repertoire) -> None:
    wall = Wall()
    rp = Replay(read_tlog(flight), 1.0, wallclock=wall)
    app = GcsApp(repertoire=rep, clock=rp.clock, replay=rp, live_timers=False)
    cell = int(rep.elites.index[0])

    async def at(t: float) -> None:
        wall.t += t - rp.position
        app.replay_tick()
        app.refresh_view()
        await pilot.pause()

    async with app.run_test(size=(120, 32)) as pilot:
        bar = app.query_one(ReplayBar)
        assert "REPLAY" in str(bar.render()) and "commands disabled" in str(bar.render())
        await at(20.0)
        table = app.query_one(FleetTable)
        assert table.row_count == 3
        assert {v.mode for v in app.fleet.vehicles.values()} == {"OFFBRD"}
        assert all(v.active_cell == cell for v in app.fleet.vehicles.values())
        acks = {s: (v.ack.command, v.ack.state) for s, v in app.fleet.vehicles.items()}
        assert acks == {1: ("ENG", "ok"), 2: ("ENG", "rejected"), 3: ("ENG", "ok")}
        assert str(table.get_row("2")[10]) == "ENG DENY"
        # the command keys are disabled: nothing is sent
        await pilot.press("T", "E", "L", "exclamation_mark")
        assert not app.dispatcher.history and not app.dispatcher.active
        # pause: the wall clock runs, the flight does not
        await pilot.press("p")
        assert rp.paused
        wall.t += 30.0
        app.replay_tick()
        assert rp.position == pytest.approx(20.0)
        await pilot.press("p")
        # speed
        await pilot.press("greater_than_sign", "greater_than_sign")
        assert rp.rate == 4.0
        await pilot.press("less_than_sign")
        assert rp.rate == 2.0
        # vehicle 3 was silent from 40 to 52 s: at 47 s it is stale, and back at 55 s
        await pilot.press("J", *"47", "enter")
        await pilot.pause()
        assert rp.position == pytest.approx(47.0)
        assert app.fleet.get(3).health(app.clock()) == "WARN"
        assert app.fleet.get(1).health(app.clock()) == "OK"
        await pilot.press("f")  # +10 s
        assert rp.position == pytest.approx(57.0)
        assert app.fleet.get(3).health(app.clock()) == "OK"
        # back before the selection: the model is rebuilt from the start
        await pilot.press("J", *"0:05", "enter")
        await pilot.pause()
        assert rp.position == pytest.approx(5.0)
        assert all(v.active_cell is None and v.ack is None for v in app.fleet.vehicles.values())
        await pilot.press("B")  # back 60 s: clamps at the start
        assert rp.position == 0.0
        # SELECT: 3 never answered; past the ack timeout the table says so
        await pilot.press("J", *"9.5", "enter")
        await pilot.pause()
        assert app.fleet.get(3).ack.state == "pending"
        await pilot.press("J", *"9.9", "enter")
        await pilot.press("J", *"16", "enter")
        await pilot.pause()
        # ENG replaced SEL for everyone at 10 s; 3's ENG was answered
        assert app.fleet.get(3).ack.command == "ENG"
        # a bad jump keeps the dialog open and says what is accepted
        await pilot.press("J", *"soon", "enter")
        assert "m:ss" in str(app.screen.query_one("#jump-status").render())
        await pilot.press("escape")
        await pilot.press("J", *"end", "enter")
        await pilot.pause()
        assert rp.paused and rp.position == rp.duration
        # the footer offers the replay keys
        assert app.check_action("replay_pause", ()) is True
        assert app.check_action("takeoff", ()) is None


async def test_replay_keys_do_not_exist_live(rep: Repertoire) -> None:
    app = GcsApp(repertoire=rep, live_timers=False)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("p", "J")
        assert app.check_action("replay_jump", ()) is False
        assert app.check_action("takeoff", ()) is True
        assert not app.query(ReplayBar)


def test_replay_cli_bad_input(tmp_path: Path, flight: Path) -> None:
    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "mfswarm_cli", "gcs", *args], cwd=ROOT,
                              capture_output=True, text=True, timeout=60)

    junk = tmp_path / "junk.tlog"
    junk.write_bytes(b"\x00" * 5000)
    for args, needle in ((["--replay", str(tmp_path / "none.tlog")], "no such file"),
                         (["--replay", str(junk)], "no MAVLink packet"),
                         (["--replay", str(flight), "--rate", "0"], "--rate")):
        r = cli(*args)
        assert r.returncode == 2, (args, r.stderr)
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, r.stderr


@pytest.mark.parametrize("size", [(80, 24), (120, 32)])
def test_replay_snapshot(snap_compare, flight: Path, rep: Repertoire,  # noqa: ANN001
                         size: tuple[int, int]) -> None:
    """The replay bar (position, speed, 'commands disabled') under the fleet view, at 20 s."""
    wall = Wall()
    rp = Replay(read_tlog(flight), 1.0, wallclock=wall)
    app = GcsApp(repertoire=rep, clock=rp.clock, replay=rp, live_timers=False)

    async def run_before(pilot) -> None:  # noqa: ANN001
        wall.t = 20.0
        app.replay_tick()
        app.refresh_view()
        await pilot.pause()
        app.refresh_view()
        await pilot.pause()

    assert snap_compare(app, terminal_size=size, run_before=run_before)
