"""The report as one self-contained HTML page (figures inline as base64 PNG, no external
resources), from a :class:`gcs.report.analysis.Flight` and the figures' PNG bytes."""

from __future__ import annotations

import base64
import datetime as dt
import html
import math
from collections import Counter
from collections.abc import Iterable, Sequence

import numpy as np

from ..fleet import ONBOARD_COMPID
from .analysis import AXES, Flight, lost_vehicles

#: STATUSTEXT rows shown (the rest are counted).
MAX_EVENTS = 400
_SEVERITY = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG")

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222;
       line-height: 1.4; padding: 0 1em; }
h1 { font-size: 1.5em; } h2 { border-bottom: 1px solid #ccc; padding-bottom: .2em; }
table { border-collapse: collapse; margin: .6em 0 1.2em; font-size: .9em; }
th, td { border: 1px solid #ddd; padding: .2em .5em; text-align: left; vertical-align: top; }
th { background: #f3f3f3; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
.warn { background: #fff4ce; border-left: 4px solid #e0a800; padding: .4em .8em; }
.bad { color: #b00020; font-weight: bold; } .ok { color: #1b7f3a; }
img { max-width: 100%; border: 1px solid #eee; }
.small { color: #666; font-size: .85em; }
"""


def _e(x: object) -> str:
    return html.escape(str(x))


def _table(head: Sequence[str], rows: Iterable[Sequence[object]], num: set[int] | None = None,
           raw: bool = False) -> str:
    num = num or set()
    out = ["<table><tr>" + "".join(f"<th>{_e(h)}</th>" for h in head) + "</tr>"]
    for r in rows:
        cells = []
        for k, c in enumerate(r):
            cls = ' class="num"' if k in num else ""
            cells.append(f"<td{cls}>{c if raw else _e(c)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _img(name: str, figures: dict[str, bytes], alt: str) -> str:
    data = figures.get(name)
    if data is None:
        return f'<p class="small">({_e(alt)}: nothing to draw)</p>'
    b64 = base64.b64encode(data).decode("ascii")
    return (f'<p><img alt="{_e(alt)}" src="data:image/png;base64,{b64}"><br>'
            f'<span class="small">also {_e(name)}</span></p>')


def _fmt(x: float, f: str = ".2f") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, f)


def _ids(xs: Iterable[int], limit: int = 12) -> str:
    xs = sorted(xs)
    return ",".join(map(str, xs[:limit])) + (f" ... ({len(xs)})" if len(xs) > limit else "")


def render(f: Flight, figures: dict[str, bytes], end_t: float | None,
           repertoire_text: str) -> str:
    """The page's HTML."""
    start = dt.datetime.fromtimestamp(f.start_unix, dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC")
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>mfswarm flight report: "
             f"{_e(f.source.name)}</title><style>{_CSS}</style></head><body>",
             f"<h1>Flight report: {_e(f.source.name)}</h1>"]
    autopilots = Counter(v.autopilot for v in f.tracks.values())
    lost = lost_vehicles(f)
    fs = [e for e in f.events if e.failsafe]
    summary = [
        ("log", f"{f.source} ({f.n_messages} packets)"),
        ("start", start), ("duration", f"{f.duration_s:.1f} s of log time"),
        ("vehicles", f"{len(f.tracks)} ({', '.join(f'{n} {k}' for k, n in autopilots.items())})"),
        ("ground stations (sysid)", _ids(f.ground)),
        ("repertoire", repertoire_text),
        ("primitives flown by the swarm", str(len(f.swarm_segments))),
        ("commands sent", f"{len(f.sweeps)} sweeps"),
        ("failsafe / critical events", str(len(fs))),
        ("vehicles silent > 10 s at some point", _ids(lost) if lost else "none"),
    ]
    parts.append(_table(("", ""), summary))
    for w in f.warnings:
        parts.append(f'<p class="warn">log: {_e(w)}</p>')
    for n in f.notes:
        parts.append(f'<p class="warn">{_e(n)}</p>')

    parts.append("<h2>Trajectories</h2>")
    parts.append(_img("trajectories.png", figures, "trajectories"))

    parts.append("<h2>Timeline: modes, primitives, commands</h2>")
    parts.append(_img("timeline.png", figures, "timeline"))

    parts.append("<h2>Primitives flown and their descriptors</h2>")
    if not f.swarm_segments:
        parts.append("<p>No primitive was flown by the swarm (no onboard node was engaged on "
                     "the same primitive as at least half of the vehicles).</p>")
    for k, seg in enumerate(f.swarm_segments):
        name = f"{seg.label} " if seg.label else ""
        parts.append(f"<h3>{k + 1}. primitive {_e(name)}#{seg.cell}: "
                     f"{seg.t0:.0f}-{seg.t1:.0f} s, {len(seg.vehicles)} vehicles "
                     f"({_e(_ids(seg.vehicles))})</h3>")
        if seg.note:
            parts.append(f'<p class="warn">{_e(seg.note)}</p>')
        if seg.band is not None:
            parts.append(f"<p class='small'>predicted band: {_e(seg.band_kind)}</p>")
            rows = []
            for a in range(3):
                lo, mid, hi = seg.band[a]
                last = seg.series[-1, a] if len(seg.series) else math.nan
                fin = seg.final[a] if seg.final is not None else math.nan
                verdict = ""
                if math.isfinite(fin):
                    verdict = ("<span class='ok'>inside</span>" if lo <= fin <= hi else
                               "<span class='bad'>outside</span>")
                rows.append((AXES[a], _fmt(mid), f"{_fmt(lo)} - {_fmt(hi)}", _fmt(last),
                             _fmt(fin), verdict))
            parts.append(_table(("descriptor", "predicted", "band", "at the last sample",
                                 f"final (at {end_t:.0f} s)" if end_t else "final", ""),
                                [tuple(_e(c) if i < 5 else c for i, c in enumerate(r))
                                 for r in rows], num={1, 3, 4}, raw=True))
        parts.append(_img(f"descriptors-{k + 1}.png", figures, f"descriptors of segment {k + 1}"))

    parts.append("<h2>Commands and acknowledgements</h2>")
    if not f.sweeps:
        parts.append("<p>No command was sent in this log.</p>")
    else:
        rows = []
        for sw in f.sweeps:
            c = sw.counts()
            lat = [r.latency_s for r in sw.targets.values() if math.isfinite(r.latency_s)]
            noack = [s for s, r in sw.targets.items() if not r.result or
                     r.result == "IN_PROGRESS"]
            bad = [s for s, r in sw.targets.items() if r.result and r.result not in
                   ("ACCEPTED", "IN_PROGRESS")]
            ok = c.get("ACCEPTED", 0)
            cls = "ok" if ok == len(sw.targets) else "bad"
            rows.append((f"{sw.t:.1f}", _e(sw.name), "onboard" if sw.compid == ONBOARD_COMPID else
                         f"comp {sw.compid}", f"{sw.source}", str(len(sw.targets)),
                         f"<span class='{cls}'>{ok}/{len(sw.targets)}</span>",
                         _e(", ".join(f"{k} {n}" for k, n in sorted(c.items())
                                      if k != "ACCEPTED")),
                         _e(_ids(noack)) if noack else "",
                         _e(_ids(bad)) if bad else "",
                         _fmt(float(np.median(lat)) if lat else math.nan, ".3f"),
                         _fmt(max(lat) if lat else math.nan, ".3f"),
                         str(max((r.attempts for r in sw.targets.values()), default=0))))
        parts.append(_table(("t [s]", "command", "to", "from sysid", "targets", "accepted",
                             "other results", "no ack", "refused", "median latency [s]",
                             "max latency [s]", "max sends"), rows,
                            num={0, 4, 9, 10, 11}, raw=True))
    if f.audit:
        done = [e for e in f.audit if e.get("event") == "done"]
        parts.append(f"<p class='small'>audit log: {len(f.audit)} events, {len(done)} sweeps "
                     "completed</p>")
        if done:
            t0 = f.start_unix
            parts.append(_table(("t [s]", "command", "accepted", "rejected", "no ack",
                                 "duration [s]"),
                                [(f"{e.get('t', t0) - t0:.1f}", e.get("name", ""),
                                  _ids(e.get("accepted", [])), _ids(e.get("rejected", [])),
                                  _ids(e.get("no_ack", [])), _fmt(e.get("duration_s",
                                                                        math.nan), ".2f"))
                                 for e in done], num={0, 5}))

    parts.append("<h2>Failsafes and STATUSTEXT</h2>")
    if fs:
        parts.append(_table(("t [s]", "sysid", "comp", "severity", "text"),
                            [(f"{e.t:.1f}", e.sysid, e.compid, _SEVERITY[min(e.severity, 7)],
                              e.text) for e in fs[:MAX_EVENTS]], num={0}))
    else:
        parts.append("<p class='ok'>No failsafe or critical event.</p>")
    texts = Counter((e.severity, e.text) for e in f.events)
    parts.append(f"<p class='small'>{len(f.events)} STATUSTEXT messages; the distinct ones, "
                 "most frequent first:</p>")
    parts.append(_table(("count", "severity", "text", "first at [s]", "from"),
                        [(n, _SEVERITY[min(sev, 7)], text,
                          f"{min(e.t for e in f.events if e.text == text):.1f}",
                          _ids({e.sysid for e in f.events if e.text == text}, 8))
                         for (sev, text), n in texts.most_common(MAX_EVENTS)], num={0, 3}))

    parts.append("<h2>Link</h2>")
    parts.append(_img("link.png", figures, "link loss"))
    rows = []
    for s in sorted(f.tracks):
        v = f.tracks[s]
        longest = max((b - a for a, b in v.silences), default=0.0)
        rows.append((s, v.autopilot, f"{v.first:.1f}", f"{v.last:.1f}", v.rx, v.lost,
                     _fmt(v.loss_total_pct, ".1f"),
                     _fmt(float(np.max(v.loss_pct)) if len(v.loss_pct) else math.nan, ".0f"),
                     len(v.silences), f"{longest:.1f}"))
    parts.append(_table(("sysid", "autopilot", "first heard [s]", "last heard [s]",
                         "packets", "lost", "loss [%]", "worst 10 s [%]", "silences > 3 s",
                         "longest silence [s]"), rows, num=set(range(2, 10))))
    kinds = ", ".join(f"{k} {n}" for k, n in f.types.most_common())
    parts.append(f"<p class='small'>Message types: {_e(kinds)}. Written by mfswarm report.</p>")
    parts.append("</body></html>")
    return "\n".join(parts)
