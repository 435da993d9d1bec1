"""The fleet board: every vehicle as one character, for fleets larger than the table can show.

With 250 vehicles an 80 x 24 terminal shows about a tenth of the table; the board shows all of
them at once, in sysid order, rows of up to 60 in groups of ten, each row labelled with its first
sysid. The character carries the health bucket without colour (``o`` OK and armed, ``.`` OK on
the ground, ``w`` WARN, ``C`` CRIT, ``-`` LOST); colour repeats it; selected vehicles are in
reverse video. Clicking a vehicle posts :class:`FleetBoard.Picked` (the app moves the table's
cursor there).
"""

from __future__ import annotations

from rich.style import Style
from rich.text import Text
from textual import events
from textual.message import Message
from textual.widget import Widget

from ..fleet import Fleet

GROUP = 10
LABEL_W = 5
GLYPH = {"OK": "o", "WARN": "w", "CRIT": "C", "LOST": "-"}
_STYLE = {"OK": Style(color="green"), "WARN": Style(color="yellow", bold=True),
          "CRIT": Style(color="red", bold=True), "LOST": Style(dim=True)}
LEGEND = "o ok  . ok, disarmed  w warn  C crit  - lost  (reverse: selected)"


def per_row(width: int) -> int:
    """Vehicles per board row at ``width`` columns (whole groups of ten, at least one)."""
    return max(1, (width - LABEL_W + 1) // (GROUP + 1)) * GROUP


def board_height(n: int, width: int) -> int:
    """Lines the board needs for ``n`` vehicles at ``width`` columns (rows + the legend)."""
    return -(-n // per_row(width)) + 1 if n else 0


Cell = tuple[int, str, bool, bool]  # (sysid, health bucket, armed, selected)


def render_board(cells: list[Cell], width: int) -> Text:
    """The board's text at ``width`` columns: one line per row of vehicles, then the legend."""
    w = max(width, LABEL_W + GROUP)
    k = per_row(w)
    t = Text(no_wrap=True, overflow="crop")
    for start in range(0, len(cells), k):
        row = cells[start:start + k]
        t.append(f"{row[0][0]:>4} ", style="dim")
        for j, (_s, bucket, armed, sel) in enumerate(row):
            if j and j % GROUP == 0:
                t.append(" ")
            ch = GLYPH[bucket] if bucket != "OK" or armed else "."
            st = _STYLE[bucket] + (Style(reverse=True) if sel else Style())
            t.append(ch, style=st)
        t.append("\n")
    t.append(LEGEND[:w], style="dim")
    return t


def board_sysid_at(cells: list[Cell], width: int, x: int, y: int) -> int | None:
    """The sysid :func:`render_board` draws at column ``x``, line ``y`` (None: a row label, a
    gap between groups, the legend or nothing)."""
    k = per_row(max(width, LABEL_W + GROUP))
    col = x - LABEL_W
    if col < 0 or (col + 1) % (GROUP + 1) == 0:
        return None
    j = col - col // (GROUP + 1)
    i = y * k + j
    if j >= k or not 0 <= i < len(cells):
        return None
    return cells[i][0]


class FleetBoard(Widget):
    """Feed it with :meth:`update_data`; it redraws on the next refresh."""

    class Picked(Message):
        """The operator clicked vehicle ``sysid`` on the board."""

        def __init__(self, sysid: int) -> None:
            super().__init__()
            self.sysid = sysid

    def __init__(self, **kw) -> None:
        super().__init__(**kw)
        self.cells: list[Cell] = []

    def update_data(self, fleet: Fleet, now: float, selected: set[int]) -> None:
        cells = [(s, v.health(now), v.armed, s in selected)
                 for s, v in sorted(fleet.vehicles.items())]
        if cells != self.cells:
            self.cells = cells
            self.refresh()

    def render(self) -> Text:
        return render_board(self.cells, self.size.width)

    def sysid_at(self, x: int, y: int) -> int | None:
        """The sysid drawn at column ``x``, line ``y`` (None: a label, a gap or nothing)."""
        return board_sysid_at(self.cells, self.size.width, x, y)

    def on_click(self, event: events.Click) -> None:
        s = self.sysid_at(event.x, event.y)
        if s is not None:
            self.post_message(self.Picked(s))
