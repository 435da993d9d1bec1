"""The fleet table: one row per vehicle, updated cell by cell (never rebuilt)."""

from __future__ import annotations

from rich.text import Text
from textual.binding import Binding
from textual.message import Message
from textual.widgets import DataTable

from ..fleet import Fleet, VehicleState

#: (key, header, width) of each column; widths fit 80 columns with padding 0.
COLUMNS: tuple[tuple[str, str, int], ...] = (
    ("id", "  id", 5), ("mode", "mode", 8), ("arm", "arm", 4), ("bat", "bat", 5),
    ("gps", "gps", 5), ("pos", "pos x,y m", 10), ("spd", "m/s", 5), ("alt", "alt", 5),
    ("link", "loss/age", 9), ("prim", "prim", 7), ("ack", "ack", 11), ("health", "hlth", 4),
)
_STYLE = {"OK": "", "WARN": "bold yellow", "CRIT": "bold red", "LOST": "dim"}


def row_values(v: VehicleState, now: float, selected: bool,
               label_of: dict[int, str] | None = None) -> tuple[str, ...]:
    """The row's plain cell texts (monochrome-safe; colour is added by :func:`styled`)."""
    def num(x: float | None, fmt: str) -> str:
        return "-" if x is None else format(x, fmt)

    pos = "-" if v.x_m is None else f"{v.x_m:.0f},{v.y_m:.0f}"
    gps = "-" if v.gps_fix is None else {0: "no", 1: "no", 2: "2D", 3: "3D"}.get(
        v.gps_fix, "3D+")
    if v.satellites is not None and v.gps_fix is not None and v.gps_fix >= 2:
        gps = f"{gps}{min(v.satellites, 99)}"
    if v.active_cell is None:
        prim = "-" if v.onboard_last is None else "none"
    else:
        prim = (label_of or {}).get(v.active_cell) or str(v.active_cell)
    age = v.age(now)
    age_s = f"{age:.0f}s" if age >= 9.5 else f"{age:.1f}s"
    health, _ = v.health_reason(now)
    return (("*" if selected else " ") + f"{v.sysid:>3}", v.mode[:7], "ARM" if v.armed else "dis",
            num(v.battery_pct, "d") + ("%" if v.battery_pct is not None else ""), gps, pos,
            num(v.speed_mps, ".1f"),
            num(v.alt_m, ".1f" if v.alt_m is None or abs(v.alt_m) < 99.5 else ".0f"),
            f"{v.loss_pct:.0f}%/{age_s}", prim[:6],
            v.ack.text()[:10] if v.ack else "", health)


def styled(values: tuple[str, ...], v: VehicleState, now: float) -> list[Text]:
    """Rich texts of a row: stale/lost rows dimmed, health and ack coloured."""
    stale = v.age(now) > 3.0
    base = "dim" if stale else ""
    out = [Text(s, style=base) for s in values]
    out[0].stylize("bold reverse" if values[0].startswith("*") else base)
    health = values[-1]
    out[-1].stylize(_STYLE.get(health, ""))
    if v.ack is not None:
        out[10].stylize({"ok": "green", "pending": "yellow", "timeout": "bold red",
                         "rejected": "bold red"}.get(v.ack.state, ""))
    if v.armed and not stale:
        out[2].stylize("bold")
    return out


class FleetTable(DataTable):
    """A DataTable of vehicles keyed by sysid.

    Call :meth:`sync` on each refresh: it adds rows for new vehicles and updates only the cells
    that changed, so 250 rows stay smooth.
    """

    BINDINGS = [
        Binding("space", "toggle_select", "Select", tooltip="toggle the vehicle under the cursor"),
    ]

    class SelectionToggled(Message):
        """The operator toggled the selection of ``sysid``."""

        def __init__(self, sysid: int) -> None:
            super().__init__()
            self.sysid = sysid

    def __init__(self, **kw) -> None:
        super().__init__(cursor_type="row", zebra_stripes=False, cell_padding=0, **kw)
        self._cache: dict[int, tuple[str, ...]] = {}
        self._styles: dict[int, tuple] = {}

    def on_mount(self) -> None:
        for key, header, width in COLUMNS:
            self.add_column(header, key=key, width=width)

    def sync(self, fleet: Fleet, sysids: set[int] | list[int], now: float, selected: set[int],
             label_of: dict[int, str] | None = None) -> int:
        """Bring the rows of ``sysids`` up to date; returns the number of cells written."""
        written = 0
        added = False
        for s in sorted(sysids):
            v = fleet.get(s)
            if v is None:
                continue
            vals = row_values(v, now, s in selected, label_of)
            stale = v.age(now) > 3.0
            sig = (stale, v.ack.state if v.ack else None, v.armed)
            old = self._cache.get(s)
            if old is None:
                self.add_row(*styled(vals, v, now), key=str(s))
                added = True
                written += len(vals)
            elif old != vals or self._styles.get(s) != sig:
                cells = styled(vals, v, now)
                restyle = self._styles.get(s) != sig
                for (key, _h, _w), new, prev, cell in zip(COLUMNS, vals, old, cells):
                    if new != prev or restyle:
                        self.update_cell(str(s), key, cell)
                        written += 1
            self._cache[s] = vals
            self._styles[s] = sig
        if added:
            self.sort("id", key=lambda t: int(t.plain[1:]))
        return written

    def sysid_at_cursor(self) -> int | None:
        """The sysid of the row under the cursor."""
        if self.row_count == 0:
            return None
        try:
            key = self.coordinate_to_cell_key(self.cursor_coordinate).row_key
        except Exception:  # noqa: BLE001 - no valid cursor
            return None
        return int(key.value) if key.value is not None else None

    def action_toggle_select(self) -> None:
        s = self.sysid_at_cursor()
        if s is not None:
            self.post_message(self.SelectionToggled(s))
