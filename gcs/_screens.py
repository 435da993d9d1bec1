"""The ground station's modal dialogs: the help screen (every key, generated from the bindings)
and its content (:func:`help_sections`), and the yes/no confirmation. Private: import them from
:mod:`gcs.app`.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical, VerticalScroll
from textual.screen import ModalScreen
from textual.widgets import Input, Label, Static

from .repertoire_view import RepertoireView
from .widgets.fleet_table import FleetTable
from .widgets.swarm_map import SwarmMap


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


def help_sections(app_bindings: list[Binding],
                  extra: list[tuple[str, str]]) -> list[tuple[str, list[tuple[str, str]]]]:
    """Every key binding, by where it applies: the app's ``app_bindings`` (and ``extra`` rows) and
    those of the fleet table, the map and the repertoire browser."""
    def rows(bindings: Iterable[Any]) -> list[tuple[str, str]]:
        out = []
        for b in bindings:
            if isinstance(b, tuple):
                b = Binding(*b)
            out.append((b.key_display or _key_name(b.key),
                        b.tooltip or b.description or b.action))
        return out

    everywhere = [b for b in app_bindings if not b.action.startswith("replay_")]
    replay = [b for b in app_bindings if b.action.startswith("replay_")]
    return [
        ("Everywhere", rows(everywhere) + extra),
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
