"""The swarm map: the area drawn with unicode braille (2 x 4 dots per character).

Layers, bottom to top: coverage shading per cell (background tint by visit count), the area
border, comm links between vehicles closer than the comm radius, trails, emitter predictions
(``x``) and the vehicles (a character from their sysid: ``1``-``9``, then ``a``-``z``,
``A``-``Z``, cycling; selected ones in reverse video; stale ones dimmed). Zoom and pan with keys.
The view maps one braille dot to ``scale`` metres in both axes (terminal cells are about twice as
tall as wide, braille dots are about square).
"""

from __future__ import annotations

import time

import numpy as np
from rich.segment import Segment
from rich.style import Style
from textual.binding import Binding
from textual.reactive import reactive
from textual.strip import Strip
from textual.widget import Widget

from ..fleet import Fleet

_BITS = np.array([[0x01, 0x08], [0x02, 0x10], [0x04, 0x20], [0x40, 0x80]])  # [row][col]
_GLYPH_TABLE = np.array([" "] + [chr(0x2800 + i) for i in range(1, 256)])
TRAIL_POINTS = 60
GLYPHS = "123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ"
_PALETTE = ("cyan", "green", "yellow", "magenta", "bright_blue", "bright_red", "white",
            "bright_green")
_SHADE = ("#101418", "#14202a", "#18303c", "#1c404e", "#205060", "#246072")


def glyph(sysid: int) -> str:
    """The map character of a vehicle."""
    return GLYPHS[(sysid - 1) % len(GLYPHS)]


