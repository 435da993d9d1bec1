"""The repertoire browser: the 3-D archive as the paper's flattened slices, a cursor, the cell
under it, jump to a label and the intent query.

Layout (a terminal version of the paper's figure, which flattens exploration x localization into
a grid of slices that each show network): one row per exploration bin (high at the top), one
block per localization bin (left to right), and inside each block the network axis compressed
into a few characters (each shows the best fitness among the network bins it covers). Below it
the slice under the cursor at full network resolution, then the cell's descriptors, fitness,
label and genome. Fitness is shown by glyph (``.`` empty, ``-`` ``+`` ``*`` ``#`` by quartile of
the repertoire's fitness) and by colour, so it reads on a monochrome terminal too; ``b`` switches
the glyphs to the single-flight bands (``!`` an elite whose band is wide on some axis, ``o`` one
whose bands are all narrower than a third of the axis; a compressed block of network bins shows
``!`` if at least half of its elites are wide; the slice below it shows every elite).

What an elite does is shown as what **one flight** of it is expected to do: with a prediction
block in the file (``mfswarm repertoire predict``), per descriptor the prediction mean and the
single-flight band q10-q90 (``E .35 .22-.48``), with ``!`` (and colour) where the band spans more
than a third of the axis (one flight may land almost anywhere on it), and the stored evolution
means below as ``filed``. Without predictions the stored means and their std are shown and the
view says "no predictions". The label list and the query results show the same.
"""

from __future__ import annotations

import math

import numpy as np
from rich.style import Style
from rich.text import Text
from textual.app import ComposeResult
from textual.binding import Binding
from textual.containers import Vertical
from textual.message import Message
from textual.reactive import reactive
from textual.screen import ModalScreen
from textual.widget import Widget
from textual.widgets import Input, Label, OptionList
from textual.widgets.option_list import Option

from repertoires.repertoire import Elite, Repertoire

from . import query as q
from .live import compact
from .widgets.picker import PickerScreen, PickItem

GLYPHS = "-+*#"
EMPTY = "."
COLOURS = ("blue", "cyan", "yellow", "red")
AXES = ("exploration", "network", "localization")


AXIS_LETTERS = "ENL"
WIDE_STYLE = Style(color="yellow", bold=True)


def axis_band(el: Elite, k: int) -> Text:
    """Descriptor ``k`` of an elite as one flight is expected to give it: ``.35 .22-.48`` (the
    prediction mean and band q10-q90, then ``!`` and the wide style if the band spans more than
    a third of the axis, else a space), or ``0.35`` (the stored mean) without a prediction."""
    p = el.prediction
    if p is None:
        return Text(f"{el.descriptor[k]:.2f}")
    wide = bool(p.wide[k])
    return Text(f"{compact(p.mean[k]):<3} {compact(p.q10[k])}-{compact(p.q90[k])}"
                + ("!" if wide else " "), style=WIDE_STYLE if wide else "")


def option_text(prefix: str, el: Elite) -> Text:
    """One line of the label list and the query results, under :func:`option_header`: prefix,
    then :func:`axis_band` per descriptor, then fitness."""
    t = Text(prefix)
    for k in range(3):
        t.append_text(axis_band(el, k))
        t.append(" " if el.prediction is not None else "  ")
    t.append(f"{el.fitness:.2f}")
    return t


def option_header(prefix: str, predicted: bool) -> str:
    """The column names above :func:`option_text` lines."""
    if predicted:
        return prefix + "".join(f"{n:<4} q10-q90  " for n in ("expl", "net", "loc")) + "fit"
    return prefix + "expl  net   loc   fit (filed means)"


def legend(rep: Repertoire) -> str:
    """What the numbers of the lists are."""
    if rep.predictions is None:
        return "filed evolution means: no predictions in this file"
    return "one flight: mean and q10-q90; ! = band wider than 1/3 of the axis"


