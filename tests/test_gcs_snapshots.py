"""Snapshot tests (pytest-textual-snapshot) of the ground station's main screens at 80 x 24.

Deterministic: no link, a fixed clock, a fixed fleet fed as MAVLink messages, the published
repertoire. Update with ``pytest tests/test_gcs_snapshots.py --snapshot-update`` after checking
the new SVGs by eye.
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as M
from support import PUBLISHED  # tests/ on sys.path

from gcs.app import GcsApp
from gcs.fleet import AckState
from mfbase.geo import area_to_latlon
from repertoires.repertoire import Repertoire

NOW = 1000.0


def _decode(msg: M.MAVLink_message, sysid: int, compid: int) -> M.MAVLink_message:
    return M.MAVLink(None, 0, 0).decode(bytearray(msg.pack(M.MAVLink(None, sysid, compid))))


def fixed_app(predictions: bool = True) -> GcsApp:
    """A GcsApp with 10 vehicles in fixed states (no link, frozen clock); ``predictions=False``
    strips the published file's single-flight predictions (a file without them)."""
    rep = Repertoire.load(PUBLISHED)
    if not predictions:
        rep = rep.with_predictions(None)
    app = GcsApp(repertoire=rep, clock=lambda: NOW, wallclock=lambda: 1.7e9, live_timers=False)
    cell = rep.labels["HMH"]
    flat = int(rep.cell(cell).index)

    async def feed() -> None:
        for s in range(1, 11):
            x, y = 80.0 * s, 1000.0 - 90.0 * s
            mode = (6 << 16) if s <= 7 else ((4 << 16) | (3 << 24))
            base = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            msgs = [
                (M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                             mode, M.MAV_STATE_ACTIVE, 3), 1),
                (M.MAVLink_sys_status_message(0xFFFF, 0xFFFF, 0xFFFF, 0, 15800, 1800,
                                              95 - 9 * s, 0, 0, 0, 0, 0, 0), 1),
                (M.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 70, 100, 500, 0, 16), 1),
                (M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER,
                                             M.MAV_AUTOPILOT_INVALID, 0,
                                             flat if s <= 7 else 0xFFFFFFFF, 4, 3), 191),
                (M.MAVLink_debug_vect_message(b"EMIT", 0, 480.0 + 5 * s, 520.0 - 4 * s, 0.0),
                 191),
            ]
            for k in range(5):
                lat, lon = area_to_latlon(x - 8.0 * (5 - k), y, 59.89, 10.62)
                msgs.append((M.MAVLink_global_position_int_message(
                    100000 + 1000 * k, int(lat * 1e7), int(lon * 1e7), 20000, 20000, 800, 0, 0,
                    0), 1))
            for msg, compid in msgs:
                app.ingest(_decode(msg, s, compid), NOW - (6.0 if s == 10 else 0.5))
            v = app.fleet.get(s)
            v.ack = AckState("ENG", "ok", 1, "ACCEPTED") if s <= 6 else (
                AckState("ENG", "timeout", 10) if s == 7 else None)
        for k in range(12):
            app.live.exploration.append(0.05 * k)
            app.live.network.append(0.6 + 0.01 * k)
            app.live.localization.append(0.3)
        app.live.counts[:5, :5] = 3
        select_and_redraw(app)

    app._feed = feed  # type: ignore[attr-defined]
    return app


def select_and_redraw(app: GcsApp) -> None:
    """Vehicles 2 and 3 selected (not the whole fleet), every vehicle's row and marker redrawn:
    the end of a fixed app's feed."""
    app.selected = {2, 3}
    app.select_all = False
    app.fleet.dirty.update(app.fleet.vehicles)
    app.refresh_view()


async def _prepare(pilot) -> None:  # noqa: ANN001
    await pilot.app._feed()
    await pilot.pause()


@pytest.mark.parametrize("keys,name", [((), "fleet"), (("2",), "map"), (("3",), "repertoire"),
                                       (("question_mark",), "help"),
                                       (("3", "slash", *"network >= 0.7, most exploration",
                                         "enter"), "query"),
                                       ((), "fleet-no-predictions"),
                                       (("3",), "repertoire-no-predictions"),
                                       (("3", "slash", *"network >= 0.7, most exploration",
                                         "enter"), "query-no-predictions"),
                                       (("3", "b"), "repertoire-bands")])
def test_snapshot(snap_compare, keys: tuple[str, ...], name: str) -> None:  # noqa: ANN001
    app = fixed_app(predictions="no-predictions" not in name)

    async def run_before(pilot) -> None:  # noqa: ANN001
        await _prepare(pilot)
        for k in keys:
            await pilot.press(k)
        steady_cursors(app)
        app.refresh_view()
        await pilot.pause()

    assert snap_compare(app, terminal_size=(80, 24), run_before=run_before)


def steady_cursors(app: GcsApp) -> None:
    """Stop the text cursors blinking (a blinking cursor makes a snapshot depend on timing)."""
    from textual.widgets import Input

    for inp in app.screen.query(Input):
        inp.cursor_blink = False
