"""Small panels: the health bar, the live-vs-predicted descriptor sparklines, the status line."""

from __future__ import annotations

from collections.abc import Collection, Sequence

from rich.text import Text
from textual.app import ComposeResult
from textual.containers import Horizontal, Vertical
from textual.widgets import Label, Sparkline, Static

from ..fleet import BUCKETS
from ..live import Band

_BUCKET_STYLE = {"OK": "bold green", "WARN": "bold yellow", "CRIT": "bold red", "LOST": "dim"}


def health_text(counts: dict[str, int], selection: str, extra: str = "",
                alarm: str = "") -> Text:
    """``OK 8  WARN 1  CRIT 0  LOST 1 | sel all (10) | extra`` (bucket names spelled out, so it
    reads without colour); an ``alarm`` comes first, in reverse video."""
    t = Text()
    if alarm:
        t.append(f" {alarm} ", style="bold reverse")
        t.append(" ")
    for b in BUCKETS[::-1]:
        n = counts.get(b, 0)
        t.append(f"{b} {n}", style=_BUCKET_STYLE[b] if n else "dim")
        t.append("  ")
    t.append(f"| sel {selection}", style="bold")
    if extra:
        t.append(f" | {extra}")
    return t


class HealthBar(Static):
    """One line: health buckets, the selection and link figures."""


class StatusLine(Static):
    """One line: the latest command sweep and notices."""


class DescriptorRow(Horizontal):
    """One descriptor: name, sparkline of the live values, the latest value vs the prediction."""

    def __init__(self, name: str, **kw) -> None:
        super().__init__(**kw)
        self.descriptor = name

    def compose(self) -> ComposeResult:
        yield Label(f"{self.descriptor[:5]:<6}", classes="dname")
        yield Sparkline([], summary_function=max, classes="dspark")
        yield Label("", classes="dvalue")

    def show(self, values: Sequence[float], predicted: Band | None, *,
             growing: bool = False, final: float | None = None) -> None:
        """The live series and, if a primitive is active, its band: ``0.55 in | .25-.47 mean
        .36`` (the latest live value; ``lo`` / ``in`` / ``hi``: it against the single-flight
        band q10-q90; ``!``: a band wider than a third of the axis). ``final``: the flight's
        descriptor, once its end snapshot is taken: it is shown and judged instead of the live
        value. Before that the verdict is pending, ``..`` (:meth:`Band.where`), except for a
        ``growing`` value (exploration) already above the band."""
        spark = self.query_one(Sparkline)
        spark.data = list(values)
        last = values[-1] if len(values) else None
        if final is not None:
            last = final
        live = f"{last:.2f}" if last is not None else " -- "
        if predicted is None:
            text = Text(f" {live}    | rep  --")
        else:
            where = predicted.where(last, pending=final is None, growing=growing)
            text = Text(f" {live} ")
            text.append(f"{where or '  '}", style="bold yellow" if where in ("lo", "hi") else "")
            text.append(" | ")
            text.append(predicted.text(), style="bold yellow" if predicted.wide else
                        "" if predicted.predicted else "dim")
        self.query_one(".dvalue", Label).update(text)


class DescriptorPanel(Vertical):
    """What you picked vs what you get: three DescriptorRows and a title."""

    def compose(self) -> ComposeResult:
        yield Label("", id="dtitle")
        for name in ("exploration", "network", "localization"):
            yield DescriptorRow(name, id=f"d-{name}")

    def show(self, title: str, series: dict[str, Sequence[float]],
             predicted: dict[str, Band] | None, *, growing: Collection[str] = (),
             final: dict[str, float] | None = None) -> None:
        """``growing``: the descriptors that only grow during a flight (exploration);
        ``final``: the flight's descriptors once its end snapshot is taken, None before (see
        :meth:`DescriptorRow.show`)."""
        self.query_one("#dtitle", Label).update(title)
        for name in ("exploration", "network", "localization"):
            self.query_one(f"#d-{name}", DescriptorRow).show(
                series.get(name, []), predicted.get(name) if predicted else None,
                growing=name in growing, final=final.get(name) if final else None)