class RepertoireGrid:
    """Dense per-cell arrays of a repertoire (fitness NaN where empty) and fitness levels."""

    def __init__(self, rep: Repertoire) -> None:
        self.rep = rep
        self.dims = tuple(int(d) for d in rep.dims)
        e = rep.elites
        self.fitness = np.full(self.dims, np.nan)
        self.row = np.full(self.dims, -1, dtype=np.int64)
        if len(e):
            c = e.cells
            self.fitness[c[:, 0], c[:, 1], c[:, 2]] = e.fitness
            self.row[c[:, 0], c[:, 1], c[:, 2]] = np.arange(len(e))
            self.quartiles = np.quantile(e.fitness, [0.25, 0.5, 0.75])
        else:
            self.quartiles = np.array([0.0, 0.0, 0.0])
        self.label_of = {int(e.index[i]): str(e.label[i]) for i in range(len(e)) if e.label[i]}
        #: True where the elite's single-flight band is wide on some axis (None: no predictions)
        self.wide: np.ndarray | None = None
        if rep.wide_bands is not None:
            self.wide = np.zeros(self.dims, dtype=bool)
            if len(e):
                c = e.cells
                self.wide[c[:, 0], c[:, 1], c[:, 2]] = rep.wide_bands.any(axis=1)

    def level(self, f: float) -> int:
        """0..3 fitness quartile; -1 for empty (NaN)."""
        if not math.isfinite(f):
            return -1
        return int(np.searchsorted(self.quartiles, f, side="right"))

    def flat(self, cell: tuple[int, int, int]) -> int:
        return int(np.ravel_multi_index(cell, self.dims))


