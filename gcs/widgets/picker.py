"""Type-to-filter pickers: a long list that narrows as you type, for the label jump and every
other list an operator picks from.

:class:`PickerScreen` is a modal: an :class:`~textual.widgets.Input` on top, the matching options
below. Typing filters; up/down (and page up/down) move the highlight without leaving the input;
Enter picks the highlighted option (the best match unless you moved); Esc cancels. Matching is
case-insensitive and ranked: an exact match of the option's key first, then keys that start with
the text, then options whose text contains it (each group in the list's own order), so typing
``HHH`` and Enter picks the option keyed ``HHH`` even when ``HHHa`` or ``xHHH`` are listed first.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.screen import ModalScreen
from textual.widget import Widget
from textual.widgets import Input, Label, OptionList
from textual.widgets.option_list import Option


@dataclass(frozen=True)
class PickItem:
    """One option: ``value`` is returned when picked, ``key`` is what an exact or prefix match is
    tested on (e.g. a label), ``text`` is shown (and searched for substrings)."""

    value: Any
    key: str
    text: str | Text


def _plain(text: str | Text) -> str:
    return text.plain if isinstance(text, Text) else text


def rank(items: Sequence[PickItem], typed: str) -> list[PickItem]:
    """The items that match ``typed``, best first (see the module docstring); all of them, in
    order, for an empty text."""
    t = typed.strip().lower()
    if not t:
        return list(items)
    exact = [i for i in items if i.key.lower() == t]
    prefix = [i for i in items if i.key.lower().startswith(t) and i.key.lower() != t]
    seen = {id(i) for i in exact + prefix}
    inside = [i for i in items if id(i) not in seen and t in _plain(i.text).lower()]
    return exact + prefix + inside


class PickerScreen(ModalScreen[Any]):
    """Pick one of ``items`` by typing part of it; returns the picked item's ``value``."""

    BINDINGS = [
        Binding("escape", "dismiss(None)", "Cancel"),
        Binding("down", "move(1)", "Next", show=False),
        Binding("up", "move(-1)", "Previous", show=False),
        Binding("pagedown", "move(10)", "Page down", show=False),
        Binding("pageup", "move(-10)", "Page up", show=False),
    ]

    def __init__(self, title: str, items: Sequence[PickItem], placeholder: str = "type to filter",
                 header: Sequence[Widget] = ()) -> None:
        super().__init__()
        self.title_text = title
        self.items = list(items)
        self.placeholder = placeholder
        self.header = list(header)  # widgets shown above the list (legend, column names)
        self.shown: list[PickItem] = list(items)

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog", classes="picker"):
            yield Label(Text(self.title_text, style="bold"))
            yield Input(placeholder=self.placeholder, id="filter")
            yield Label("", id="filter-status")
            yield from self.header
            yield OptionList(id="choices")

    def on_mount(self) -> None:
        self._show(self.shown)
        self.query_one("#filter", Input).focus()

    def _options(self, items: Sequence[PickItem]) -> list[Option]:
        pos = {id(i): k for k, i in enumerate(self.items)}
        return [Option(i.text, id=str(pos[id(i)])) for i in items]

    def _show(self, items: list[PickItem]) -> None:
        self.shown = items
        ol = self.query_one("#choices", OptionList)
        ol.clear_options()
        ol.add_options(self._options(items))
        if items:
            ol.highlighted = 0
        status = self.query_one("#filter-status", Label)
        typed = self.query_one("#filter", Input).value.strip()
        if not typed:
            status.update(Text(f"{len(items)} entries; type to filter, up/down + Enter to pick, "
                               "Esc to cancel", style="dim"))
        elif items:
            status.update(Text(f"{len(items)} of {len(self.items)} match {typed!r}; Enter picks "
                               "the highlighted one", style="dim"))
        else:
            status.update(Text(f"nothing matches {typed!r}", style="bold red"))

    def on_input_changed(self, event: Input.Changed) -> None:
        event.stop()
        self._show(rank(self.items, event.value))

    def on_input_submitted(self, event: Input.Submitted) -> None:
        event.stop()
        ol = self.query_one("#choices", OptionList)
        if ol.highlighted is None or not self.shown:
            self.app.bell()
            return
        self.dismiss(self.shown[ol.highlighted].value)

    def action_move(self, step: int) -> None:
        ol = self.query_one("#choices", OptionList)
        if not self.shown:
            return
        k = 0 if ol.highlighted is None else ol.highlighted
        ol.highlighted = min(max(k + step, 0), len(self.shown) - 1)

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        event.stop()
        self.dismiss(self.items[int(event.option.id)].value)
