"""The repertoire browser: the 3-D archive as the paper's flattened slices, a cursor, the cell
under it, jump to a label and the intent query.

Layout (a terminal version of the paper's figure, which flattens exploration x localization into
a grid of slices that each show network): one row per exploration bin (high at the top), one
block per localization bin (left to right), and inside each block the network axis compressed
into a few characters (each shows the best fitness among the network bins it covers). Below it
the slice under the cursor at full network resolution, then the cell's descriptors, fitness,
label and genome. Fitness is shown by glyph (``.`` empty, ``-`` ``+`` ``*`` ``#`` by quartile of
the repertoire's fitness) and by colour, so it reads on a monochrome terminal too.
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

from repertoires.repertoire import Repertoire

from . import query as q

GLYPHS = "-+*#"
EMPTY = "."
COLOURS = ("blue", "cyan", "yellow", "red")
AXES = ("exploration", "network", "localization")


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
    ]

    cursor: reactive[tuple[int, int, int]] = reactive((0, 0, 0))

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

    def watch_cursor(self) -> None:
        self.refresh()

    def set_active(self, cells: set[int]) -> None:
        """Flat indices the swarm flies now (marked in the grid)."""
        if cells != self.active_cells:
            self.active_cells = set(cells)
            self.refresh()

    # ------------------------------------------------------------------ drawing
    def _cell_text(self, f: float, active: bool, cursor: bool) -> tuple[str, Style]:
        g = self.grid
        lv = g.level(f)
        ch = EMPTY if lv < 0 else GLYPHS[lv]
        st = Style(color=COLOURS[lv] if lv >= 0 else "grey35", bold=lv >= 2)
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
                    ch, st = self._cell_text(f, act, cur)
                    t.append(ch, style=st)
                t.append(" ")
            if side:
                t.append("  ")
                t.append_text(details[r] if r < len(details) else Text(""))
            t.append("\n")
        t.append(f"expl ^  slice e={ce} l={cl}, network 0..{dn - 1} (<- -> , .):\n", style="dim")
        chunk = max(10, width - 6)
        for start in range(0, dn, chunk):
            t.append(f"{start:>4}  ", style="dim")
            for n_ in range(start, min(dn, start + chunk)):
                flat = g.flat((ce, n_, cl))
                ch, st = self._cell_text(float(g.fitness[ce, n_, cl]), flat in self.active_cells,
                                         n_ == cn)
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
        out = [Text(f"cell {cell[0]},{cell[1]},{cell[2]}", style="bold"),
               Text(f"flat {flat}")]
        row = int(g.row[cell])
        if row < 0:
            out.append(Text("empty cell", style="dim"))
        else:
            e = rep.elites
            lab = str(e.label[row]) or "-"
            out.append(Text(f"label {lab}", style="bold"))
            out.append(Text(f"fitness {e.fitness[row]:.3f}"))
            for k, name in enumerate(("expl", "net ", "loc ")):
                sd = e.descriptor_std[row, k]
                sd_s = f"±{sd:.3f}" if math.isfinite(sd) else "±?"
                out.append(Text(f"{name} {e.descriptor[row, k]:.3f}{sd_s}"))
            out.append(Text(f"evals {int(e.n_evals[row])}"))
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


class LabelScreen(ModalScreen[int | None]):
    """Pick a label; returns its flat cell index."""

    BINDINGS = [Binding("escape", "dismiss(None)", "Cancel")]

    def __init__(self, rep: Repertoire) -> None:
        super().__init__()
        self.rep = rep

    def compose(self) -> ComposeResult:
        opts = []
        for lab, cell in self.rep.labels.items():
            el = self.rep.cell(cell)
            d = el.descriptor
            opts.append(Option(f"{lab:<8} cell {cell}  E {d[0]:.2f} N {d[1]:.2f} L {d[2]:.2f}  "
                               f"fit {el.fitness:.2f}", id=str(el.index)))
        with Vertical(id="dialog"):
            yield Label("Jump to label (enter, esc cancels)")
            yield OptionList(*opts, id="labels")

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        self.dismiss(int(event.option.id))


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
        e = self.rep.elites
        rows = q.run(parsed, e.descriptor, e.fitness, limit=20)
        status.update(f"{len(rows)} best match(es) for: {parsed.describe()}"
                      if len(rows) else f"no elite matches: {parsed.describe()}")
        for rank, r in enumerate(rows, 1):
            d = e.descriptor[r]
            lab = str(e.label[r])
            results.add_option(Option(
                f"{rank:>2}. cell {tuple(int(x) for x in e.cells[r])} {lab:<4} E {d[0]:.2f} "
                f"N {d[1]:.2f} L {d[2]:.2f} fit {e.fitness[r]:.2f}", id=str(int(e.index[r]))))
        if len(rows):
            results.highlighted = 0
        return [int(e.index[r]) for r in rows]

    def on_option_list_option_selected(self, event: OptionList.OptionSelected) -> None:
        self.dismiss(int(event.option.id))
