"""The trace figure of one simulation, like the paper's Figure 6: agent paths, links between
agents closer than the comm radius, coverage shading per cell, emitter predictions, the emitter."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mfbase.atomic import atomic_write
from sim.trace import Trace


def draw_trace(ax: Any, trace: Trace, title: str = "", *, compact: bool = False,
               last_s: float | None = None) -> None:
    """Draw ``trace`` into a matplotlib Axes.

    Args:
        trace: the simulation (see :class:`sim.trace.Trace`).
        title: axes title. compact: small markers, no axis ticks and no legend (for grids of
            traces). last_s: draw only the paths of the last ``last_s`` seconds (default all).
    """
    from matplotlib import colormaps
    from matplotlib.collections import LineCollection

    pos = trace.positions
    T, n, _ = pos.shape
    w, h = trace.area_m
    start = 0 if last_s is None else max(0, T - int(round(last_s / trace.dt_s)))
    s = 0.5 if compact else 1.0  # marker / line scale
    counts = trace.counts[-1].astype(float)
    cs = trace.cell_size_m
    ax.imshow(counts.T, origin="lower", extent=(0, counts.shape[0] * cs, 0, counts.shape[1] * cs),
              cmap="Greys", alpha=0.55, vmin=0, vmax=max(1.0, counts.max()))
    colours = colormaps["tab10"]
    for a in range(n):
        ax.plot(pos[start:, a, 0], pos[start:, a, 1], lw=0.8 * s, color=colours(a % 10),
                alpha=0.85)
        ax.plot(pos[-1, a, 0], pos[-1, a, 1], "o", ms=5 * s, color=colours(a % 10), mec="k",
                mew=0.5 * s)
    final = pos[-1]
    d = np.linalg.norm(final[:, None, :] - final[None, :, :], axis=2)
    segs = [(final[i], final[j]) for i in range(n) for j in range(i + 1, n)
            if d[i, j] < trace.comm_radius_m]
    if segs:
        ax.add_collection(LineCollection(segs, colors="tab:blue", linewidths=1.2 * s, alpha=0.7,
                                         label=f"links < {trace.comm_radius_m:g} m"))
    window = min(T, int(round(100.0 / trace.dt_s)))
    pr = trace.predictions[-window:].reshape(-1, 2)
    ax.plot(pr[:, 0], pr[:, 1], ".", ms=2.5 * s, color="tab:red", alpha=0.4 if not compact
            else 0.3, label="emitter predictions (last 100 s)")
    ax.plot(*trace.emitter, marker="*", ms=16 * s + (1 if compact else 0), color="gold",
            mec="k", ls="none", label="emitter")
    ax.set_xlim(0, w)
    ax.set_ylim(0, h)
    ax.set_aspect("equal")
    if compact:
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_title(title, fontsize=7)
        return
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    e, net, loc = trace.descriptors
    ax.set_title(title or f"exploration {e:.2f}  network {net:.2f}  localization {loc:.2f}",
                 fontsize=10)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.8)


def plot_trace(trace: Trace, path: str | Path, *, title: str = "", last_s: float | None = None,
               dpi: int = 130) -> None:
    """Draw ``trace`` to ``path`` (PNG), atomically (see :func:`draw_trace`)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 6.4), layout="tight")
    draw_trace(fig.add_subplot(), trace, title, last_s=last_s)
    atomic_write(path, lambda f: fig.savefig(f, dpi=dpi, format="png"))
