"""The replay's part of :class:`gcs.app.GcsApp` (``mfswarm gcs --replay FILE.tlog``): feeding the
recorded messages to the model on the log's time (:class:`gcs.replay.Replay` is the clock), the
recorded commands and acks into the table's ack column, and the replay keys. A mixin because
Textual finds actions (``action_replay_*``) by name on the App's classes; its state
(``_replay_cmds``, ``_next_sample``, ``_next_roll``) lives on the app. Private: only
:class:`gcs.app.GcsApp` uses it.
"""

from __future__ import annotations

from typing import Any

from textual.css.query import NoMatches

from . import commands as cmd
from .fleet import AckState, Fleet
from .live import LiveDescriptors
from .replay import GROUND_SYSIDS, JumpScreen, ReplayBar, fmt_time, parse_time
from .widgets.fleet_table import FleetTable

M_ARM = cmd.M.MAV_CMD_COMPONENT_ARM_DISARM
#: Table ack-column names of the commands a replay shows (as the live sweeps name them).
_SHORT = {M_ARM: "ARM", cmd.M.MAV_CMD_NAV_TAKEOFF: "TKO", cmd.M.MAV_CMD_NAV_LAND: "LND",
          cmd.M.MAV_CMD_NAV_RETURN_TO_LAUNCH: "RTL", cmd.MAV_CMD_SELECT_PRIMITIVE: "SEL",
          cmd.MAV_CMD_ENGAGE: "ENG", cmd.M.MAV_CMD_DO_SET_MODE: "MODE"}


class ReplayControls:
    """Mixin of :class:`gcs.app.GcsApp`: playing a recorded flight back."""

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
