"""How the fleet view uses the terminal: :func:`fleet_layout` decides from the terminal's size
and the number of vehicles whether the map goes beside the table, whether the table is compact
and whether the board is shown. Pure (no widgets), so that it is tested without an app. Private:
import the names from :mod:`gcs.app`.
"""

from __future__ import annotations

from dataclasses import dataclass

from .widgets.fleet_table import COMPACT_WIDTH, FULL_WIDTH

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
