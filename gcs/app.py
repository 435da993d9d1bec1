"""The ground station application (Textual).

Views (keys 1-3): the fleet (table, health summary, live descriptors), the map, the repertoire
browser. Commands act on the selection (all vehicles by default; space toggles the one under the
cursor). Every key is in the help screen (``?``); every command is in the palette (ctrl+p).

The app owns the model (:class:`gcs.fleet.Fleet`, :class:`gcs.live.LiveDescriptors`), the link
(:class:`gcs.link.MavLink`) and the command dispatcher; widgets get data pushed to them on a
refresh timer ("attributes down") and report operator intent by messages ("messages up").
Time is injectable (``clock``, monotonic seconds) for deterministic tests.

One module (about 1000 lines): the widgets, the model, the link and the commands are already in
their own modules; what stays is :class:`GcsApp`'s key bindings, actions and message handlers,
which Textual finds by name on the App (mixins would only spread one class over files).
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.text import Text
from textual.app import App, ComposeResult, SystemCommand
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.css.query import NoMatches
from textual.screen import ModalScreen, Screen
from textual.widgets import ContentSwitcher, Footer, Header, Input, Label, Static

from mfbase.autopilots import Autopilot
from mfbase.errors import MfswarmError
from repertoires.repertoire import Repertoire

from . import commands as cmd
from .fleet import AckState, Fleet
from .link import Endpoint, MavLink, TlogWriter
from .live import LiveDescriptors, bands_of
from .repertoire_view import LabelScreen, QueryScreen, RepertoireView
from .replay import GROUND_SYSIDS, JumpScreen, ReplayBar, fmt_time, parse_time
from .widgets.fleet_board import FleetBoard, board_height
from .widgets.fleet_table import COMPACT_WIDTH, FULL_WIDTH, FleetFilter, FleetTable
from .widgets.panels import DescriptorPanel, HealthBar, StatusLine, health_text
from .widgets.swarm_map import SwarmMap

VIEWS = ("fleet", "map", "repertoire")
M_ARM = cmd.M.MAV_CMD_COMPONENT_ARM_DISARM
#: The actions that command vehicles (disabled while replaying).
_COMMAND_ACTIONS = frozenset({"arm", "disarm", "takeoff", "land", "return_home", "fly_cursor",
                              "engage", "disengage", "emergency_land"})
#: Table ack-column names of the commands a replay shows (as the live sweeps name them).
_SHORT = {M_ARM: "ARM", cmd.M.MAV_CMD_NAV_TAKEOFF: "TKO", cmd.M.MAV_CMD_NAV_LAND: "LND",
          cmd.M.MAV_CMD_NAV_RETURN_TO_LAUNCH: "RTL", cmd.MAV_CMD_SELECT_PRIMITIVE: "SEL",
          cmd.MAV_CMD_ENGAGE: "ENG", cmd.M.MAV_CMD_DO_SET_MODE: "MODE"}
#: Lines of the fleet view that are not table rows: header, health bar, status line, footer,
#: the descriptor panel (4) and the table's header.
CHROME_LINES = 9
#: Narrowest map [columns] shown beside the full table, and beside the compact one.
MAP_MIN_WIDE = 40
MAP_MIN = 28
LAYOUT_MODES = ("auto", "table", "map")


@dataclass(frozen=True)
class FleetLayout:
    """How the fleet view uses the screen: the map beside the table, the compact table (fewer
    columns, so that the map fits), the board (every vehicle as one character, when the table
    cannot show them all)."""

    map: bool
    compact: bool
    board: bool


def fleet_layout(width: int, height: int, n: int, mode: str = "auto",
                 extra_lines: int = 0) -> FleetLayout:
    """The fleet view's layout for a ``width`` x ``height`` terminal and ``n`` vehicles.

    ``auto``: the full table and the map side by side when both fit (>= 80 + 40 columns); on a
    narrower terminal the compact table and the map while every vehicle has a row, else the full
    table under the board. ``table``: never the map. ``map``: the map whenever the compact table
    leaves it :data:`MAP_MIN` columns. ``extra_lines``: lines taken by other bars (replay).
    """
    rows = height - CHROME_LINES - extra_lines
    board = n > rows
    if mode == "table":
        return FleetLayout(False, False, board)
    if width >= FULL_WIDTH + MAP_MIN_WIDE:
        return FleetLayout(True, False, board)
    if width >= COMPACT_WIDTH + MAP_MIN and (not board or mode == "map"):
        return FleetLayout(True, True, board)
    return FleetLayout(False, False, board)


class HelpScreen(ModalScreen[None]):
    """Every key, generated from the bindings so it cannot drift from them; typing filters the
    list (by key or description), Esc closes."""

    BINDINGS = [Binding("escape,f1", "dismiss(None)", "Close")]

    def __init__(self, sections: list[tuple[str, list[tuple[str, str]]]]) -> None:
        super().__init__()
        self.sections = sections

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog", classes="help"):
            yield Input(placeholder="type to filter the keys (e.g. land, map, g); Esc closes",
                        id="help-filter")
            with VerticalScroll(id="help-scroll"):
                yield Static(self.help_text(""), id="help-text")

    def on_mount(self) -> None:
        self.query_one("#help-filter", Input).focus()

    def help_text(self, typed: str) -> Text:
        """The sections' rows that contain ``typed`` (case-insensitive) in the key or the
        description; every row for an empty text."""
        t = Text()
        needle = typed.strip().lower()
        shown = 0
        for title, rows in self.sections:
            hits = [(k, d) for k, d in rows
                    if not needle or needle in k.lower() or needle in d.lower()]
            if not hits:
                continue
            t.append(f"{title}\n", style="bold underline")
            for key, desc in hits:
                t.append(f"  {key:<16}", style="bold")
                t.append(f"{desc}\n")
                shown += 1
            t.append("\n")
        if not shown:
            t.append(f"no key matches {typed!r}\n\n", style="bold red")
        t.append("Type to filter; Esc closes this screen.", style="dim")
        return t

    def on_input_changed(self, event: Input.Changed) -> None:
        self.query_one("#help-text", Static).update(self.help_text(event.value))


class ConfirmScreen(ModalScreen[bool]):
    """A yes/no question; ``y`` confirms, anything in BINDINGS' no-list cancels."""

    BINDINGS = [Binding("y", "dismiss(True)", "Yes"), Binding("n,escape", "dismiss(False)", "No")]

    def __init__(self, question: str) -> None:
        super().__init__()
        self.question = question

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog", classes="danger"):
            yield Label(Text(self.question, style="bold"))
            yield Label("y = yes      n / Esc = cancel")


