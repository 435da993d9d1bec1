"""The report's figures (matplotlib, imported here only: the terminal UI never pays for it).

Each function takes a :class:`gcs.report.analysis.Flight` and returns a matplotlib Figure (or
None when there is nothing to draw); :func:`png` turns one into PNG bytes.
"""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np

from .analysis import AXES, Flight, SwarmSegment

_COLOURS = 20


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def png(fig: Any) -> bytes:
    """The figure as PNG bytes (and closed)."""
    plt = _plt()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()


def _colour(sysid: int) -> Any:
    plt = _plt()
    return plt.get_cmap("tab20")((sysid - 1) % _COLOURS)


def trajectories(f: Flight) -> Any:
    """Every vehicle's track (x east, y north [m]); o = first position, x = last; the area's
    border when the flight is in the repertoire's frame."""
    tracks = [v for v in f.tracks.values() if len(v.x)]
    if not tracks:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.5, 7))
    for v in sorted(tracks, key=lambda v: v.sysid):
        c = _colour(v.sysid)
        lw = 1.0 if len(tracks) <= 30 else 0.4
        ax.plot(v.x, v.y, "-", color=c, lw=lw, label=str(v.sysid) if len(tracks) <= 20 else None)
        ax.plot(v.x[0], v.y[0], "o", color=c, ms=4)
        ax.plot(v.x[-1], v.y[-1], "x", color=c, ms=5)
    if f.area is not None:
        w, h = f.area
        ax.plot([0, w, w, 0, 0], [0, 0, h, h, 0], "k--", lw=0.8, label="area")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]" + (" (area frame)" if f.frame == "area" else " (local)"))
    ax.set_ylabel("north [m]")
    ax.set_title(f"Trajectories of {len(tracks)} vehicles (o start, x end)")
    if len(tracks) <= 20:
        ax.legend(fontsize=7, ncol=2, loc="upper right", title="sysid")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def timeline(f: Flight) -> Any:
    """Per vehicle: the autopilot mode (upper bar, colour per mode), the primitive its node flew
    (lower bar: solid engaged, hatched selected only), silences (grey), failsafe events (red
    triangles); vertical lines: the commands sent, named at the top."""
    ids = sorted(f.tracks)
    if not ids:
        return None
    plt = _plt()
    from matplotlib.patches import Patch

    h = max(3.0, 0.28 * len(ids) + 1.8)
    fig, ax = plt.subplots(figsize=(11, min(h, 40)))
    modes = sorted({m for v in f.tracks.values() for _, m in v.modes})
    mcol = {m: plt.get_cmap("Set2")(i % 8) for i, m in enumerate(modes)}
    cells = sorted({sg.cell for v in f.tracks.values() for sg in v.segments
                    if sg.cell is not None})
    ccol = {c: plt.get_cmap("tab10")(i % 10) for i, c in enumerate(cells)}
    end = f.duration_s
    for row, s in enumerate(ids):
        v = f.tracks[s]
        y = len(ids) - 1 - row
        for k, (t, m) in enumerate(v.modes):
            t1 = v.modes[k + 1][0] if k + 1 < len(v.modes) else v.last
            ax.barh(y + 0.2, t1 - t, left=t, height=0.35, color=mcol[m], edgecolor="none")
        for sg in v.segments:
            if sg.cell is None:
                continue
            ax.barh(y - 0.2, max(sg.t1 - sg.t0, 0.5), left=sg.t0, height=0.35,
                    color=ccol[sg.cell] if sg.engaged else "white",
                    edgecolor=ccol[sg.cell], hatch=None if sg.engaged else "///", lw=0.5)
        for a, b in v.silences:
            ax.barh(y, b - a, left=a, height=0.8, color="0.6", alpha=0.5, edgecolor="none")
    rows = {s: len(ids) - 1 - i for i, s in enumerate(ids)}
    fs = [e for e in f.events if e.failsafe and e.sysid in rows]
    if fs:
        ax.plot([e.t for e in fs], [rows[e.sysid] + 0.45 for e in fs], "v", color="red",
                ms=6, label="failsafe / critical")
    for k, sw in enumerate(f.sweeps[:60]):
        ax.axvline(sw.t, color="k", lw=0.5, alpha=0.4)
        ax.text(sw.t, len(ids) - 0.4 + 0.6 * (k % 3), sw.name.lower(), fontsize=6,
                rotation=0, ha="left", va="bottom")
    ax.set_yticks(range(len(ids)))
    ax.set_yticklabels([str(s) for s in reversed(ids)], fontsize=7 if len(ids) <= 40 else 4)
    ax.set_ylim(-0.7, len(ids) + 1.6)
    ax.set_xlim(0, max(end, 1.0))
    ax.set_xlabel("log time [s]")
    ax.set_ylabel("vehicle")
    handles = [Patch(color=mcol[m], label=m) for m in modes[:12]]
    handles += [Patch(color=ccol[c], label=f"primitive {c}") for c in cells[:8]]
    handles.append(Patch(facecolor="white", edgecolor="k", hatch="///", label="selected, "
                         "not engaged"))
    handles.append(Patch(color="0.6", alpha=0.5, label="silent > 3 s"))
    ax.legend(handles=handles, fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title("Modes (upper bars), primitives (lower bars), commands (lines)")
    fig.tight_layout()
    return fig


def descriptors(seg: SwarmSegment, end_t: float | None) -> Any:
    """The segment's three descriptors over time against the predicted band."""
    if not len(seg.tau):
        return None
    plt = _plt()
    fig, axs = plt.subplots(1, 3, figsize=(12, 3.4), sharex=True)
    for k, ax in enumerate(axs):
        ax.plot(seg.tau, seg.series[:, k], "-", color="C0", lw=1.5, label="this flight")
        if seg.band is not None:
            lo, mid, hi = seg.band[k]
            ax.axhspan(lo, hi, color="C1", alpha=0.25, label="predicted band")
            ax.axhline(mid, color="C1", lw=1.0, ls="--", label="predicted mean")
        if seg.final is not None and end_t is not None:
            ax.plot([end_t], [seg.final[k]], "o", color="C3", ms=7,
                    label="final (scenario rules)")
        ax.set_title(AXES[k])
        ax.set_xlabel("time since engaged [s]")
        ax.set_ylim(0, max(1.0, float(np.nanmax(seg.series[:, k])) if
                               np.isfinite(seg.series[:, k]).any() else 1.0) * 1.05)
        ax.grid(alpha=0.3)
    axs[0].legend(fontsize=7, loc="lower right")
    name = f"{seg.label} " if seg.label else ""
    fig.suptitle(f"primitive {name}#{seg.cell}, {len(seg.vehicles)} vehicles", fontsize=10)
    fig.tight_layout()
    return fig


def link_loss(f: Flight) -> Any:
    """Link loss [%] per vehicle over time (windows of 10 s), from the autopilots' sequence
    numbers; white where nothing was heard."""
    ids = [s for s in sorted(f.tracks) if len(f.tracks[s].loss_t)]
    if not ids:
        return None
    plt = _plt()
    from .analysis import LOSS_WINDOW_S

    n_w = int(math.ceil(f.duration_s / LOSS_WINDOW_S)) + 1
    grid = np.full((len(ids), n_w), np.nan)
    for r, s in enumerate(ids):
        v = f.tracks[s]
        for t, p in zip(v.loss_t, v.loss_pct):
            k = min(n_w - 1, int(round(t / LOSS_WINDOW_S)) - 1)
            grid[r, max(k, 0)] = p
    fig, ax = plt.subplots(figsize=(11, max(2.5, 0.22 * len(ids) + 1.2)))
    im = ax.imshow(grid, aspect="auto", cmap="Reds", vmin=0, vmax=max(20.0, np.nanmax(grid)
                                                                       if np.isfinite(grid).any()
                                                                       else 20.0),
                   extent=(0, n_w * LOSS_WINDOW_S, len(ids) - 0.5, -0.5), interpolation="none")
    ax.set_yticks(range(len(ids)))
    ax.set_yticklabels([str(s) for s in ids], fontsize=7 if len(ids) <= 40 else 4)
    ax.set_xlabel("log time [s]")
    ax.set_ylabel("vehicle")
    fig.colorbar(im, ax=ax, label="packets lost [%]")
    ax.set_title("Link loss per vehicle (autopilot packets, 10 s windows)")
    fig.tight_layout()
    return fig
