"""The ground station's layouts and long lists: the fleet view at 10 and 250 vehicles on an
80 x 24 and a wide terminal (snapshots), the fleet board, type-to-filter in the label jump, the
fleet table and the help screen, and the quit confirmation.

Deterministic: no link, a frozen clock, fleets fed as MAVLink messages. Update the snapshots with
``pytest tests/test_gcs_layout.py --snapshot-update`` after checking the new SVGs by eye.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as M
from test_gcs_snapshots import (  # tests/ on sys.path
    NOW,
    PUBLISHED,
    _decode,
    fixed_app,
    select_and_redraw,
    steady_cursors,
)

from gcs.app import ConfirmScreen, FleetLayout, GcsApp, HelpScreen, fleet_layout
from gcs.repertoire_view import LabelScreen, RepertoireView
from gcs.widgets.fleet_board import FleetBoard, board_sysid_at, per_row, render_board
from gcs.widgets.fleet_table import (
    COLUMNS,
    COMPACT_KEYS,
    FleetFilter,
    FleetTable,
    parse_filter,
    row_matches,
)
from gcs.widgets.picker import PickItem, rank
from gcs.widgets.swarm_map import SwarmMap
from mfbase.geo import area_to_latlon
from repertoires.repertoire import Repertoire

ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def big_app(n: int) -> GcsApp:
    """``n`` vehicles on rings around the centre: every 97th on 5 % battery (CRIT), every 41st
    on 20 % (WARN), every 83rd silent for 12 s (LOST), every 50th disarmed; 2, 3 selected."""
    rep = Repertoire.load(PUBLISHED)
    app = GcsApp(repertoire=rep, clock=lambda: NOW, wallclock=lambda: 1.7e9, live_timers=False)

    async def feed() -> None:
        for s in range(1, n + 1):
            a = 2 * math.pi * s / n
            r = 400.0 * (0.5 + 0.25 * (s % 3))
            x, y = 500 + r * math.cos(a), 500 + r * math.sin(a)
            bat = 5 if s % 97 == 0 else (20 if s % 41 == 0 else 80)
            base = ARMED if s % 50 else M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            lat, lon = area_to_latlon(x, y, 59.89, 10.62)
            for msg in (
                M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                            6 << 16, M.MAV_STATE_ACTIVE, 3),
                M.MAVLink_sys_status_message(0xFFFF, 0xFFFF, 0xFFFF, 0, 15800, 1800, bat, 0, 0,
                                             0, 0, 0, 0),
                M.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 70, 100, 500, 0, 16),
                M.MAVLink_global_position_int_message(100000, int(lat * 1e7), int(lon * 1e7),
                                                      20000, 20000, 800, 0, 0, 0)):
                app.ingest(_decode(msg, s, 1), NOW - (12.0 if s % 83 == 0 else 0.5))
        select_and_redraw(app)

    app._feed = feed  # type: ignore[attr-defined]
    return app


async def _ready(app: GcsApp, pilot) -> None:  # noqa: ANN001
    await app._feed()
    await pilot.pause()
    app.refresh_view()
    await pilot.pause()


# ---------------------------------------------------------------------------------- layout

@pytest.mark.parametrize("w,h,n,mode,want", [
    (80, 24, 10, "auto", FleetLayout(map=True, compact=True, board=False)),
    (80, 24, 250, "auto", FleetLayout(map=False, compact=False, board=True)),
    (160, 40, 10, "auto", FleetLayout(map=True, compact=False, board=False)),
    (160, 40, 250, "auto", FleetLayout(map=True, compact=False, board=True)),
    (80, 24, 10, "table", FleetLayout(map=False, compact=False, board=False)),
    (80, 24, 250, "map", FleetLayout(map=True, compact=True, board=True)),
    (70, 24, 10, "auto", FleetLayout(map=False, compact=False, board=False)),
    (80, 24, 15, "auto", FleetLayout(map=True, compact=True, board=False)),
    (80, 24, 16, "auto", FleetLayout(map=False, compact=False, board=True)),
])
def test_fleet_layout_rules(w: int, h: int, n: int, mode: str, want: FleetLayout) -> None:
    """The map beside the table whenever it fits; the compact table only to make room for the
    map; the board exactly when the table cannot give every vehicle a row (80 x 24: 15 rows)."""
    assert fleet_layout(w, h, n, mode) == want


def test_compact_table_keeps_what_the_map_does_not_show() -> None:
    keys = {k for k, _h, _w in COLUMNS}
    assert set(COMPACT_KEYS) <= keys
    assert {"id", "mode", "arm", "bat", "prim", "ack", "health"} <= set(COMPACT_KEYS)


@given(st.integers(1, 250), st.integers(16, 200))
def test_board_click_positions_match_what_is_drawn(n: int, width: int) -> None:
    """Every vehicle's character on the rendered board maps back to it (board_sysid_at), and
    row labels, gaps and the legend map to nothing."""
    cells = [(s, "OK", True, False) for s in range(1, n + 1)]
    lines = render_board(cells, width).plain.splitlines()
    k = per_row(width)
    assert len(lines) == -(-n // k) + 1
    found = {}
    for y, line in enumerate(lines):
        for x, ch in enumerate(line):
            s = board_sysid_at(cells, width, x, y)
            if y < len(lines) - 1 and ch == "o" and x >= 5:
                assert s is not None, (x, y, line)
                found[s] = (x, y)
            else:
                assert s is None, (x, y, line)
    assert sorted(found) == list(range(1, n + 1))


@pytest.mark.parametrize("w,h,n,board,map_", [(80, 24, 10, False, True),
                                              (80, 24, 250, True, False),
                                              (160, 48, 250, True, True)])
async def test_fleet_view_uses_the_screen(w: int, h: int, n: int, board: bool,
                                          map_: bool) -> None:
    """The widgets follow the layout: the board shows every vehicle, the table leaves no row
    empty while vehicles are hidden, the map is there when it fits."""
    app = big_app(n)
    async with app.run_test(size=(w, h)) as pilot:
        await _ready(app, pilot)
        assert app.query_one(FleetBoard).display is board
        assert app.query_one("#minimap", SwarmMap).display is map_
        table = app.query_one(FleetTable)
        assert table.row_count == n
        if board:
            lines = app.query_one(FleetBoard).render().plain.splitlines()
            assert sum(ch in "o.wC-" for line in lines[:-1] for ch in line[5:]) == n
        # the table fills its height: no empty screen lines below the rows
        assert table.size.height >= min(n + 1, 8)
        assert table.compact is (map_ and w < 120)


async def test_layout_key_cycles_and_board_click_moves_the_cursor() -> None:
    app = big_app(250)
    async with app.run_test(size=(80, 24)) as pilot:
        await _ready(app, pilot)
        await pilot.press("v")  # table
        assert app.layout_mode == "table" and not app.layout.map
        await pilot.press("v")  # map: forced beside the compact table
        app.refresh_view()
        await pilot.pause()
        assert app.layout.map and app.layout.compact and app.layout.board
        await pilot.press("v")
        app.refresh_view()
        await pilot.pause()
        assert app.layout_mode == "auto" and not app.layout.map
        board = app.query_one(FleetBoard)
        k = per_row(board.size.width)
        # click vehicle 97 (row 1, position 36: after 3 gaps)
        j = 97 - 1 - k
        await pilot.click(FleetBoard, offset=(5 + j + j // 10, 1))
        await pilot.pause()
        table = app.query_one(FleetTable)
        assert table.sysid_at_cursor() == 97


# ---------------------------------------------------------------------------------- filters

def test_rank_exact_then_prefix_then_substring() -> None:
    items = [PickItem(i, k, f"{k} row") for i, k in enumerate(["LLL", "xHHH", "HHHa", "HHH",
                                                                  "HLH"])]
    assert [i.key for i in rank(items, "hhh")] == ["HHH", "HHHa", "xHHH"]
    assert [i.key for i in rank(items, "")] == ["LLL", "xHHH", "HHHa", "HHH", "HLH"]
    assert rank(items, "zzz") == []
    assert [i.key for i in rank(items, "row")] == ["LLL", "xHHH", "HHHa", "HHH", "HLH"]


@pytest.mark.parametrize("start_view", ["1", "3"])
async def test_label_jump_filters_as_you_type(start_view: str) -> None:
    """The README's tour: ``g``, type HHH, Enter jumps to HHH (not the first row), from the
    fleet view too; lower case works; nothing matching keeps the dialog open; Esc cancels."""
    app = fixed_app()
    rep = app.repertoire
    async with app.run_test(size=(80, 24)) as pilot:
        await _ready(app, pilot)
        await pilot.press(start_view, "g")
        assert isinstance(app.screen, LabelScreen)
        assert next(iter(rep.labels)) != "HHH"  # the first row is another label
        await pilot.press(*"HHH", "enter")
        assert not isinstance(app.screen, LabelScreen)
        view = app.query_one(RepertoireView)
        assert view.cursor == rep.labels["HHH"]
        assert app.query_one("ContentSwitcher").current == "repertoire"
        await pilot.press("g", *"lhl", "enter")
        assert view.cursor == rep.labels["LHL"]
        await pilot.press("g", *"ZZ", "enter")
        assert isinstance(app.screen, LabelScreen)
        assert "nothing matches" in str(app.screen.query_one("#filter-status").render())
        await pilot.press("escape")
        assert not isinstance(app.screen, LabelScreen) and view.cursor == rep.labels["LHL"]
        # up/down move the highlight while typing: H then down picks the second H* label
        await pilot.press("g", "H", "down", "enter")
        second = [k for k in rep.labels if k.lower().startswith("h")][1]
        assert view.cursor == rep.labels[second]


def test_fleet_filter_terms() -> None:
    assert parse_filter("17, 10-20 crit") == [(17, 17), (10, 20), "crit"]
    vals = (" 17", "OFFBRD", "ARM", "80%", "3D16", "1,2", "8.0", "20.0", "0%/0.5s", "HHH",
            "SEL no ack", "CRIT")
    assert row_matches(17, vals, parse_filter("crit"))
    assert row_matches(17, vals, parse_filter("10-20 no ack"))
    assert row_matches(17, vals, parse_filter("hhh offbrd"))
    assert not row_matches(17, vals, parse_filter("18"))
    assert not row_matches(17, vals, parse_filter("warn"))
    assert not row_matches(17, vals, parse_filter("1-9 crit"))


async def test_fleet_filter_narrows_the_table_and_esc_restores_it() -> None:
    app = big_app(250)
    async with app.run_test(size=(80, 24)) as pilot:
        await _ready(app, pilot)
        table = app.query_one(FleetTable)
        table.focus()
        await pilot.press("slash", *"crit")
        await pilot.pause()
        app.refresh_view()
        await pilot.pause()
        shown = sorted(int(str(table.get_row_at(i)[0])[1:]) for i in range(table.row_count))
        assert shown == [97, 194]
        assert "filter 'crit': 2/250 shown" in str(app.query_one("#health").render())
        await pilot.press("enter")  # keep the filter, back to the table
        assert table.has_focus and app.query_one(FleetFilter).display
        await pilot.press("slash", "backspace", "backspace", "backspace", "backspace",
                          *"90-100")
        await pilot.pause()
        assert table.row_count == 11
        await pilot.press("escape")
        await pilot.pause()
        app.refresh_view()
        await pilot.pause()
        assert table.row_count == 250 and not app.query_one(FleetFilter).display
        assert table.has_focus


async def test_help_filters_as_you_type() -> None:
    app = fixed_app()
    async with app.run_test(size=(80, 24)) as pilot:
        await _ready(app, pilot)
        await pilot.press("question_mark", *"land")
        assert isinstance(app.screen, HelpScreen)
        text = str(app.screen.query_one("#help-text").render())
        assert "land the selection" in text and "EMERGENCY: land every vehicle" in text
        assert "take off" not in text and "jump to a labelled primitive" not in text
        await pilot.press(*"zzz")
        assert "no key matches 'landzzz'" in str(app.screen.query_one("#help-text").render())
        await pilot.press("escape")
        assert not isinstance(app.screen, HelpScreen)


async def test_quit_asks_while_vehicles_are_armed() -> None:
    app = fixed_app()  # 10 armed vehicles
    async with app.run_test(size=(80, 24)) as pilot:
        await _ready(app, pilot)
        await pilot.press("q")
        assert isinstance(app.screen, ConfirmScreen) and "10 vehicle(s) ARMED" in \
            app.screen.question
        await pilot.press("n")
        assert not isinstance(app.screen, ConfirmScreen) and app.is_running
        await pilot.press("ctrl+q", "y")
        await pilot.pause()
    assert not app.is_running


async def test_quit_without_armed_vehicles_is_immediate() -> None:
    app = GcsApp(repertoire=Repertoire.load(PUBLISHED), clock=lambda: NOW, live_timers=False)
    async with app.run_test(size=(80, 24)) as pilot:
        await pilot.press("q")
        await pilot.pause()
    assert not app.is_running


# ---------------------------------------------------------------------------------- snapshots

@pytest.mark.parametrize("n,size,keys", [
    (10, (80, 24), ()),
    (10, (160, 40), ()),
    (250, (80, 24), ()),
    (250, (160, 48), ()),
    (250, (80, 24), ("slash", *"crit")),
])
def test_layout_snapshot(snap_compare, n: int, size: tuple[int, int],  # noqa: ANN001
                         keys: tuple[str, ...]) -> None:
    app = fixed_app() if n == 10 else big_app(n)

    async def run_before(pilot) -> None:  # noqa: ANN001
        await _ready(app, pilot)
        for k in keys:
            await pilot.press(k)
        steady_cursors(app)
        app.refresh_view()
        await pilot.pause()

    assert snap_compare(app, terminal_size=size, run_before=run_before)


def test_label_picker_snapshot(snap_compare) -> None:  # noqa: ANN001
    app = fixed_app()

    async def run_before(pilot) -> None:  # noqa: ANN001
        await _ready(app, pilot)
        await pilot.press("g", *"HH")
        steady_cursors(app)
        await pilot.pause()

    assert snap_compare(app, terminal_size=(80, 24), run_before=run_before)


async def test_map_coverage_shading_lies_under_the_cells_it_counts() -> None:
    """A vehicle in the SW cell, whose count is the only one, sits on shading; one in the NE
    corner does not (the shading used to be drawn half a view off)."""
    import numpy as np
    from textual.app import App

    from gcs.fleet import Fleet

    fleet = Fleet((59.89, 10.62), clock=lambda: NOW)
    for s, (x, y) in ((1, (50.0, 50.0)), (2, (950.0, 950.0))):
        lat, lon = area_to_latlon(x, y, 59.89, 10.62)
        fleet.handle(_decode(M.MAVLink_global_position_int_message(
            1000, int(lat * 1e7), int(lon * 1e7), 0, 0, 0, 0, 0, 0), s, 1), NOW)
    counts = np.zeros((10, 10), dtype=np.int64)
    counts[0, 0] = 4

    class MapApp(App):
        def compose(self):  # noqa: ANN202
            yield SwarmMap(1000.0, 1000.0, 100.0, 200.0, id="m")

    app = MapApp()
    async with app.run_test(size=(60, 30)) as pilot:
        m = app.query_one(SwarmMap)
        m.trails = m.links = False
        m.update_data(fleet, NOW, set(), counts, [])
        await pilot.pause()
        bg = {}
        for y in range(m.size.height - 1):
            for seg in m.render_line(y):
                for ch in seg.text:
                    if ch in "12":
                        bg[ch] = seg.style.bgcolor if seg.style else None
        from rich.color import Color

        from gcs.widgets.swarm_map import _SHADE
        assert bg["2"] == Color.parse(_SHADE[0]), bg  # inside the area, never visited
        assert bg["1"] == Color.parse(_SHADE[-1]), bg  # the most visited cell
