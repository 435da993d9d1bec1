"""The ground station application (Textual).

Views (keys 1-3): the fleet (table, health summary, live descriptors), the map, the repertoire
browser. Commands act on the selection (all vehicles by default; space toggles the one under the
cursor). Every key is in the help screen (``?``); every command is in the palette (ctrl+p).

The app owns the model (:class:`gcs.fleet.Fleet`, :class:`gcs.live.LiveDescriptors`), the link
(:class:`gcs.link.MavLink`) and the command dispatcher; widgets get data pushed to them on a
refresh timer ("attributes down") and report operator intent by messages ("messages up").
Time is injectable (``clock``, monotonic seconds) for deterministic tests.

Layout: this module holds :class:`GcsApp` (key bindings, the model and link, data in, the
selection, the refresh, views, help and palette); mixins in private modules hold its other
parts, because Textual finds actions and message handlers by name on the App's classes:
:mod:`gcs._app_commands` (commanding vehicles, the ack sweeps), :mod:`gcs._app_replay` (playing a
recording back), :mod:`gcs._app_fleet_view` (the fleet view's layout, filter and descriptor
panel). :mod:`gcs._screens` has the help and confirmation dialogs, :mod:`gcs._layout` the fleet
view's layout rule; their names import from here. Styles are in ``app.tcss``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from rich.text import Text
from textual.app import App, ComposeResult, SystemCommand
from textual.binding import Binding
from textual.containers import Horizontal, Vertical
from textual.css.query import NoMatches
from textual.screen import Screen
from textual.widgets import ContentSwitcher, Footer, Header

from mfbase.errors import MfswarmError
from repertoires.repertoire import Repertoire

from . import commands as cmd
from ._app_commands import _COMMAND_ACTIONS, CommandActions
from ._app_fleet_view import FleetViewControls
from ._app_replay import _SHORT, M_ARM, ReplayControls  # noqa: F401  (re-exported)
from ._layout import (  # noqa: F401  (re-exported)
    CHROME_LINES,
    LAYOUT_MODES,
    MAP_MIN,
    MAP_MIN_WIDE,
    FleetLayout,
    fleet_layout,
)
from ._screens import ConfirmScreen, HelpScreen, help_sections
from .fleet import Fleet
from .link import Endpoint, MavLink, TlogWriter
from .live import LiveDescriptors
from .repertoire_view import LabelScreen, QueryScreen, RepertoireView
from .replay import ReplayBar
from .widgets.fleet_board import FleetBoard
from .widgets.fleet_table import FleetFilter, FleetTable
from .widgets.panels import DescriptorPanel, HealthBar, StatusLine, health_text
from .widgets.swarm_map import SwarmMap

VIEWS = ("fleet", "map", "repertoire")


class GcsApp(CommandActions, ReplayControls, FleetViewControls, App[int]):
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
                 notice: str = "", live_timers: bool = True, replay: Any = None,
                 repertoire_path: str | Path | None = None) -> None:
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
        if replay is None:  # a live session: which software and repertoire it flies from
            self.audit.write_session(repertoire, repertoire_path)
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
        self._foreign_warned: set[int] = set()  # vehicles warned of carrying another repertoire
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
            table.sync(fleet, dirty, now, sel, self._label_of,
                       self.repertoire.repertoire_id if self.repertoire is not None else None)
        self._warn_foreign_repertoires()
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

    def _warn_foreign_repertoires(self) -> None:
        """Once per vehicle, a warning (and an audit line) when its onboard node says it
        carries another repertoire than this ground station's (``REP_ID``): its cells are
        another file's controllers and a selection from here would be refused, so the operator
        hears of it before trying, not after."""
        rep = self.repertoire
        if rep is None:
            return
        new = sorted(v.sysid for v in self.fleet.vehicles.values()
                     if v.carries_other_repertoire(rep.repertoire_id)
                     and v.sysid not in self._foreign_warned)
        if not new:
            return
        self._foreign_warned.update(new)
        ids = sorted({self.fleet.vehicles[s].repertoire_id for s in new})
        shown = ",".join(map(str, new[:8])) + ("..." if len(new) > 8 else "")
        self.notify(f"vehicle(s) {shown} carry repertoire "
                    f"{', '.join(f'0x{i:06x}' for i in ids)}, not this one "
                    f"(0x{rep.repertoire_id:06x}): selections from here will be refused; run "
                    "the ground station with --repertoire set to the nodes' file",
                    severity="warning", timeout=15)
        self.audit.write("repertoire_mismatch", vehicles=new, repertoire_ids=ids,
                         ours=int(rep.repertoire_id))

    def _labels_by_flat(self) -> dict[int, str]:
        rep = self.repertoire
        e = rep.elites
        return {int(e.index[i]): str(e.label[i]) for i in range(len(e)) if e.label[i]}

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
        """Every key binding, by where it applies (:func:`gcs._screens.help_sections`)."""
        return help_sections(self.BINDINGS, self.HELP_EXTRA)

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
