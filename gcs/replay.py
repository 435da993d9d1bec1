"""Playing a recorded flight back in the ground station (``mfswarm gcs --replay FILE.tlog``).

:class:`Replay` is a clock over a tlog (:func:`mfbase.mavlink.read_tlog`): a play position [s since
the log's first packet] that advances ``rate`` times the wall clock unless paused, and hands out
the messages up to it. The app feeds them to its model exactly as live ones, on the log's time
(its ``clock`` is :meth:`Replay.clock`), so every view, health bucket, trail and live descriptor
shows the flight as it was at that moment. Commands recorded in the log (the ground station's
own ``COMMAND_LONG``) and the vehicles' ``COMMAND_ACK`` fill the table's ack column; the
operator's command keys are disabled. Seeking back rebuilds the model from the start of the log
(cheap: a few seconds for 100 000 packets).

:class:`ReplayBar` is the one-line notice and position shown while replaying;
:class:`JumpScreen` asks for a time to jump to.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widgets import Input, Label, Static

from mfbase.mavlink import Tlog

RATES = (1 / 16, 1 / 8, 1 / 4, 1 / 2, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, 64.0)
#: Senders whose COMMAND_LONG are the ground station's (MAVLink's GCS sysid convention).
GROUND_SYSIDS = frozenset({255})


def fmt_time(s: float) -> str:
    """``m:ss.s`` (or ``h:mm:ss``) of ``s`` seconds."""
    s = max(0.0, s)
    if s >= 3600:
        return f"{int(s // 3600)}:{int(s % 3600 // 60):02d}:{int(s % 60):02d}"
    return f"{int(s // 60)}:{s % 60:04.1f}"


def parse_time(text: str, now: float, duration: float) -> float:
    """A jump target: ``75`` or ``1:15`` [s], ``+30`` / ``-30`` (relative), ``50%``, ``end``,
    ``start``. Raises ValueError with what is accepted."""
    t = text.strip().lower()
    if t in ("end", "$"):
        return duration
    if t in ("start", "0", "begin"):
        return 0.0
    try:
        if t.endswith("%"):
            return duration * float(t[:-1]) / 100.0
        if t[:1] in "+-":
            return now + float(t)
        if ":" in t:
            parts = [float(x) for x in t.split(":")]
            v = 0.0
            for x in parts:
                v = v * 60 + x
            return v
        return float(t)
    except ValueError:
        raise ValueError(f"cannot read {text!r}: give seconds (75), m:ss (1:15), +30 or -30, "
                         "50% or end") from None


class Replay:
    """A play position over a tlog's messages.

    Args:
        tlog: the log (messages in any order; sorted here by time).
        rate: log seconds per wall second (> 0).
        wallclock: monotonic wall seconds (injectable for tests).
    """

    def __init__(self, tlog: Tlog, rate: float = 1.0,
                 wallclock: Callable[[], float] = time.monotonic) -> None:
        if not rate > 0 or not math.isfinite(rate):
            raise ValueError(f"rate must be > 0, got {rate}")
        order = sorted(range(len(tlog.times)), key=tlog.times.__getitem__)
        t0 = tlog.times[order[0]] if order else 0.0
        self.path = tlog.path
        self.start_unix = t0
        self.times = [tlog.times[i] - t0 for i in order]
        self.messages = [tlog.messages[i] for i in order]
        self.duration = self.times[-1] if self.times else 0.0
        self.rate = float(rate)
        self.paused = False
        self.position = 0.0
        self.next = 0  # index of the next message to hand out
        self._wallclock = wallclock
        self._last_wall = wallclock()

    def clock(self) -> float:
        """The play position [log s] (the app's clock while replaying)."""
        return self.position

    def advance(self) -> list[tuple[float, Any]]:
        """Move the position on by the wall time since the last call (times the rate, unless
        paused; it stops at the end) and return the messages reached: (log time, message)."""
        now = self._wallclock()
        if not self.paused:
            self.position = min(self.duration, self.position + (now - self._last_wall) *
                                self.rate)
            if self.position >= self.duration:
                self.paused = True
        self._last_wall = now
        return self.take_until(self.position)

    def take_until(self, t: float) -> list[tuple[float, Any]]:
        out = []
        while self.next < len(self.times) and self.times[self.next] <= t:
            out.append((self.times[self.next], self.messages[self.next]))
            self.next += 1
        return out

    def seek(self, t: float) -> bool:
        """Go to ``t`` [log s] (clamped). Returns True when it went back: the caller rebuilds its
        model from the start and takes the messages up to the new position again."""
        t = min(max(0.0, t), self.duration)
        back = t < self.position
        self.position = t
        self._last_wall = self._wallclock()
        if back:
            self.next = 0
        if t >= self.duration:
            self.paused = True
        return back

    def toggle(self) -> None:
        """Pause or play (at the end, play starts again from the beginning)."""
        if self.paused and self.position >= self.duration:
            self.seek(0.0)
            self.paused = False
        else:
            self.paused = not self.paused
        self._last_wall = self._wallclock()

    def faster(self, up: bool) -> None:
        """The next rate of :data:`RATES` up or down."""
        k = min(range(len(RATES)), key=lambda i: abs(math.log(RATES[i] / self.rate)))
        k = min(len(RATES) - 1, k + 1) if up else max(0, k - 1)
        self.rate = RATES[k]
        self._last_wall = self._wallclock()

    def status(self) -> Text:
        """The replay bar's line."""
        t = Text()
        t.append(" REPLAY ", style="bold reverse")
        t.append(f" {self.path.name}  ")
        t.append("paused" if self.paused else "playing", style="bold")
        t.append(f" x{self.rate:g}  {fmt_time(self.position)} / {fmt_time(self.duration)} ")
        n = 20
        k = int(round(n * self.position / self.duration)) if self.duration > 0 else n
        t.append("[" + "=" * k + " " * (n - k) + "]")
        t.append("  commands disabled", style="bold yellow")
        t.append("  p pause, < > speed, b f 10 s, B F 60 s, J jump", style="dim")
        return t


class ReplayBar(Static):
    """One line: the replay's file, state, speed, position, and that commands are off."""


class JumpScreen(ModalScreen[str | None]):
    """Ask for a time to jump to (the text is parsed by :func:`parse_time`)."""

    BINDINGS = [Binding("escape", "dismiss(None)", "Cancel")]

    def __init__(self, now: float, duration: float) -> None:
        super().__init__()
        self.now = now
        self.duration = duration

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog"):
            yield Label(Text(f"Jump to (now {fmt_time(self.now)} of "
                             f"{fmt_time(self.duration)}): seconds, m:ss, +30, -30, 50%, end; "
                             "Enter jumps, Esc cancels", style="bold"))
            yield Input(placeholder="e.g. 2:30", id="jump-to")
            yield Label("", id="jump-status")

    def on_mount(self) -> None:
        self.query_one(Input).focus()

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        try:
            parse_time(event.value, self.now, self.duration)
        except ValueError as exc:
            self.query_one("#jump-status", Label).update(Text(str(exc), style="bold red"))
            return
        self.dismiss(event.value)
