"""The fleet table: one row per vehicle, updated cell by cell (never rebuilt)."""

from __future__ import annotations

from rich.text import Text
from textual.binding import Binding
from textual.message import Message
from textual.widgets import DataTable, Input

from ..fleet import Fleet, VehicleState

#: (key, header, width) of each column; widths fit 80 columns with padding 0.
COLUMNS: tuple[tuple[str, str, int], ...] = (
    ("id", "  id", 5), ("mode", "mode", 8), ("arm", "arm", 4), ("bat", "bat", 5),
    ("gps", "gps", 5), ("pos", "pos x,y m", 10), ("spd", "m/s", 5), ("alt", "alt", 5),
    ("link", "loss/age", 9), ("prim", "prim", 7), ("ack", "ack", 11), ("health", "hlth", 4),
)
#: The columns of the compact table (beside the map on a narrow terminal: the map shows where).
COMPACT_KEYS = ("id", "mode", "arm", "bat", "alt", "prim", "ack", "health")
#: Width [columns] of the full and the compact table, scrollbar included.
FULL_WIDTH = sum(w for _k, _h, w in COLUMNS) + 1
COMPACT_WIDTH = sum(w for k, _h, w in COLUMNS if k in COMPACT_KEYS) + 1
_STYLE = {"OK": "", "WARN": "bold yellow", "CRIT": "bold red", "LOST": "dim"}


def parse_filter(text: str) -> list[tuple[int, int] | str]:
    """The fleet filter's terms: ``17`` or ``10-20`` (sysid ranges) and words (lower case)."""
    terms: list[tuple[int, int] | str] = []
    for tok in text.replace(",", " ").lower().split():
        a, sep, b = tok.partition("-")
        if a.isdigit() and (not sep or b.isdigit()):
            terms.append((int(a), int(b) if sep else int(a)))
        else:
            terms.append(tok)
    return terms


def row_matches(sysid: int, values: tuple[str, ...], terms: list[tuple[int, int] | str]) -> bool:
    """True if the row matches every term: a sysid range contains ``sysid``, a word is in one
    of the row's cell texts (case-insensitive: ``crit``, ``offbrd``, ``no ack``, a label)."""
    text = " ".join(values[1:]).lower()
    for term in terms:
        if isinstance(term, tuple):
            if not term[0] <= sysid <= term[1]:
                return False
        elif term not in text:
            return False
    return True


def row_values(v: VehicleState, now: float, selected: bool,
               label_of: dict[int, str] | None = None,
               repertoire_id: int | None = None) -> tuple[str, ...]:
    """The row's plain cell texts (monochrome-safe; colour is added by :func:`styled`).
    ``repertoire_id``: the ground station's; a node that carries another reads ``other`` in
    the prim column (its cell index names another file's controller)."""
    def num(x: float | None, fmt: str) -> str:
        return "-" if x is None else format(x, fmt)

    pos = "-" if v.x_m is None else f"{v.x_m:.0f},{v.y_m:.0f}"
    gps = "-" if v.gps_fix is None else {0: "no", 1: "no", 2: "2D", 3: "3D"}.get(
        v.gps_fix, "3D+")
    if v.satellites is not None and v.gps_fix is not None and v.gps_fix >= 2:
        gps = f"{gps}{min(v.satellites, 99)}"
    if v.active_cell is None:
        prim = "-" if v.onboard_last is None else "none"
    elif v.carries_other_repertoire(repertoire_id):
        prim = "other"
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
        Binding("slash", "filter", "Filter", key_display="/",
                tooltip="filter the table as you type: 17, 10-20, crit, offbrd, no ack, HHH"),
    ]

    class FilterRequested(Message):
        """The operator wants to type a filter (``/``)."""

    class SelectionToggled(Message):
        """The operator toggled the selection of ``sysid``."""

        def __init__(self, sysid: int) -> None:
            super().__init__()
            self.sysid = sysid

    def __init__(self, **kw) -> None:
        super().__init__(cursor_type="row", zebra_stripes=False, cell_padding=0, **kw)
        self._cache: dict[int, tuple[str, ...]] = {}
        self._styles: dict[int, tuple] = {}
        self.compact = False
        self.filter_text = ""
        self._terms: list[tuple[int, int] | str] = []
        self.hidden = 0  # vehicles the filter hides (as of the last sync)
        self._hidden: set[int] = set()
        self._columns = COLUMNS

    def on_mount(self) -> None:
        self._add_columns()

    def _add_columns(self) -> None:
        self._columns = tuple(c for c in COLUMNS if not self.compact or c[0] in COMPACT_KEYS)
        for key, header, width in self._columns:
            self.add_column(header, key=key, width=width)

    def _reset(self) -> None:
        """Drop every row (and the caches); the next :meth:`sync` of every vehicle rebuilds."""
        self.clear(columns=False)
        self._cache.clear()
        self._styles.clear()
        self._hidden.clear()
        self.hidden = 0

    def set_compact(self, compact: bool) -> bool:
        """Show only :data:`COMPACT_KEYS` (True) or every column. Returns True if it changed (then
        sync every vehicle)."""
        if compact == self.compact:
            return False
        self.compact = compact
        self.clear(columns=True)
        self._reset()
        self._add_columns()
        return True

    def set_filter(self, text: str) -> bool:
        """Show only the rows matching ``text`` (:func:`row_matches`; empty: all). Returns True if
        it changed (then sync every vehicle)."""
        if text.strip() == self.filter_text:
            return False
        self.filter_text = text.strip()
        self._terms = parse_filter(self.filter_text)
        self._reset()
        return True

    def action_filter(self) -> None:
        self.post_message(self.FilterRequested())

    def sync(self, fleet: Fleet, sysids: set[int] | list[int], now: float, selected: set[int],
             label_of: dict[int, str] | None = None, repertoire_id: int | None = None) -> int:
        """Bring the rows of ``sysids`` up to date (``label_of``, ``repertoire_id``: the ground
        station's repertoire, see :func:`row_values`); returns the number of cells written."""
        written = 0
        added = False
        idx = [k for k, c in enumerate(COLUMNS) if c in self._columns]
        for s in sorted(sysids):
            v = fleet.get(s)
            if v is None:
                continue
            vals = row_values(v, now, s in selected, label_of, repertoire_id)
            if self._terms and not row_matches(s, vals, self._terms):
                if s in self._cache:
                    self.remove_row(str(s))
                    del self._cache[s]
                    self._styles.pop(s, None)
                self._hidden.add(s)
                continue
            self._hidden.discard(s)
            stale = v.age(now) > 3.0
            sig = (stale, v.ack.state if v.ack else None, v.armed)
            old = self._cache.get(s)
            if old is None:
                cells = styled(vals, v, now)
                self.add_row(*(cells[k] for k in idx), key=str(s))
                added = True
                written += len(idx)
            elif old != vals or self._styles.get(s) != sig:
                cells = styled(vals, v, now)
                restyle = self._styles.get(s) != sig
                for k in idx:
                    if vals[k] != old[k] or restyle:
                        self.update_cell(str(s), COLUMNS[k][0], cells[k])
                        written += 1
            self._cache[s] = vals
            self._styles[s] = sig
        self.hidden = len(self._hidden)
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


class FleetFilter(Input):
    """The fleet table's filter line (``/``): filters as you type, Enter keeps the filter and
    goes back to the table, Esc clears it."""

    BINDINGS = [Binding("escape", "clear_filter", "Clear filter", show=False)]

    class Cleared(Message):
        """Esc: the operator dropped the filter."""

    def action_clear_filter(self) -> None:
        self.value = ""
        self.post_message(self.Cleared())