class RepertoireView(Widget, can_focus=True):
    """The browser (one widget; the app handles the messages it posts)."""

    BINDINGS = [
        Binding("left", "move(1, -1)", "Net-", show=False),
        Binding("right", "move(1, 1)", "Net+", show=False),
        Binding("comma", "move(1, -10)", "Net-10", show=False),
        Binding("full_stop", "move(1, 10)", "Net+10", show=False),
        Binding("up", "move(0, 1)", "Expl+", show=False),
        Binding("down", "move(0, -1)", "Expl-", show=False),
        Binding("left_square_bracket", "move(2, -1)", "Loc-", show=False),
        Binding("right_square_bracket", "move(2, 1)", "Loc+", show=False),
        Binding("n", "next_elite(1)", "Next elite"),
        Binding("N", "next_elite(-1)", "Prev elite", show=False),
        Binding("g", "jump_label", "Label"),
        Binding("slash", "query", "Query", key_display="/"),
        Binding("enter", "choose", "Fly it"),
        Binding("b", "toggle_bands", "Bands"),
    ]

    cursor: reactive[tuple[int, int, int]] = reactive((0, 0, 0))
    #: Grid glyphs show the single-flight bands (``!`` wide, ``o`` narrow) instead of fitness.
    show_bands: reactive[bool] = reactive(False)

    class Chosen(Message):
        """The operator chose the elite at ``flat_index`` to fly."""

        def __init__(self, flat_index: int) -> None:
            super().__init__()
            self.flat_index = flat_index

    class Notice(Message):
        def __init__(self, text: str, severity: str = "information") -> None:
            super().__init__()
            self.text = text
            self.severity = severity

    def __init__(self, rep: Repertoire | None, notice: str = "", **kw) -> None:
        super().__init__(**kw)
        self.rep = rep
        self.notice = notice
        self.grid = RepertoireGrid(rep) if rep is not None else None
        self.active_cells: set[int] = set()
        if rep is not None and len(rep):
            best = int(np.argmax(rep.elites.fitness))
            self.set_reactive(RepertoireView.cursor, tuple(int(x) for x in rep.elites.cells[best]))

    # ------------------------------------------------------------------ actions
    def action_move(self, axis: int, step: int) -> None:
        if self.grid is None:
            return
        c = list(self.cursor)
        c[axis] = min(max(c[axis] + step, 0), self.grid.dims[axis] - 1)
        self.cursor = tuple(c)

    def action_next_elite(self, direction: int) -> None:
        """Move to the next (or previous) filled cell in flat-index order."""
        if self.grid is None or not len(self.rep):
            return
        idx = self.rep.elites.index
        here = self.grid.flat(self.cursor)
        k = np.searchsorted(idx, here, side="right" if direction > 0 else "left")
        k = k % len(idx) if direction > 0 else (k - 1) % len(idx)
        self.jump(int(idx[k]))

    def jump(self, flat_index: int) -> None:
        if self.grid is None:
            return
        self.cursor = tuple(int(x) for x in np.unravel_index(flat_index, self.grid.dims))

    def action_choose(self) -> None:
        if self.grid is None:
            self.post_message(self.Notice("no repertoire loaded", "error"))
            return
        if self.grid.row[self.cursor] < 0:
            self.post_message(self.Notice(f"cell {self.cursor} is empty: no primitive there "
                                          "(n = next filled cell)", "warning"))
            return
        self.post_message(self.Chosen(self.grid.flat(self.cursor)))

    def action_jump_label(self) -> None:
        if self.rep is None:
            return
        labels = self.rep.labels
        if not labels:
            self.post_message(self.Notice("this repertoire has no labels", "warning"))
            return

        def done(flat: int | None) -> None:
            if flat is not None:
                self.jump(flat)

        self.app.push_screen(LabelScreen(self.rep), done)

    def action_query(self) -> None:
        if self.rep is None:
            return

        def done(flat: int | None) -> None:
            if flat is not None:
                self.jump(flat)

        self.app.push_screen(QueryScreen(self.rep), done)

    def action_toggle_bands(self) -> None:
        """Grid glyphs: fitness quartiles <-> single-flight bands (needs predictions)."""
        if self.grid is None:
            return
        if self.grid.wide is None:
            self.post_message(self.Notice("no predictions in this repertoire: no bands to show "
                                          "(add them with 'mfswarm repertoire predict')",
                                          "warning"))
            return
        self.show_bands = not self.show_bands

    def watch_cursor(self) -> None:
        self.refresh()

    def watch_show_bands(self) -> None:
        self.refresh()

    def set_active(self, cells: set[int]) -> None:
        """Flat indices the swarm flies now (marked in the grid)."""
        if cells != self.active_cells:
            self.active_cells = set(cells)
            self.refresh()

    # ------------------------------------------------------------------ drawing
    def _cell_text(self, f: float, active: bool, cursor: bool,
                   wide: bool = False) -> tuple[str, Style]:
        g = self.grid
        lv = g.level(f)
        ch = EMPTY if lv < 0 else GLYPHS[lv]
        st = Style(color=COLOURS[lv] if lv >= 0 else "grey35", bold=lv >= 2)
        if self.show_bands and lv >= 0:
            ch, st = ("!", WIDE_STYLE) if wide else ("o", Style(color="green"))
        if active:
            ch = "@"
            st = Style(color="bright_green", bold=True)
        if cursor:
            st = st + Style(reverse=True)
        return ch, st

    def render(self) -> Text:
        if self.grid is None:
            return Text(self.notice or "No repertoire loaded.", style="bold red")
        g = self.grid
        de, dn, dl = g.dims
        width = max(self.size.width, 40)
        ce, cn, cl = self.cursor
        detail_w = 20
        side = width >= 3 + dl * 5 + detail_w
        avail = width - 3 - (detail_w if side else 0)
        w = max(1, min(dn, avail // dl - 1))
        t = Text()
        head = "   " + "".join(f"{k:<{w + 1}}"[: w + 1] for k in range(dl))
        t.append(head[: width - (detail_w if side else 0)], style="dim")
        details = self._details() if side else []
        if side:
            t.append(" " * max(0, avail + 3 - len(head)) + "loc ->", style="dim")
        t.append("\n")
        edges = np.linspace(0, dn, w + 1).astype(int)
        active_cells = {tuple(int(x) for x in np.unravel_index(a, g.dims))
                        for a in self.active_cells if 0 <= a < g.fitness.size}
        for r, ie in enumerate(range(de - 1, -1, -1)):
            t.append(f"{ie:>2} ", style="bold" if ie == ce else "dim")
            for il in range(dl):
                for j in range(w):
                    a, b = edges[j], max(edges[j + 1], edges[j] + 1)
                    block = g.fitness[ie, a:b, il]
                    f = float(np.nanmax(block)) if np.isfinite(block).any() else math.nan
                    act = any(c[0] == ie and c[2] == il and a <= c[1] < b for c in active_cells)
                    cur = ie == ce and il == cl and a <= cn < b
                    wide = False
                    if self.show_bands:  # a block is wide if most of its elites are
                        filled = np.isfinite(block)
                        wide = 2 * int(g.wide[ie, a:b, il][filled].sum()) >= max(1, filled.sum())
                    ch, st = self._cell_text(f, act, cur, wide)
                    t.append(ch, style=st)
                t.append(" ")
            if side:
                t.append("  ")
                t.append_text(details[r] if r < len(details) else Text(""))
            t.append("\n")
        glyphs = ("b:fit !=wide o=narrow" if self.show_bands
                  else "b: bands" if g.wide is not None else "")
        t.append(f"expl ^  slice e={ce} l={cl}, network 0..{dn - 1} (<- -> , .) {glyphs}"[:width]
                 + "\n", style="dim")
        chunk = max(10, width - 6)
        for start in range(0, dn, chunk):
            t.append(f"{start:>4}  ", style="dim")
            for n_ in range(start, min(dn, start + chunk)):
                flat = g.flat((ce, n_, cl))
                ch, st = self._cell_text(float(g.fitness[ce, n_, cl]), flat in self.active_cells,
                                         n_ == cn,
                                         self.show_bands and bool(g.wide[ce, n_, cl]))
                t.append(ch, style=st)
            t.append("\n")
        if not side:
            for line in self._details():
                t.append_text(line)
                t.append("\n")
        t.append_text(self._genome(width))
        return t

    def _details(self) -> list[Text]:
        g = self.grid
        rep = self.rep
        cell = self.cursor
        flat = g.flat(cell)
        out = [Text(f"cell {cell[0]},{cell[1]},{cell[2]}", style="bold")]
        row = int(g.row[cell])
        if row < 0:
            out.append(Text(f"flat {flat}"))
            out.append(Text("empty cell", style="dim"))
        else:
            el = rep.flat(flat)
            out.append(Text(f"flat {flat} fit {el.fitness:.3f}"))
            out.append(Text(f"label {el.label or '-'}", style="bold"))
            p = el.prediction
            if p is not None:
                out.append(Text(f"1 flight q10-q90 {'!' if p.wide.any() else ''}",
                                style=WIDE_STYLE if p.wide.any() else "dim"))
                out += [Text(f"{a} ").append_text(axis_band(el, k))
                        for k, a in enumerate(AXIS_LETTERS)]
                out.append(Text("filed " + " ".join(compact(x) for x in el.descriptor),
                                style="dim"))
            else:
                for k, a in enumerate(AXIS_LETTERS):
                    sd = el.descriptor_std[k]
                    sd_s = f"±{sd:.3f}" if math.isfinite(sd) else "±?"
                    out.append(Text(f"{a} {el.descriptor[k]:.3f}{sd_s}"))
                out.append(Text(f"filed, {el.n_evals} evals"))
                out.append(Text("no predictions", style="bold yellow"))
        out.append(Text(f"{len(rep)} elites {100 * rep.coverage:.0f}%", style="dim"))
        out.append(Text(f"id 0x{rep.repertoire_id:06x}", style="dim"))
        if self.notice:
            out.append(Text(self.notice[:20], style="bold yellow"))
        return out

    def _genome(self, width: int) -> Text:
        g = self.grid
        row = int(g.row[self.cursor])
        t = Text()
        if row < 0:
            t.append("genome: - (empty cell; n = next elite, g = label, / = query)", style="dim")
            return t
        gen = self.rep.elites.genome[row]
        fmt = {"k": "{:+5.2f}", "t": "{:+5.2f}", "c": "{:5.0f}", "s": "{:5.1f}"}
        for i, name in enumerate("ktcs"):
            vals = " ".join(fmt[name].format(x) for x in gen[8 * i: 8 * i + 8])
            t.append(f"{name if name != 's' else 'σ'} {vals}"[:width], style="")
            if i < 3:
                t.append("\n")
        return t


class LabelScreen(PickerScreen):
    """Pick a label, filtered as you type (``HHH`` + Enter picks HHH); returns its flat cell
    index (int) or None."""

    def __init__(self, rep: Repertoire) -> None:
        items = []
        for lab, cell in rep.labels.items():
            el = rep.cell(cell)
            items.append(PickItem(int(el.index), lab,
                                  option_text(f"{lab:<5}{','.join(map(str, cell)):<10}", el)))
        super().__init__("Jump to label: type to filter, Enter jumps, Esc cancels", items,
                         placeholder="label, e.g. HHH",
                         header=[Label(legend(rep), classes="legend"),
                                 Label(option_header(f"{'':5}{'cell':<10}",
                                                     rep.predictions is not None),
                                       classes="header")])
        self.rep = rep


QUERY_PREFIX = f"{'':4}{'cell':<10}{'':4}"


class QueryScreen(ModalScreen[int | None]):
    """Type an intent query; the ranked matches appear below; pick one."""

    BINDINGS = [Binding("escape", "dismiss(None)", "Cancel")]

    def __init__(self, rep: Repertoire, text: str = "") -> None:
        super().__init__()
        self.rep = rep
        self.text = text

    def compose(self) -> ComposeResult:
        with Vertical(id="dialog"):
            yield Label("Query, e.g. network >= 0.7, most exploration (enter: run, then "
                        "up/down + enter: pick; esc: cancel)")
            yield Input(value=self.text, placeholder="network >= 0.7, most exploration",
                        id="query")
            yield Label("", id="query-status")
            yield Label(legend(self.rep), classes="legend")
            yield Label(option_header(QUERY_PREFIX, self.rep.predictions is not None),
                        classes="header")
            yield OptionList(id="results")

    def on_input_submitted(self, event: Input.Submitted) -> None:
        if self.run_query(event.value):
            self.query_one("#results", OptionList).focus()

    def run_query(self, text: str) -> list[int]:
        status = self.query_one("#query-status", Label)
        results = self.query_one("#results", OptionList)
        results.clear_options()
        try:
            parsed = q.parse(text)
        except q.QueryError as exc:
            status.update(Text(str(exc), style="bold red"))
            return []
        rep = self.rep
        e = rep.elites
        p = rep.predictions
        try:
            rows = q.run(parsed, rep.expected_descriptors, e.fitness, limit=20,
                         q10=None if p is None else p.q10, q90=None if p is None else p.q90)
        except q.QueryError as exc:
            status.update(Text(str(exc), style="bold red"))
            return []
        status.update(f"{len(rows)} best match(es) for: {parsed.describe()}"
                      if len(rows) else f"no elite matches: {parsed.describe()}")
        for rank, r in enumerate(rows, 1):
            el = rep.flat(int(e.index[r]))
            results.add_option(Option(
                option_text(f"{rank:>2}. {','.join(map(str, el.cell)):<10}{el.label:<4}", el),
                id=str(el.index)))
        if len(rows):
            results.highlighted = 0
        return [int(e.index[r]) for r in rows]

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        self.dismiss(int(event.option.id))
