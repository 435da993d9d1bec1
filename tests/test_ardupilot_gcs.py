"""Issue 15 point 1, the ground station: one fleet of PX4 and ArduPilot vehicles, commanded by the
same keys (take off, fly a primitive, engage, return), each vehicle in its own autopilot's modes,
and a snapshot of the fleet view with ArduPilot's mode names (pymavlink's)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M
from support import PUBLISHED, SimProcess, onboard_nodes  # tests/ on sys.path
from test_gcs_pilot import make_app, wait_acked, wait_for
from test_gcs_snapshots import NOW, _decode, _prepare, fixed_app, steady_cursors

from gcs import commands as cmd
from gcs.fleet import Fleet, mode_label
from mfbase.autopilots import ARDUPILOT, PX4
from repertoires.repertoire import Repertoire
from sim.flighttest import free_port as free_udp_port

pytestmark = pytest.mark.timeout(150)


def test_mode_labels_of_both_autopilots() -> None:
    """pymavlink's names, shortened only where the table's 7 columns need it; a HEARTBEAT's
    autopilot field picks the table."""
    assert mode_label(ARDUPILOT, 4) == "GUIDED" and mode_label(ARDUPILOT, 5) == "LOITER"
    assert mode_label(ARDUPILOT, 0) == "STABLZ" and mode_label(ARDUPILOT, 2) == "ALTHOLD"
    assert mode_label(ARDUPILOT, 12) == "mode12"
    assert mode_label(PX4, 6 << 16) == "OFFBRD" and mode_label(PX4, (4 << 16) | (3 << 24)) == \
        "HOLD"
    fleet = Fleet(clock=lambda: NOW)
    for sysid, ap, cm in ((1, M.MAV_AUTOPILOT_PX4, 6 << 16), (2, M.MAV_AUTOPILOT_ARDUPILOTMEGA, 4)):
        fleet.handle(_decode(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, ap, 1, cm, 4, 3),
                             sysid, 1), NOW)
    assert [(v.mode, v.autopilot) for v in fleet.vehicles.values()] == [("OFFBRD", PX4),
                                                                         ("GUIDED", ARDUPILOT)]


def mixed_app() -> object:
    """The snapshot fleet of tests/test_gcs_snapshots.py with the even sysids ArduPilot
    vehicles: GUIDED (engaged), LOITER, STABILIZE, RTL, LAND."""
    app = fixed_app()
    feed = app._feed

    async def mixed() -> None:
        await feed()
        modes = {2: 4, 4: 4, 6: 4, 8: 5, 10: 0}
        for s, cm in modes.items():
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED | (
                M.MAV_MODE_FLAG_SAFETY_ARMED if cm else 0)
            app.ingest(_decode(M.MAVLink_heartbeat_message(
                M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, base, cm,
                M.MAV_STATE_ACTIVE, 3), s, 1), NOW - (6.0 if s == 10 else 0.5))
        app.fleet.dirty.update(app.fleet.vehicles)
        app.refresh_view()

    app._feed = mixed
    return app


def test_snapshot_mixed_fleet(snap_compare) -> None:  # noqa: ANN001
    app = mixed_app()

    async def run_before(pilot) -> None:  # noqa: ANN001
        await _prepare(pilot)
        steady_cursors(app)
        app.refresh_view()
        await pilot.pause()

    assert snap_compare(app, terminal_size=(80, 24), run_before=run_before)


async def test_mixed_fleet_takes_off_flies_and_returns(tmp_path: Path) -> None:
    """``mfswarm sim --autopilot px4,ardupilot`` with real onboard nodes: T puts the ArduPilot
    vehicles (2, 4) in GUIDED first, arms all four and takes them off (ArduPilot with param7
    above home); the primitive and the engagement are acknowledged 4/4; PX4 flies OFFBOARD and
    ArduPilot GUIDED; R disengages and returns all four (RTL on both)."""
    rep = Repertoire.load(PUBLISHED)
    n = 4
    port = free_udp_port()
    with SimProcess("--autopilot", "px4,ardupilot", vehicles=n, gcs_port=port,
                    speed=4.0) as sim, onboard_nodes(n, sim, "--speed", "4"):
        app = make_app(rep, port, sim.base, tmp_path)
        async with app.run_test(size=(120, 32)) as pilot:
            await wait_for(pilot, lambda: len(app.fleet) == n and all(
                v.onboard_last is not None and v.autopilot is not None
                for v in app.fleet.vehicles.values()), 40, "vehicles and onboard nodes")
            assert [app.fleet.get(s).autopilot for s in range(1, n + 1)] == [PX4, ARDUPILOT] * 2
            assert [app.fleet.get(s).mode for s in range(1, n + 1)] == ["HOLD", "STABLZ"] * 2
            await pilot.press("T")
            await wait_acked(pilot, app, "TKO", n, 20, "take-off acks")
            # at the take-off altitude: in the air, not taking off (the nodes engage only then)
            await wait_for(pilot, lambda: all((v.alt_m or 0) > 9.9
                                              and v.landed_state == M.MAV_LANDED_STATE_IN_AIR
                                              for v in app.fleet.vehicles.values()), 30, "climb")
            assert [sw.spec.short for sw in app.dispatcher.history[-3:]] == ["MODE", "ARM", "TKO"]
            assert app.dispatcher.history[-3].targets == [2, 4]  # GUIDED: ArduPilot only
            assert [app.fleet.get(s).mode for s in (2, 4)] == ["GUIDED"] * 2
            elite = rep.cell(rep.labels["HHH"])
            app._start([cmd.select_primitive(int(elite.index), rep.repertoire_id, True)])
            await wait_acked(pilot, app, "SEL", n, 20, "select acks")
            await pilot.press("1", "E")
            await wait_acked(pilot, app, "ENG", n, 20, "engage acks")
            await wait_for(pilot, lambda: [app.fleet.get(s).mode for s in range(1, n + 1)]
                           == ["OFFBRD", "GUIDED"] * 2, 20, "OFFBOARD and GUIDED")
            await pilot.press("R")
            await wait_acked(pilot, app, "RTL", n, 20, "RTL acks")
            await wait_for(pilot, lambda: all(v.mode == "RTL" for v in
                                              app.fleet.vehicles.values()), 15, "RTL mode")
            await wait_for(pilot, lambda: not app.dispatcher.active, 10, "sweeps done")
    events = [json.loads(x) for x in (tmp_path / "gcs.audit.jsonl").read_text().splitlines()]
    takeoff = [e for e in events if e["event"] == "send" and e["name"] == "take off"]
    param7 = {e["target_system"]: e["params"][6] for e in takeoff}
    assert param7[2] == param7[4] == 10.0  # ArduPilot: above home (--takeoff-alt 10)
    assert param7[1] == param7[3] == 10.0  # PX4: AMSL, the scenario's home is at 0 m
