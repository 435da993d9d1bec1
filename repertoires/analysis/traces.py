"""Trace plots of the paper's 16 kinds of boundary primitives in one figure (``analyze traces``).

Each primitive is flown once (panel ``i`` flies emitter case ``i mod (number of emitters)``,
seed ``--seed``) for the scenario's duration; the panel shows paths, links at the end, the
coverage counts, the last 100 s of emitter predictions and the emitter, as
:func:`repertoires.trace_plot.plot_trace` does for one trace. ``traces.csv`` lists per primitive
its cell, the run's descriptors, the mean path length per agent [m] and the fraction of cells
visited.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from repertoires.analysis.budgets import Budget
from repertoires.analysis.io import new_figure, save_figure, write_csv, write_json
from repertoires.analysis.primitives import select
from repertoires.repertoire import Repertoire
from repertoires.trace_plot import draw_trace
from sim.trace import Trace, simulate_trace


def path_length_m(trace: Trace) -> float:
    """Mean distance flown per agent over the trace [m]."""
    step = np.linalg.norm(np.diff(trace.positions, axis=0), axis=2)
    return float(step.sum(axis=0).mean())


def run_traces(rep: Repertoire, out: Path, budget: Budget, *, seed: int = 0,
               labels: list[str] | None = None, dpi: int = 100) -> dict[str, Any]:
    """Fly each selected primitive once and draw them all in ``traces.png`` (4 columns, ``dpi``).

    Returns the summary (also written to ``summary.json``).
    """
    out.mkdir(parents=True, exist_ok=True)
    chosen = select(rep, labels)
    scn = rep.scenario
    rows = []
    traces = []
    for i, (lab, el) in enumerate(chosen):
        tr = simulate_trace(el.genome, scn, seed=seed, emitter_index=i % len(scn.emitters))
        traces.append(tr)
        visited = float((tr.counts[-1] > 0).mean())
        rows.append([lab, *el.cell, *map(float, tr.descriptors), path_length_m(tr), visited,
                     *map(float, el.descriptor)])
    ncol = 4
    nrow = -(-len(chosen) // ncol)
    fig = new_figure((2.2 * ncol, 2.35 * nrow))
    axes = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False)).ravel()
    for ax, (lab, _el), tr, r in zip(axes, chosen, traces, rows, strict=False):
        draw_trace(ax, tr, f"{lab}  e {r[4]:.2f} n {r[5]:.2f} l {r[6]:.2f}", compact=True)
    for ax in axes[len(chosen):]:
        ax.set_visible(False)
    fig.suptitle(f"{scn.name}: boundary primitives, one run each (seed {seed}); paths, links "
                 "at the end, coverage, last 100 s of predictions, emitter *", fontsize=8)
    save_figure(fig, out / "traces.png", dpi=dpi)
    header = ["label", "i_exploration", "i_network", "i_localization", "exploration",
              "network", "localization", "path_length_m", "cells_visited_fraction",
              "stored_exploration", "stored_network", "stored_localization"]
    write_csv(out / "traces.csv", header, rows)
    summary = {"analysis": "traces", "budget": budget.name, "seed": seed,
               "scenario": scn.name, "labels": [c[0] for c in chosen],
               "path_length_m": {r[0]: r[7] for r in rows},
               "files": ["traces.png", "traces.csv"]}
    write_json(out / "summary.json", summary)
    return summary