def _key_name(key: str) -> str:
    names = {"question_mark": "?", "exclamation_mark": "!", "asterisk": "*", "slash": "/",
             "comma": ",", "full_stop": ".", "left_square_bracket": "[",
             "right_square_bracket": "]", "plus": "+", "equals_sign": "=", "minus": "-",
             "space": "space", "escape": "Esc", "enter": "Enter"}
    return "/".join(names.get(k, k) for k in key.split(","))


class GcsApp(App[int]):
    """The mfswarm ground station.

    Args:
        endpoint: where to connect (None: no link, for tests that feed messages by hand).
        swarm_endpoint: the swarm network, if separate (the onboard nodes take their commands
            there and share emitter predictions there); commands to compid 191 go on it.
        repertoire: the repertoire the operator picks primitives from (None: browser disabled).
        repertoire_notice: a line shown with the repertoire (e.g. "fallback to the published").
        tlog_path / audit_path: records (None: not written).
        clock: monotonic seconds; wallclock: Unix seconds (both injectable).
        refresh_s: UI refresh period [s].
        retry_s / timeout_s: ack sweep retry period and timeout [s].
        takeoff_alt_m: take-off height above home [m].
        notice: a persistent line for the status bar (e.g. the demo's).
    """

    CSS_PATH = "app.tcss"
    TITLE = "mfswarm gcs"
    ENABLE_COMMAND_PALETTE = True

    BINDINGS = [
        Binding("1", "view('fleet')", "Fleet",
                tooltip="the fleet: table, health, live descriptors (and the map when wide)"),
        Binding("2", "view('map')", "Map", tooltip="the map of the area and the swarm"),
        Binding("3", "view('repertoire')", "Repertoire", tooltip="the repertoire browser"),
        Binding("question_mark,f1", "help", "Help", key_display="?", tooltip="every key"),
        Binding("v", "layout", "Layout", show=False,
                tooltip="fleet view layout: auto (table + map when they fit) / table / map"),
        Binding("g", "labels", "Jump to label", show=False,
                tooltip="jump to a labelled primitive (type to filter, e.g. HHH)"),
        Binding("a", "select_all", "Sel all", show=False,
                tooltip="select every vehicle (commands go to the selection)"),
        Binding("u", "select_none", "Sel none", show=False, tooltip="clear the selection"),
        Binding("A", "arm", "Arm", show=False, tooltip="arm the selection"),
        Binding("D", "disarm", "Disarm", show=False, tooltip="disarm the selection"),
        Binding("T", "takeoff", "Takeoff", tooltip="arm and take off the selection"),
        Binding("L", "land", "Land", tooltip="land the selection (onboard nodes disengage first)"),
        Binding("R", "return_home", "RTL", show=False,
                tooltip="return the selection to launch (onboard nodes disengage first)"),
        Binding("P", "fly_cursor", "Pick prim", show=False,
                tooltip="fly the primitive under the repertoire cursor"),
        Binding("E", "engage", "Engage", tooltip="engage: the onboard nodes fly the primitive"),
        Binding("X", "disengage", "Disengage", show=False,
                tooltip="disengage: the onboard nodes stop, the vehicles hold"),
        Binding("exclamation_mark", "emergency_land", "LAND ALL", key_display="!",
                tooltip="EMERGENCY: land every vehicle heard (asks first)"),
        Binding("p", "replay_pause", "Pause/play", tooltip="replay: pause or play"),
        Binding("less_than_sign", "replay_speed(False)", "Slower", key_display="<",
                show=False, tooltip="replay: half the speed"),
        Binding("greater_than_sign", "replay_speed(True)", "Faster", key_display=">",
                show=False, tooltip="replay: twice the speed"),
        Binding("b", "replay_skip(-10)", "-10 s", show=False, tooltip="replay: back 10 s"),
        Binding("f", "replay_skip(10)", "+10 s", show=False, tooltip="replay: forward 10 s"),
        Binding("B", "replay_skip(-60)", "-60 s", show=False, tooltip="replay: back 60 s"),
        Binding("F", "replay_skip(60)", "+60 s", show=False, tooltip="replay: forward 60 s"),
        Binding("J", "replay_jump", "Jump", show=False,
                tooltip="replay: jump to a time (75, 1:15, +30, 50%, end)"),
        Binding("q,ctrl+q", "quit", "Quit",
                tooltip="quit (asks first while a vehicle is armed; the demo stops what it "
                "started)"),
    ]

    HELP_EXTRA = [
        ("ctrl+p", "command palette: every command by name"),
    ]

    def __init__(self, *, endpoint: Endpoint | None = None,
                 swarm_endpoint: Endpoint | None = None, repertoire: Repertoire | None = None,
                 repertoire_notice: str = "", tlog_path: str | Path | None = None,
                 audit_path: str | Path | None = None, clock: Callable[[], float] = time.monotonic,
                 wallclock: Callable[[], float] = time.time, refresh_s: float = 0.5,
                 retry_s: float = 0.5, timeout_s: float = 5.0, takeoff_alt_m: float = 10.0,
                 notice: str = "", live_timers: bool = True, replay: Any = None) -> None:
        super().__init__()
        self.replay = replay
        self.endpoint = endpoint
        self.swarm_endpoint = swarm_endpoint
        self.swarm_link: MavLink | None = None
        self.repertoire = repertoire
        self.repertoire_notice = repertoire_notice
        self.clock = clock
        self.wallclock = wallclock
        self.refresh_s = refresh_s
        self.takeoff_alt_m = takeoff_alt_m
        self.notice = notice
        self.live_timers = live_timers
        self.fatal: str | None = None
        scn = repertoire.scenario if repertoire is not None else None
        origin = (scn.area.origin_lat_deg, scn.area.origin_lon_deg) if scn else (59.89, 10.62)
        self._origin = origin
        self._live_scenario = scn  # live descriptors follow the repertoire's scenario
        self.fleet = Fleet(origin, clock)
        self.fleet.on_emit = self._emit
        self.live = LiveDescriptors(scn)
        self.tlog = TlogWriter(tlog_path, wallclock) if tlog_path else None
        self.audit = cmd.AuditLog(audit_path, wallclock)
        self.link: MavLink | None = None
        self.dispatcher = cmd.Dispatcher(self._send, self.audit, clock, retry_s, timeout_s)
        self.fleet.on_ack = self.dispatcher.on_ack
        self.fleet.on_statustext = self._statustext
        self.select_all = True
        self.selected: set[int] = set()
        self.chosen_cell: int | None = None
        self.status = "no command sent yet"
        self.refresh_ms: list[float] = []  # wall time of each refresh_view [ms]
        self.refresh_cpu_ms: list[float] = []  # its CPU time [ms]
        self._last_rx = -math.inf
        self._label_of = ({int(k): v for k, v in self._labels_by_flat().items()}
                          if repertoire is not None else {})
        self._started = clock()
        self._alerts: list[str] = []
        self._main: Screen | None = None
        self.layout_mode = "auto"
        self._engaged_reset = False
        self.layout: FleetLayout | None = None
        self._layout_key: tuple | None = None

    # ------------------------------------------------------------------ layout
    def compose(self) -> ComposeResult:
        yield Header(show_clock=False, icon="≡")
        yield HealthBar(id="health")
        scn = self.repertoire.scenario if self.repertoire is not None else None
        geometry = (scn.area.width_m if scn else 1000.0, scn.area.height_m if scn else 1000.0,
                    scn.cell_size_m if scn else 100.0, scn.comm_radius_m if scn else 200.0)
        with ContentSwitcher(initial="fleet", id="views"):
            with Horizontal(id="fleet"):
                with Vertical(id="fleet-left"):
                    yield FleetBoard(id="board")
                    yield FleetTable(id="table")
                    yield FleetFilter(placeholder="filter: 17, 10-20, crit, offbrd, no ack, "
                                      "HHH (Enter keeps, Esc clears)", id="fleet-filter")
                    yield DescriptorPanel(id="descriptors")
                # the map beside the table when they fit (fleet_layout)
                yield SwarmMap(*geometry, id="minimap")
            yield SwarmMap(*geometry, id="map")
            yield RepertoireView(self.repertoire, self.repertoire_notice, id="repertoire")
        if self.replay is not None:
            yield ReplayBar(id="replay")
        yield StatusLine(id="status")
        yield Footer()

    def _q(self, selector: Any, expect_type: Any = None) -> Any:
        """``query_one`` on the main screen (whatever modal screen is on top)."""
        main = self._main if self._main is not None else self.screen
        if expect_type is None:
            return main.query_one(selector)
        return main.query_one(selector, expect_type)

    async def on_mount(self) -> None:
        self._main = self.screen
        rep = self.repertoire
        where = (f"replay of {self.replay.path.name}" if self.replay is not None else
                 self.endpoint.url if self.endpoint else "no link")
        self.sub_title = (f"{where} | "
                          + (f"repertoire 0x{rep.repertoire_id:06x} ({len(rep)} elites)"
                             if rep is not None else "no repertoire"))
        if self.repertoire_notice:
            self.notify(self.repertoire_notice, severity="warning", timeout=10)
        if self.notice:
            self.notify(self.notice, severity="warning", timeout=10)
        try:
            if self.endpoint is not None:
                self.link = MavLink(self.endpoint, self._link_message, self.tlog,
                                    on_frame=self.fleet.track_seq)
                await self.link.open()
                self.audit.write("link", url=self.endpoint.url, local=self.link.local_address)
            if self.swarm_endpoint is not None:
                self.swarm_link = MavLink(self.swarm_endpoint, self._link_message, self.tlog,
                                          on_frame=self.fleet.track_seq, name="swarm")
                await self.swarm_link.open()
                self.swarm_link.heartbeat()
                self.audit.write("link", url=self.swarm_endpoint.url, role="swarm",
                                 local=self.swarm_link.local_address)
        except MfswarmError as exc:
            self.fatal = str(exc)
            self.exit(2, return_code=2)
            return
        self._q(FleetTable).focus()
        if self.replay is not None:
            self.notify("REPLAY of a recorded flight: commands are disabled", timeout=6)
            if self.live_timers:
                self.set_interval(0.1, self.replay_tick)
                self.set_interval(self.refresh_s, self.refresh_view)
            self.replay_tick()
        elif self.live_timers:
            self.set_interval(self.refresh_s, self.refresh_view)
            self.set_interval(1.0, self._every_second)
            self.set_interval(5.0, self.fleet.roll_link_window)
        self.refresh_view()

    def on_unmount(self) -> None:
        self.close()

    def close(self) -> None:
        """Close the link and the records (idempotent)."""
        for link in (self.link, self.swarm_link):
            if link is not None:
                link.close()
        if self.tlog is not None:
            self.tlog.close()
        self.audit.close()

    # ------------------------------------------------------------------ data in
    def _link_message(self, msg: Any, frame: bytes, addr: Any) -> None:
        self.ingest(msg)

    def ingest(self, msg: Any, now: float | None = None) -> None:
        """Feed one received message to the model (the link calls it; tests may too)."""
        now = self.clock() if now is None else now
        self._last_rx = now
        self.fleet.handle(msg, now)
        if msg.get_type() == "GLOBAL_POSITION_INT" and msg.get_srcComponent() == 1:
            v = self.fleet.get(msg.get_srcSystem())
            if v is not None and v.x_m is not None and v.time_boot_s is not None:
                self.live.observe(v.sysid, v.time_boot_s, v.x_m, v.y_m)

    def _emit(self, sysid: int, x: float, y: float) -> None:
        """A node's emitter prediction (area frame [m]), timed by its vehicle's clock."""
        v = self.fleet.get(sysid)
        if v is not None and v.time_boot_s is not None:
            self.live.predict(sysid, v.time_boot_s, x, y)

    def _statustext(self, sysid: int, compid: int, severity: int, text: str) -> None:
        self.audit.write("statustext", sysid=sysid, compid=compid, severity=severity, text=text)
        if severity <= 4:  # warnings and worse
            self._alerts.append(f"{sysid}/{compid}: {text}")
            del self._alerts[:-5]

    def _send(self, msg: Any, sysid: int) -> int:
        """Commands for the onboard nodes go on the swarm network when there is one."""
        if (self.swarm_link is not None
                and getattr(msg, "target_component", 0) == cmd.ONBOARD_COMPID):
            return self.swarm_link.send(msg, sysid)
        if self.link is None:
            return 0
        return self.link.send(msg, sysid)

    def _every_second(self) -> None:
        for link in (self.link, self.swarm_link):
            if link is not None:
                link.heartbeat()
        if self.tlog is not None:
            self.tlog.flush()
        self.sample_descriptors()

    def sample_descriptors(self) -> None:
        """Sample the live descriptors (once a second)."""
        alive = [v for v in self.fleet.alive() if v.x_m is not None]
        if not alive:
            return
        t = max((v.time_boot_s or 0.0) for v in alive)
        self.live.sample(t)

    # ------------------------------------------------------------------ selection
    def targets(self) -> list[int]:
        """The sysids commands go to: the selection (every live vehicle when 'all')."""
        if self.select_all:
            return [v.sysid for v in self.fleet.alive()]
        return sorted(s for s in self.selected if s in self.fleet)

    def selection_text(self) -> str:
        if self.select_all:
            return f"all ({len(self.fleet.alive())})"
        ids = sorted(self.selected)
        if not ids:
            return "none (space selects, a = all)"
        shown = ",".join(map(str, ids[:6])) + ("..." if len(ids) > 6 else "")
        return f"{len(ids)} ({shown})"

    def on_fleet_table_selection_toggled(self, event: FleetTable.SelectionToggled) -> None:
        if self.select_all:
            self.select_all = False
            self.selected = {v.sysid for v in self.fleet.alive()}
        self.selected ^= {event.sysid}
        self._mark_all_dirty()
        self.refresh_view()

    def action_select_all(self) -> None:
        self.select_all = True
        self.selected = set()
        self._mark_all_dirty()
        self.refresh_view()

    def action_select_none(self) -> None:
        self.select_all = False
        self.selected = set()
        self._mark_all_dirty()
        self.refresh_view()

    def _mark_all_dirty(self) -> None:
        self.fleet.dirty.update(self.fleet.vehicles)

    def shown_selected(self) -> set[int]:
        return set(self.fleet.vehicles) if self.select_all else self.selected

    # ------------------------------------------------------------------ refresh
    def refresh_view(self) -> None:
        """Push the model to the widgets (called on a timer)."""
        if self._main is None or not self._main.is_attached:
            return
        try:
            self._refresh_view()
        except NoMatches:  # shutting down: the widgets are gone
            return

    def _refresh_view(self) -> None:
        t0 = time.perf_counter()
        c0 = time.thread_time()
        now = self.clock()
        fleet = self.fleet
        switcher = self._q(ContentSwitcher)
        sel = self.shown_selected()
        self._apply_layout()
        if switcher.current == "fleet":
            table = self._q(FleetTable)
            if self.layout.board:
                self._q(FleetBoard).update_data(fleet, now, sel)
            dirty = fleet.take_dirty()
            # vehicles crossing the stale/lost thresholds change without any message
            for v in fleet.vehicles.values():
                if v.age(now) > 2.5:
                    dirty.add(v.sysid)
            table.sync(fleet, dirty, now, sel, self._label_of)
        buckets = fleet.buckets(now)
        extra = alarm = ""
        if self.link is not None:
            st = self.link.stats
            extra = f"rx {st.frames} tx {st.sent}"
        table = self._q(FleetTable)
        if table.filter_text:
            extra = (f"filter {table.filter_text!r}: {len(fleet) - table.hidden}/{len(fleet)} "
                     "shown" + (f" | {extra}" if extra else ""))
            silent = now - max(self._last_rx, self._started)
            if silent > 5.0:
                alarm = f"NOTHING HEARD for {silent:.0f} s on {self.endpoint.url}: swarm up?"
        self._q(HealthBar).update(health_text({b: len(s) for b, s in buckets.items()},
                                                     self.selection_text(), extra, alarm))
        status = Text(self.status)
        if self._alerts:
            status.append("  | " + self._alerts[-1], style="bold yellow")
        self._q(StatusLine).update(status)
        active = self._active_cells()
        minimap = self._q("#minimap", SwarmMap)
        if switcher.current == "map" or (switcher.current == "fleet" and minimap.display):
            preds = [v.emit_xy for v in fleet.vehicles.values() if v.emit_xy is not None]
            target = "#map" if switcher.current == "map" else "#minimap"
            self._q(target, SwarmMap).update_data(fleet, now, sel, self.live.counts,
                                                         preds)
        elif switcher.current == "repertoire":
            self._q(RepertoireView).set_active(set(active))
        if switcher.current == "fleet":
            self._show_descriptors(active)
        self.refresh_ms.append((time.perf_counter() - t0) * 1000.0)
        self.refresh_cpu_ms.append((time.thread_time() - c0) * 1000.0)
        del self.refresh_ms[:-1000], self.refresh_cpu_ms[:-1000]

    def _apply_layout(self) -> None:
        """Lay the fleet view out for the terminal's size and the fleet's (:func:`fleet_layout`);
        only when one of them (or the operator's mode) changed."""
        w, h = self.size
        key = (w, h, len(self.fleet), self.layout_mode)
        if key == self._layout_key:
            return
        self._layout_key = key
        lay = fleet_layout(w, h, len(self.fleet), self.layout_mode,
                           1 if self.replay is not None else 0)
        self.layout = lay
        table = self._q(FleetTable)
        left = self._q("#fleet-left")
        self._q("#minimap", SwarmMap).display = lay.map
        left_w = (COMPACT_WIDTH if lay.compact else FULL_WIDTH) if lay.map else w
        left.styles.width = left_w if lay.map else "1fr"
        board = self._q(FleetBoard)
        board.display = lay.board
        if lay.board:
            board.styles.height = board_height(len(self.fleet), left_w)
        if table.set_compact(lay.compact):
            self._mark_all_dirty()

    def action_layout(self) -> None:
        """Cycle the fleet view's layout mode (auto, table only, map)."""
        i = LAYOUT_MODES.index(self.layout_mode)
        self.layout_mode = LAYOUT_MODES[(i + 1) % len(LAYOUT_MODES)]
        self.notify(f"fleet layout: {self.layout_mode}", timeout=3)
        self.action_view("fleet")

    # ------------------------------------------------------------------ fleet filter
    def on_fleet_table_filter_requested(self, event: FleetTable.FilterRequested) -> None:
        f = self._q(FleetFilter)
        f.display = True
        f.focus()

    def on_input_changed(self, event: Input.Changed) -> None:
        if event.input.id == "fleet-filter":
            if self._q(FleetTable).set_filter(event.value):
                self._mark_all_dirty()
            self.refresh_view()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        if event.input.id == "fleet-filter":
            f = self._q(FleetFilter)
            f.display = bool(event.value.strip())
            self._q(FleetTable).focus()

    def on_fleet_filter_cleared(self, event: FleetFilter.Cleared) -> None:
        self._q(FleetFilter).display = False
        if self._q(FleetTable).set_filter(""):
            self._mark_all_dirty()
        self._q(FleetTable).focus()
        self.refresh_view()

    def on_fleet_board_picked(self, event: FleetBoard.Picked) -> None:
        table = self._q(FleetTable)
        try:
            table.move_cursor(row=table.get_row_index(str(event.sysid)))
        except Exception:  # noqa: BLE001 - filtered out of the table
            self.notify(f"vehicle {event.sysid} is hidden by the filter", severity="warning")
            return
        table.focus()

    def _active_cells(self) -> Counter:
        return Counter(v.active_cell for v in self.fleet.vehicles.values()
                       if v.active_cell is not None)

    def _show_descriptors(self, active: Counter) -> None:
        rep = self.repertoire
        cell = active.most_common(1)[0][0] if active else self.chosen_cell
        pred = None
        title = "live descriptors vs the repertoire's prediction: no primitive active"
        if cell is not None and rep is not None:
            if rep.has_cell(int(cell)):
                el = rep.flat(int(cell))
                pred = bands_of(el)
                n_on = active.get(cell, 0)
                c = ",".join(map(str, el.cell))
                vs = "1-flight band" if el.prediction is not None else "filed mean"
                title = (f"{el.label + ' ' if el.label else ''}#{cell} ({c}) {n_on} flying, "
                         f"live vs {vs}")
            else:
                title = (f"primitive {cell} is EMPTY in repertoire 0x{rep.repertoire_id:06x}: "
                         "the drones fly another repertoire?")
        lv = self.live
        self._q(DescriptorPanel).show(
            title, {"exploration": list(lv.exploration), "network": list(lv.network),
                    "localization": list(lv.localization)}, pred)

    def _labels_by_flat(self) -> dict[int, str]:
        rep = self.repertoire
        e = rep.elites
        return {int(e.index[i]): str(e.label[i]) for i in range(len(e)) if e.label[i]}

    # ------------------------------------------------------------------ replay
    def _replay_refuses(self) -> bool:
        if self.replay is None:
            return False
        self.notify("replay: commands are disabled (this is a recorded flight)",
                    severity="warning", timeout=4)
        return True

    def _new_model(self) -> None:
        """A fresh fleet and live descriptors (a replay seeking back rebuilds from the start)."""
        self.fleet = Fleet(self._origin, self.clock)
        self.fleet.on_ack = self.dispatcher.on_ack
        self.fleet.on_statustext = self._statustext
        self.fleet.on_emit = self._emit
        self.live = LiveDescriptors(self._live_scenario)
        self._alerts.clear()
        self._replay_cmds: dict[int, tuple[int, str, float]] = {}
        self._next_sample = 0.0
        self._next_roll = 5.0
        self._layout_key = None
        try:
            self._q(FleetTable)._reset()
        except NoMatches:
            pass

    def replay_tick(self) -> None:
        """Advance the replay and feed what it reached to the model."""
        rp = self.replay
        if not hasattr(self, "_replay_cmds"):
            self._new_model()
        self._replay_feed(rp.advance())
        try:
            self._q(ReplayBar).update(rp.status())
        except NoMatches:
            pass

    def _replay_feed(self, msgs: list[tuple[float, Any]]) -> None:
        for t, m in msgs:
            while t >= self._next_sample:  # once a second of log time, as live
                self.sample_descriptors()
                self._next_sample += 1.0
                self._replay_timeouts(t)
            while t >= self._next_roll:
                self.fleet.roll_link_window(t)
                self._next_roll += 5.0
            self._replay_message(t, m)

    def _replay_timeouts(self, t: float) -> None:
        """A recorded command nobody answered within the ack timeout shows 'no ack', as the
        live ground station gave up on it."""
        for s, (_c, short, sent) in self._replay_cmds.items():
            v = self.fleet.get(s)
            if v is not None and v.ack is not None and v.ack.state == "pending" and \
                    t - sent > self.dispatcher.timeout_s:
                v.ack = AckState(short, "timeout", v.ack.attempts)
                self.fleet.dirty.add(s)

    def _replay_message(self, t: float, m: Any) -> None:
        """One recorded message: the ground station's commands and the vehicles' acks set the
        table's ack column; the rest goes to the model as if heard now."""
        typ = m.get_type()
        src = m.get_srcSystem()
        if src in GROUND_SYSIDS:
            if typ == "COMMAND_LONG":
                short = _SHORT.get(int(m.command), str(int(m.command))[:4])
                if int(m.command) in (cmd.MAV_CMD_ENGAGE, M_ARM) and m.param1 < 0.5:
                    short = "DIS" if int(m.command) == cmd.MAV_CMD_ENGAGE else "DSRM"
                ids = ([v for v in self.fleet.sysids()] if m.target_system == 0
                       else [m.target_system])
                for s in ids:
                    v = self.fleet.get(s)
                    if v is None:
                        continue
                    first = m.confirmation == 0 and (v.ack is None or v.ack.command != short
                                                    or v.ack.state != "pending")
                    v.ack = AckState(short, "pending", 1 if first else
                                         (v.ack.attempts + 1 if v.ack else 1))
                    self._replay_cmds[s] = (int(m.command), short, t)
                    self.fleet.dirty.add(s)
                self.status = f"{fmt_time(t)}: the ground station sent {short} to " + (
                    "all" if m.target_system == 0 else f"vehicle {m.target_system}")
            return
        if typ == "COMMAND_ACK" and 1 <= src <= 250:
            v = self.fleet.get(src)
            want = self._replay_cmds.get(src)
            if v is not None and want is not None and want[0] == int(m.command) and \
                    v.ack is not None and v.ack.state == "pending":
                name = cmd.RESULT_NAMES.get(int(m.result), str(int(m.result)))
                if name != "IN_PROGRESS":
                    v.ack = AckState(want[1], "ok" if name == "ACCEPTED" else "rejected",
                                         v.ack.attempts, name)
                    self.fleet.dirty.add(src)
                    if want[0] == cmd.MAV_CMD_ENGAGE and want[1] == "ENG" and name == \
                            "ACCEPTED" and not self._engaged_reset:
                        self.live.reset()
                        self._engaged_reset = True
                    if want[1] != "ENG":
                        self._engaged_reset = False
        self.ingest(m, t)

    def replay_seek(self, t: float) -> None:
        rp = self.replay
        if rp.seek(t):
            self._new_model()
        self._replay_feed(rp.take_until(rp.position))
        self._mark_all_dirty()
        self._q(ReplayBar).update(rp.status())
        self.refresh_view()

    def action_replay_pause(self) -> None:
        if self.replay is not None:
            self.replay.toggle()
            self._q(ReplayBar).update(self.replay.status())

    def action_replay_speed(self, up: bool) -> None:
        if self.replay is not None:
            self.replay.faster(up)
            self._q(ReplayBar).update(self.replay.status())

    def action_replay_skip(self, seconds: float) -> None:
        if self.replay is not None:
            self.replay_seek(self.replay.position + seconds)

    def action_replay_jump(self) -> None:
        rp = self.replay
        if rp is None:
            return

        def done(text: str | None) -> None:
            if text is not None:
                self.replay_seek(parse_time(text, rp.position, rp.duration))

        self.push_screen(JumpScreen(rp.position, rp.duration), done)

    def check_action(self, action: str, parameters: tuple[object, ...]) -> bool | None:
        """The replay keys exist only while replaying; while replaying the command keys are
        shown disabled (None)."""
        if action.startswith("replay_"):
            return self.replay is not None
        if self.replay is not None and action in _COMMAND_ACTIONS:
            return None
        return True

    # ------------------------------------------------------------------ views
    def action_view(self, name: str) -> None:
        self._q(ContentSwitcher).current = name
        widget = {"fleet": "#table", "map": "#map", "repertoire": "#repertoire"}[name]
        self._q(widget).focus()
        self.refresh_view()

    def help_sections(self) -> list[tuple[str, list[tuple[str, str]]]]:
        """Every key binding, by where it applies."""
        def rows(bindings: Iterable[Any]) -> list[tuple[str, str]]:
            out = []
            for b in bindings:
                if isinstance(b, tuple):
                    b = Binding(*b)
                out.append((b.key_display or _key_name(b.key),
                            b.tooltip or b.description or b.action))
            return out

        everywhere = [b for b in self.BINDINGS if not b.action.startswith("replay_")]
        replay = [b for b in self.BINDINGS if b.action.startswith("replay_")]
        return [
            ("Everywhere", rows(everywhere) + self.HELP_EXTRA),
            ("Fleet table (1)", [("up/down", "move the cursor")] + rows(FleetTable.BINDINGS)),
            ("Map (2)", rows(SwarmMap.BINDINGS)),
            ("Repertoire (3)", [("up/down", "exploration bin +/-"),
                                ("left/right", "network bin -/+"),
                                (", .", "network bin -/+ 10"),
                                ("[ ]", "localization bin -/+")]
             + [r for r in rows(RepertoireView.BINDINGS) if r[0] not in
                ("left", "right", "comma", "full_stop", "up", "down", "left_square_bracket",
                 "right_square_bracket", ",", ".", "[", "]")]),
            ("Replay (mfswarm gcs --replay FILE.tlog)", rows(replay)),
        ]

    def action_help(self) -> None:
        self.push_screen(HelpScreen(self.help_sections()))

    def get_system_commands(self, screen: Screen) -> Iterable[SystemCommand]:
        yield from super().get_system_commands(screen)
        for title, help_, fn in (
            ("Arm", "arm the selected vehicles", self.action_arm),
            ("Disarm", "disarm the selected vehicles", self.action_disarm),
            ("Take off", "arm and take off the selection", self.action_takeoff),
            ("Land", "land the selection", self.action_land),
            ("Return to launch", "return the selection home", self.action_return_home),
            ("Fly primitive under the cursor", "select the repertoire cursor's primitive",
             self.action_fly_cursor),
            ("Engage", "fly the active primitive", self.action_engage),
            ("Disengage", "stop the primitive, hold position", self.action_disengage),
            ("EMERGENCY LAND ALL", "land every vehicle (asks first)", self.action_emergency_land),
            ("Select all vehicles", "commands go to every vehicle", self.action_select_all),
            ("Select no vehicle", "clear the selection", self.action_select_none),
            ("Fleet view", "the table", lambda: self.action_view("fleet")),
            ("Map view", "the map", lambda: self.action_view("map")),
            ("Repertoire view", "the browser", lambda: self.action_view("repertoire")),
            ("Query the repertoire", "e.g. network >= 0.7, most exploration", self.open_query),
            ("Jump to label", "pick a labelled primitive", self.open_labels),
            ("Help", "every key", self.action_help),
        ):
            yield SystemCommand(title, help_, fn)

    def open_query(self) -> None:
        if self.repertoire is None:
            self.notify("no repertoire loaded", severity="error")
            return
        self.action_view("repertoire")
        view = self._q(RepertoireView)
        self.push_screen(QueryScreen(self.repertoire), lambda f: f is not None and view.jump(f))

    def action_labels(self) -> None:
        self.open_labels()

    def open_labels(self) -> None:
        if self.repertoire is None or not self.repertoire.labels:
            self.notify("no labels in this repertoire", severity="warning")
            return
        self.action_view("repertoire")
        view = self._q(RepertoireView)
        self.push_screen(LabelScreen(self.repertoire),
                         lambda f: f is not None and view.jump(int(f)))

    # ------------------------------------------------------------------ commands
    def _start(self, specs: list[cmd.CommandSpec], targets: list[int] | None = None,
               chain: bool = False) -> bool:
        """Run sweeps one after the other on a worker; with ``chain`` each next one goes only to
        the vehicles that accepted the previous. False if there is no target (or replaying)."""
        if self._replay_refuses():
            return False
        targets = self.targets() if targets is None else targets
        if not targets:
            self.notify("no vehicle selected (or none heard): nothing sent", severity="warning")
            return False
        self.run_worker(self._run_sweeps(specs, targets, chain), group="commands",
                        exclusive=False)
        return True

    async def _run_sweeps(self, specs: list[cmd.CommandSpec], targets: list[int],
                          chain: bool) -> None:
        try:
            await self._sweeps(specs, targets, chain)
        except Exception as exc:  # noqa: BLE001 - a command failure must not end the UI
            self.audit.write("error", where="command", error=repr(exc))
            self.notify(f"command failed: {exc!r}", severity="error", timeout=10)

    async def _sweeps(self, specs: list[cmd.CommandSpec], targets: list[int],
                      chain: bool) -> None:
        for spec in specs:
            passing: list[int] = []
            if spec.only is not None:
                passing = [s for s in targets if not spec.only(s)]
                targets = [s for s in targets if spec.only(s)]
                if not targets:  # not for any of these: they go on to the next command
                    targets = passing
                    continue
            if spec.broadcast and set(targets) != {v.sysid for v in self.fleet.alive()}:
                spec = cmd.CommandSpec(spec.short, spec.title, spec.command, spec.compid,
                                       spec.params, False, spec.timeout_s, spec.only)
            sweep = self.dispatcher.new_sweep(spec, targets)
            sweep.on_change = lambda ids, sw=sweep: self.fleet.set_ack(
                ids, sw.states.get)
            self.status = f"{spec.title} -> {len(targets)} vehicle(s): waiting for acks..."
            summ = await self.dispatcher.run(sweep)
            self.status = self._summary_text(sweep, summ)
            bad = summ["rejected"] + summ["timeout"]
            if spec.command == cmd.MAV_CMD_SELECT_PRIMITIVE:
                denied = [s for s in summ["rejected"] if sweep.states[s].result == "DENIED"]
                if denied:
                    rid = self.repertoire.repertoire_id if self.repertoire else 0
                    self.notify(f"{len(denied)} vehicle(s) DENIED primitive "
                                f"{int(spec.params_for(0)[0])}: their onboard repertoire is not "
                                f"0x{rid:06x} or lacks that cell; load the drones' repertoire "
                                "(--repertoire) or update the drones", severity="error",
                                timeout=15)
            elif spec.command == cmd.MAV_CMD_ENGAGE and spec.params_for(0)[0] == 1.0:
                if summ["ok"]:
                    self.live.reset()
            if bad:
                self.notify(self.status, severity="warning", timeout=8)
            else:
                self.notify(self.status, timeout=4)
            if chain:
                targets = sorted(summ["ok"] + passing)
                if not targets:
                    break
                await asyncio.sleep(0.3)

    def _summary_text(self, sweep: cmd.Sweep, summ: dict[str, list[int]]) -> str:
        def ids(xs: list[int]) -> str:
            return ",".join(map(str, xs[:8])) + ("..." if len(xs) > 8 else "")

        parts = [f"{sweep.spec.title}: {len(summ['ok'])}/{len(sweep.targets)} acknowledged"]
        if summ["rejected"]:
            res = Counter(sweep.states[s].result for s in summ["rejected"])
            parts.append(f"rejected {ids(summ['rejected'])} "
                         f"({', '.join(f'{k}' for k in res)})")
        if summ["timeout"]:
            parts.append(f"NO ACK from {ids(summ['timeout'])}")
        return "; ".join(parts)

    def action_arm(self) -> None:
        self._start([cmd.arm(True)])

    def action_disarm(self) -> None:
        self._start([cmd.arm(False)])

    def _takeoff_alt(self, sysid: int) -> float:
        """MAV_CMD_NAV_TAKEOFF param7 for ``--takeoff-alt`` above vehicle ``sysid``'s home:
        AMSL on PX4 (NaN while its home is unknown: PX4's default), above home on ArduPilot."""
        v = self.fleet.get(sysid)
        if v is None:
            return math.nan
        if v.autopilot is not None and not v.autopilot.takeoff_amsl:
            return v.autopilot.takeoff_param7(self.takeoff_alt_m, 0.0)
        if v.home_amsl_m is None:
            return math.nan
        return v.home_amsl_m + self.takeoff_alt_m

    def _autopilot_of(self, sysid: int) -> Autopilot | None:
        v = self.fleet.get(sysid)
        return v.autopilot if v is not None else None

    def action_takeoff(self) -> None:
        """Arm and take off the selection; ArduPilot vehicles are put in GUIDED first (their
        take-off needs it), PX4 ones go straight to arming."""
        guided = cmd.set_mode(self._autopilot_of, lambda ap: ap.takeoff_mode, "MODE",
                              "take-off mode")
        self._start([guided, cmd.arm(True), cmd.takeoff(self._takeoff_alt)], chain=True)

    def _take_over(self, spec: cmd.CommandSpec) -> None:
        """An autopilot mode command that must not be undone by an engaged onboard node: first
        disengage the selection's onboard nodes (short timeout), then send ``spec``."""
        targets = self.targets()
        onboard = any(self.fleet.get(s) is not None and self.fleet.get(s).onboard_last
                      is not None for s in targets)
        specs = [cmd.engage(False, True, timeout_s=1.5)] if onboard else []
        self._start([*specs, spec], targets)

    def action_land(self) -> None:
        self._take_over(cmd.land())

    def action_return_home(self) -> None:
        self._take_over(cmd.return_home())

    def fly(self, flat_index: int) -> bool:
        """Select the primitive at ``flat_index`` on the selection (broadcast + sweep)."""
        rep = self.repertoire
        if rep is None:
            self.notify("no repertoire loaded: cannot pick a primitive", severity="error")
            return False
        if not rep.has_cell(flat_index):
            self.notify(f"cell {flat_index} is empty in this repertoire", severity="error")
            return False
        self.chosen_cell = flat_index
        return self._start([cmd.select_primitive(flat_index, rep.repertoire_id, True)])

    def action_fly_cursor(self) -> None:
        self._q(RepertoireView).action_choose()

    def on_repertoire_view_chosen(self, event: RepertoireView.Chosen) -> None:
        self.fly(event.flat_index)

    def on_repertoire_view_notice(self, event: RepertoireView.Notice) -> None:
        self.notify(event.text, severity=event.severity)

    def action_engage(self) -> None:
        self._start([cmd.engage(True, True)])

    def action_disengage(self) -> None:
        self._start([cmd.engage(False, True)])

    async def action_quit(self) -> None:
        """Quit; while any vehicle heard is armed, ask first (one stray key must not leave a
        flying swarm without its ground station)."""
        armed = [v.sysid for v in self.fleet.alive() if v.armed]
        if not armed or self.replay is not None:
            self.exit()
            return

        def answer(yes: bool | None) -> None:
            if yes:
                self.exit()

        self.push_screen(ConfirmScreen(
            f"{len(armed)} vehicle(s) ARMED: quit the ground station anyway? (Real vehicles "
            "keep flying under their ground-station-loss rule.)"), answer)

    def action_emergency_land(self) -> None:
        if self._replay_refuses():
            return
        everyone = self.fleet.sysids()  # every vehicle ever heard: a packet may get through
        if not everyone:
            self.notify("no vehicle heard: nothing to land", severity="warning")
            return

        def answer(yes: bool | None) -> None:
            if yes:
                # land now; in parallel stop the onboard nodes (which hold when they stop), then
                # land again so that nobody stays holding
                self.audit.write("emergency_land", targets=everyone)
                self._start([cmd.land()], targets=everyone)
                self._start([cmd.engage(False, True, timeout_s=1.5), cmd.land()],
                            targets=everyone)
            else:
                self.notify("emergency landing cancelled")

        self.push_screen(ConfirmScreen(f"EMERGENCY: LAND ALL {len(everyone)} VEHICLES now?"),
                         answer)
