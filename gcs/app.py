"""The ground station application (Textual).

Views (keys 1-3): the fleet (table, health summary, live descriptors), the map, the repertoire
browser. Commands act on the selection (all vehicles by default; space toggles the one under the
cursor). Every key is in the help screen (``?``); every command is in the palette (ctrl+p).

The app owns the model (:class:`gcs.fleet.Fleet`, :class:`gcs.live.LiveDescriptors`), the link
(:class:`gcs.link.MavLink`) and the command dispatcher; widgets get data pushed to them on a
refresh timer ("attributes down") and report operator intent by messages ("messages up").
Time is injectable (``clock``, monotonic seconds) for deterministic tests.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
from rich.text import Text
from textual.app import App, ComposeResult, SystemCommand
from textual.binding import Binding
from textual.containers import Horizontal, Vertical, VerticalScroll
from textual.css.query import NoMatches
from textual.screen import ModalScreen, Screen
from textual.widgets import ContentSwitcher, Footer, Header, Label, Static

from onboard.errors import MfswarmError
from repertoires.repertoire import Repertoire

from . import commands as cmd
from .fleet import Fleet
from .link import Endpoint, MavLink, TlogWriter
from .live import LiveDescriptors, bands_of
from .repertoire_view import LabelScreen, QueryScreen, RepertoireView
from .widgets.fleet_table import FleetTable
from .widgets.panels import DescriptorPanel, HealthBar, StatusLine, health_text
from .widgets.swarm_map import SwarmMap

VIEWS = ("fleet", "map", "repertoire")
#: Terminal width [columns] from which the fleet view also shows the map.
WIDE = 150


class HelpScreen(ModalScreen[None]):
    """Every key, generated from the bindings so it cannot drift from them."""

    BINDINGS = [Binding("escape,q,question_mark,f1", "dismiss(None)", "Close")]

    def __init__(self, sections: list[tuple[str, list[tuple[str, str]]]]) -> None:
        super().__init__()
        self.sections = sections

    def compose(self) -> ComposeResult:
        t = Text()
        for title, rows in self.sections:
            t.append(f"{title}\n", style="bold underline")
            for key, desc in rows:
                t.append(f"  {key:<16}", style="bold")
                t.append(f"{desc}\n")
            t.append("\n")
        t.append("Esc closes this screen.", style="dim")
        with VerticalScroll(id="dialog"):
            yield Static(t, id="help-text")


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
        Binding("1", "view('fleet')", "Fleet"),
        Binding("2", "view('map')", "Map"),
        Binding("3", "view('repertoire')", "Repertoire"),
        Binding("question_mark,f1", "help", "Help", key_display="?"),
        Binding("a", "select_all", "Sel all", show=False),
        Binding("u", "select_none", "Sel none", show=False),
        Binding("A", "arm", "Arm", show=False),
        Binding("D", "disarm", "Disarm", show=False),
        Binding("T", "takeoff", "Takeoff"),
        Binding("L", "land", "Land"),
        Binding("R", "return_home", "RTL", show=False),
        Binding("P", "fly_cursor", "Pick prim", show=False),
        Binding("E", "engage", "Engage"),
        Binding("X", "disengage", "Disengage", show=False),
        Binding("exclamation_mark", "emergency_land", "LAND ALL", key_display="!"),
        Binding("q,ctrl+q", "quit", "Quit"),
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
                 notice: str = "", live_timers: bool = True) -> None:
        super().__init__()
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
        self.fleet = Fleet(origin, clock)
        self.live = LiveDescriptors(
            width_m=scn.area.width_m if scn else 1000.0,
            height_m=scn.area.height_m if scn else 1000.0,
            cell_size_m=scn.cell_size_m if scn else 100.0,
            comm_radius_m=scn.comm_radius_m if scn else 200.0,
            v_max_mps=scn.vehicle.max_speed_mps if scn else 10.0,
            loc_norm_m=scn.descriptors.localization_normaliser_m if scn else 500.0)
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
                    yield FleetTable(id="table")
                    yield DescriptorPanel(id="descriptors")
                # on wide terminals the map is also shown beside the table
                yield SwarmMap(*geometry, id="minimap")
            yield SwarmMap(*geometry, id="map")
            yield RepertoireView(self.repertoire, self.repertoire_notice, id="repertoire")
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
        self.sub_title = (f"{self.endpoint.url if self.endpoint else 'no link'} | "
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
        if self.live_timers:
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
            if v is not None and v.x_m is not None:
                self.live.observe(v.sysid, v.x_m, v.y_m)

    def _statustext(self, sysid: int, compid: int, severity: int, text: str) -> None:
        self.audit.write("statustext", sysid=sysid, compid=compid, severity=severity, text=text)
        if severity <= 4:  # warnings and worse
            self._alerts.append(f"{sysid}/{compid}: {text}")
            del self._alerts[:-5]

    def _send(self, msg: Any, sysid: int) -> int:
        """Commands for the onboard nodes go on the swarm network when there is one."""
        if self.swarm_link is not None and getattr(msg, "target_component", 0) == 191:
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
        pos = np.array([(v.x_m, v.y_m) for v in alive])
        preds = [p for h in self.fleet.emit_history.values() for p in h]
        self.live.sample(t, pos, np.array(preds).reshape(-1, 2))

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
        if switcher.current == "fleet":
            table = self._q(FleetTable)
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
            extra = f"rx {st.rx_packets} tx {st.tx_packets}"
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
        minimap.display = self.size.width >= WIDE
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
                lab = f" {el.label}" if el.label else ""
                n_on = active.get(cell, 0)
                vs = ("one flight's q10-q90" if el.prediction is not None
                      else "filed mean, no prediction")
                title = f"primitive {cell}{lab} {el.cell}, {n_on} flying: live vs {vs}"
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
                out.append((b.key_display or _key_name(b.key), b.description or b.action))
            return out

        return [
            ("Everywhere", rows(self.BINDINGS) + self.HELP_EXTRA),
            ("Fleet table (1)", [("up/down", "move the cursor")] + rows(FleetTable.BINDINGS)),
            ("Map (2)", rows(SwarmMap.BINDINGS)),
            ("Repertoire (3)", [("up/down", "exploration bin +/-"),
                                ("left/right", "network bin -/+"),
                                (", .", "network bin -/+ 10"),
                                ("[ ]", "localization bin -/+")]
             + [r for r in rows(RepertoireView.BINDINGS) if r[0] not in
                ("left", "right", "comma", "full_stop", "up", "down", "left_square_bracket",
                 "right_square_bracket", ",", ".", "[", "]")]),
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

    def open_labels(self) -> None:
        if self.repertoire is None or not self.repertoire.labels:
            self.notify("no labels in this repertoire", severity="warning")
            return
        self.action_view("repertoire")
        view = self._q(RepertoireView)
        self.push_screen(LabelScreen(self.repertoire), lambda f: f is not None and view.jump(f))

    # ------------------------------------------------------------------ commands
    def _start(self, specs: list[cmd.CommandSpec], targets: list[int] | None = None,
               chain: bool = False) -> bool:
        """Run sweeps one after the other on a worker; with ``chain`` each next one goes only to
        the vehicles that accepted the previous. False if there is no target."""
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
            if spec.broadcast and set(targets) != {v.sysid for v in self.fleet.alive()}:
                spec = cmd.CommandSpec(spec.short, spec.title, spec.command, spec.compid,
                                       spec.params, False, spec.timeout_s)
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
                targets = summ["ok"]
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
        v = self.fleet.get(sysid)
        if v is None or v.home_amsl_m is None:
            return math.nan
        return v.home_amsl_m + self.takeoff_alt_m

    def action_takeoff(self) -> None:
        self._start([cmd.arm(True), cmd.takeoff(self._takeoff_alt)], chain=True)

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

    def action_emergency_land(self) -> None:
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