class SwarmMap(Widget, can_focus=True):
    """The map. Feed it with :meth:`update_data`; it redraws at most on the app's refresh."""

    BINDINGS = [
        Binding("plus,equals_sign", "zoom(0.7)", "Zoom in", key_display="+"),
        Binding("minus", "zoom(1.43)", "Zoom out", key_display="-"),
        Binding("left,h", "pan(-1, 0)", "Pan", show=False),
        Binding("right,l", "pan(1, 0)", "Pan", show=False),
        Binding("up,k", "pan(0, 1)", "Pan", show=False),
        Binding("down,j", "pan(0, -1)", "Pan", show=False),
        Binding("0", "reset_view", "Fit"),
        Binding("t", "toggle('trails')", "Trails"),
        Binding("c", "toggle('links')", "Links"),
    ]

    trails: reactive[bool] = reactive(True)
    links: reactive[bool] = reactive(True)

    def __init__(self, width_m: float = 1000.0, height_m: float = 1000.0,
                 cell_size_m: float = 100.0, comm_radius_m: float = 200.0, **kw) -> None:
        super().__init__(**kw)
        self.width_m = width_m
        self.height_m = height_m
        self.cell_size_m = cell_size_m
        self.comm_radius_m = comm_radius_m
        self.center = (width_m / 2, height_m / 2)
        self.zoom = 1.0
        self.fleet: Fleet | None = None
        self.selected: set[int] = set()
        self.counts: np.ndarray | None = None
        self.predictions: list[tuple[float, float]] = []
        self.now = 0.0
        self._strips: list[Strip] = []
        self.draw_ms: list[float] = []  # wall time of each full redraw [ms]
        self._drawn_size: tuple[int, int] = (0, 0)

    # ------------------------------------------------------------------ data / actions
    def update_data(self, fleet: Fleet, now: float, selected: set[int], counts: np.ndarray | None,
                    predictions: list[tuple[float, float]]) -> None:
        self.fleet = fleet
        self.now = now
        self.selected = selected
        self.counts = counts
        self.predictions = predictions
        if self.display and self.size.width > 0:
            self._strips = []
            self.refresh()

    def action_zoom(self, factor: float) -> None:
        self.zoom = min(8.0, max(0.05, self.zoom * factor))
        self._strips = []
        self.refresh()

    def action_pan(self, dx: int, dy: int) -> None:
        step = self._scale() * max(self.size.width, 8) * 2 / 6
        self.center = (self.center[0] + dx * step, self.center[1] + dy * step)
        self._strips = []
        self.refresh()

    def action_reset_view(self) -> None:
        self.center = (self.width_m / 2, self.height_m / 2)
        self.zoom = 1.0
        self._strips = []
        self.refresh()

    def action_toggle(self, what: str) -> None:
        setattr(self, what, not getattr(self, what))
        self._strips = []
        self.refresh()

    # ------------------------------------------------------------------ geometry
    def _scale(self) -> float:
        """Metres per braille dot at this zoom (the whole area fits at zoom 1)."""
        w, h = max(self.size.width, 1), max(self.size.height - 1, 1)
        fit = max((self.width_m * 1.04) / (2 * w), (self.height_m * 1.04) / (4 * h))
        return fit * self.zoom

    def _to_dot(self, x: float, y: float, s: float, w: int, h: int) -> tuple[float, float]:
        """Area (x east, y north) [m] -> (column, row) in dots."""
        return (w * 1.0 + (x - self.center[0]) / s, h * 2.0 - (y - self.center[1]) / s)

    # ------------------------------------------------------------------ drawing
    def _segments(self, a: np.ndarray, b: np.ndarray, k: int, dots: np.ndarray,
                  kind: np.ndarray) -> None:
        """Plot segments a[i] -> b[i] (dot coordinates, (K, 2)) with layer ``k`` (vectorised)."""
        if len(a) == 0:
            return
        h, w = dots.shape
        d = b - a
        n = np.minimum(np.ceil(np.abs(d).max(axis=1)).astype(np.int64) + 1, 16 * (w + h))
        total = int(n.sum())
        seg = np.repeat(np.arange(len(a)), n)
        start = np.cumsum(n) - n
        f = (np.arange(total) - start[seg]) / np.maximum(n[seg] - 1, 1)
        px = np.floor(a[seg, 0] + d[seg, 0] * f).astype(np.int64)
        py = np.floor(a[seg, 1] + d[seg, 1] * f).astype(np.int64)
        ok = (px >= 0) & (px < 2 * w) & (py >= 0) & (py < 4 * h)
        px, py = px[ok], py[ok]
        r, c = py // 4, px // 2
        np.bitwise_or.at(dots, (r, c), _BITS[py % 4, px % 2])
        np.maximum.at(kind, (r, c), k)

    def _draw(self) -> list[Strip]:
        w, hh = self.size.width, self.size.height
        h = max(hh - 1, 1)  # last line: legend
        if w <= 0 or hh <= 0:
            return []
        s = self._scale()
        cx0, cy0 = self.center

        def to_dots(p: np.ndarray) -> np.ndarray:
            p = np.asarray(p, dtype=float).reshape(-1, 2)
            return np.column_stack([w + (p[:, 0] - cx0) / s, 2.0 * h - (p[:, 1] - cy0) / s])

        dots = np.zeros((h, w), dtype=np.int32)
        kind = np.zeros((h, w), dtype=np.int32)  # 1 border, 2 link, 3 trail
        chars: dict[tuple[int, int], tuple[str, Style]] = {}
        corners = to_dots(np.array([(0, 0), (self.width_m, 0), (self.width_m, self.height_m),
                                    (0, self.height_m)]))
        self._segments(corners, np.roll(corners, -1, axis=0), 1, dots, kind)
        fleet = self.fleet
        vehicles = []
        if fleet is not None:
            vehicles = sorted((v for v in fleet.vehicles.values() if v.x_m is not None),
                              key=lambda v: v.sysid)
        if self.trails and vehicles:
            keep = TRAIL_POINTS if len(vehicles) <= 50 else TRAIL_POINTS // 3
            a_list, b_list = [], []
            for v in vehicles:
                pts = list(v.trail)[-keep:]
                if len(pts) >= 2:
                    d = to_dots(np.array(pts))
                    a_list.append(d[:-1])
                    b_list.append(d[1:])
            if a_list:
                self._segments(np.concatenate(a_list), np.concatenate(b_list), 3, dots, kind)
        if self.links and len(vehicles) > 1:
            p = np.array([(v.x_m, v.y_m) for v in vehicles])
            d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
            ii, jj = np.nonzero(np.triu(d < self.comm_radius_m, 1))
            pd = to_dots(p)
            self._segments(pd[ii], pd[jj], 2, dots, kind)
        for ex, ey in self.predictions:
            (cx, cy), = to_dots(np.array([(ex, ey)]))
            r, c = int(cy) // 4, int(cx) // 2
            if 0 <= r < h and 0 <= c < w:
                chars[(r, c)] = ("x", Style(color="bright_magenta", bold=True))
        for v in vehicles:
            (cx, cy), = to_dots(np.array([(v.x_m, v.y_m)]))
            r, c = int(cy) // 4, int(cx) // 2
            if 0 <= r < h and 0 <= c < w:
                stale = v.age(self.now) > 3.0
                st = Style(color=_PALETTE[(v.sysid - 1) % len(_PALETTE)], bold=not stale,
                           dim=stale, reverse=v.sysid in self.selected)
                chars[(r, c)] = (glyph(v.sysid), st)
        # coverage shading: background level per character (-1 outside the area)
        bg = np.full((h, w), -1, dtype=np.int64)
        counts = self.counts
        # area coordinates of each character's centre (the inverse of to_dots: the view's
        # centre is at dot (w, 2h))
        xs = cx0 + (np.arange(w) * 2 + 1 - w) * s
        ys = cy0 + (2 * h - np.arange(h) * 4 - 2) * s
        inside = ((ys >= 0) & (ys <= self.height_m))[:, None] & \
            ((xs >= 0) & (xs <= self.width_m))[None, :]
        if counts is not None and counts.size and counts.max() > 0:
            ci = np.clip(np.floor(xs / self.cell_size_m).astype(int), 0, counts.shape[0] - 1)
            cj = np.clip(np.floor(ys / self.cell_size_m).astype(int), 0, counts.shape[1] - 1)
            level = counts[ci[None, :], cj[:, None]].astype(float)
            top = max(float(counts.max()), 1.0)
            lv = np.where(level > 0, 1 + np.floor(level / top * (len(_SHADE) - 2)), 0)
            bg = np.where(inside, lv, -1).astype(np.int64)
        glyphs = _GLYPH_TABLE[dots]
        style_id = np.where(dots > 0, kind, 0) * 16 + (bg + 1)
        strips: list[Strip] = []
        for r in range(h):
            row_chars = glyphs[r].tolist()
            row_style = style_id[r].tolist()
            segs: list[Segment] = []
            run_start = 0
            for c in range(1, w + 1):
                if c == w or row_style[c] != row_style[run_start] or (r, c) in chars or (
                        r, c - 1) in chars:
                    key = row_style[run_start]
                    if (r, run_start) in chars and c - run_start == 1:
                        ch, st = chars[(r, run_start)]
                        b = key % 16 - 1
                        segs.append(Segment(ch, st + self._shade[b] if b >= 0 else st))
                    else:
                        segs.append(Segment("".join(row_chars[run_start:c]), self._style(key)))
                    run_start = c
            strips.append(Strip(segs, w))
        legend = (f" {s * 2:.0f} m/char  zoom {1 / self.zoom:.1f}x  r={self.comm_radius_m:.0f} m"
                  f"  x=emitter est.  +/- zoom, arrows pan, 0 fit, t trails, c links")
        strips.append(Strip([Segment(legend[:w].ljust(w), Style(dim=True))], w))
        return strips

    _shade = [Style(bgcolor=c) for c in _SHADE]
    _layer = {0: Style(), 1: Style(color="grey50"), 2: Style(color="blue"),
              3: Style(color="grey42")}

    def _style(self, key: int) -> Style:
        b = key % 16 - 1
        st = self._layer[key // 16]
        return st + self._shade[b] if b >= 0 else st

    def render_line(self, y: int) -> Strip:
        size = (self.size.width, self.size.height)
        if not self._strips or self._drawn_size != size:
            self._drawn_size = size
            t0 = time.perf_counter()
            self._strips = self._draw()
            self.draw_ms.append((time.perf_counter() - t0) * 1000.0)
            del self.draw_ms[:-1000]
        if 0 <= y < len(self._strips):
            return self._strips[y]
        return Strip.blank(self.size.width)

    def on_resize(self) -> None:
        self._strips = []

