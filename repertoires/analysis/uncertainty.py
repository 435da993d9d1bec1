"""Behaviour uncertainty (``analyze uncertainty``; the paper's Figures 7-8).

Each selected primitive is simulated ``budget.uncertainty_runs`` times (single simulations,
evaluation ``e`` flies emitter case ``e mod 5``, streams ``(seed, p, e)``). Per primitive and
descriptor we report the histogram over 10 equal bins of the archive range (values outside the
range, e.g. exploration > 1, are counted in the edge bin, so each histogram sums to the number of
runs), the mean and the population std (ddof = 0). ``ellipses.png`` draws each primitive's
one-std ellipse (half-axes = std of network along x, std of exploration along y) around its mean
on the repertoire's flattened slices, in the slice of its mean localization.

Files: ``histograms.csv`` (label, descriptor, bin, lo, hi, count), ``stats.csv`` (label, stored
cell and descriptors, mean and std per descriptor over the runs), ``histograms.png``,
``ellipses.png``, ``summary.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from repertoires.analysis.budgets import Budget
from repertoires.analysis.io import new_figure, save_figure, write_csv, write_json
from repertoires.analysis.primitives import select
from repertoires.figures import draw_repertoire
from repertoires.repertoire import Repertoire
from sim import evaluate

DESCRIPTORS = ("exploration", "network", "localization")
N_BINS = 10


def histogram(values: np.ndarray, lo: float, hi: float, bins: int = N_BINS) -> np.ndarray:
    """Counts of ``values`` (R,) in ``bins`` equal bins of [lo, hi]; out-of-range values go to
    the edge bins, so the counts sum to R."""
    idx = np.floor((np.asarray(values, dtype=np.float64) - lo) / (hi - lo) * bins)
    idx = np.clip(idx, 0, bins - 1).astype(np.int64)
    return np.bincount(idx, minlength=bins)


def run_uncertainty(rep: Repertoire, out: Path, budget: Budget, *, seed: int = 0,
                    labels: list[str] | None = None, runs: int | None = None) -> dict[str, Any]:
    """Simulate the selected primitives and write the distributions (module docstring).

    Args:
        rep: the repertoire; labels: primitives (default: the 16 boundary labels present).
        runs: simulations per primitive (default ``budget.uncertainty_runs``).
    Returns:
        The summary dict (also ``summary.json``).
    """
    out.mkdir(parents=True, exist_ok=True)
    chosen = select(rep, labels)
    runs = int(runs or budget.uncertainty_runs)
    genomes = np.stack([el.genome for _, el in chosen])
    ev = evaluate(genomes, rep.scenario, evals=runs, seed=seed)
    per = ev.per_eval  # (P, runs, 3)
    mean = per.mean(axis=1)
    std = per.std(axis=1)
    ranges = rep.ranges
    hist_rows = []
    hists = np.zeros((len(chosen), 3, N_BINS), dtype=np.int64)
    for p, (lab, _el) in enumerate(chosen):
        for d in range(3):
            lo, hi = ranges[d]
            h = histogram(per[p, :, d], lo, hi)
            hists[p, d] = h
            w = (hi - lo) / N_BINS
            for b in range(N_BINS):
                hist_rows.append([lab, DESCRIPTORS[d], b, lo + b * w, lo + (b + 1) * w,
                                  int(h[b])])
    write_csv(out / "histograms.csv", ["label", "descriptor", "bin", "lo", "hi", "count"],
              hist_rows)
    stat_rows = []
    for p, (lab, el) in enumerate(chosen):
        stat_rows.append([lab, *el.cell, *map(float, el.descriptor), runs,
                          *(x for d in range(3) for x in (mean[p, d], std[p, d]))])
    write_csv(out / "stats.csv",
              ["label", "i_exploration", "i_network", "i_localization", "stored_exploration",
               "stored_network", "stored_localization", "runs", "exploration_mean",
               "exploration_std", "network_mean", "network_std", "localization_mean",
               "localization_std"], stat_rows)
    _histogram_figure(out / "histograms.png", chosen, hists, mean, std, ranges, runs)
    ell = _ellipse_figure(out / "ellipses.png", rep, chosen, mean, std)
    write_csv(out / "ellipses.csv", ["label", "slice", "centre_network", "centre_exploration",
                                     "radius_network", "radius_exploration"], ell)
    summary = {"analysis": "uncertainty", "budget": budget.name, "seed": seed, "runs": runs,
               "scenario": rep.scenario.name, "labels": [c[0] for c in chosen],
               "mean": {c[0]: mean[p] for p, c in enumerate(chosen)},
               "std": {c[0]: std[p] for p, c in enumerate(chosen)},
               "files": ["histograms.csv", "stats.csv", "histograms.png", "ellipses.png",
                         "ellipses.csv"]}
    write_json(out / "summary.json", summary)
    return summary


def _histogram_figure(path: Path, chosen: list[Any], hists: np.ndarray, mean: np.ndarray,
                      std: np.ndarray, ranges: Any, runs: int) -> None:
    P = len(chosen)
    fig = new_figure((9.0, 1.35 * P + 0.6))
    axes = fig.subplots(P, 3, squeeze=False)
    for p, (lab, el) in enumerate(chosen):
        for d in range(3):
            ax = axes[p, d]
            lo, hi = ranges[d]
            w = (hi - lo) / N_BINS
            ax.bar(lo + w * (np.arange(N_BINS) + 0.5), hists[p, d], width=w * 0.9,
                   color="tab:blue")
            ax.axvline(mean[p, d], color="k", lw=1)
            ax.axvspan(mean[p, d] - std[p, d], mean[p, d] + std[p, d], color="tab:orange",
                       alpha=0.3)
            ax.axvline(el.descriptor[d], color="tab:red", lw=1, ls="--")
            ax.set_xlim(lo, hi)
            ax.tick_params(labelsize=6)
            if p == 0:
                ax.set_title(DESCRIPTORS[d], fontsize=8)
            if d == 0:
                ax.set_ylabel(lab, fontsize=8)
    fig.suptitle(f"descriptor distributions over {runs} runs: mean (black), +-1 std (orange), "
                 "stored mean (red dashed)", fontsize=8)
    save_figure(fig, path, dpi=90)


def _ellipse_figure(path: Path, rep: Repertoire, chosen: list[Any], mean: np.ndarray,
                    std: np.ndarray) -> list[list[Any]]:
    from matplotlib.patches import Ellipse

    dims = rep.dims
    fig = new_figure((10.0, 1.0 + 0.55 * dims[2]))
    e = rep.elites
    axes = draw_repertoire(fig, dims, e.cells, e.fitness, ranges=rep.ranges,
                           title=f"{rep.scenario.name}: one-std uncertainty ellipses "
                                 f"(network x exploration) in the slice of the mean "
                                 "localization")
    cells = rep.scenario.archive.index_of(np.clip(mean, 0.0, None)).reshape(-1, 3)
    rows = []
    for p, (lab, _el) in enumerate(chosen):
        j = int(np.clip(cells[p, 2], 0, dims[2] - 1))
        rows.append([lab, j, mean[p, 1], mean[p, 0], std[p, 1], std[p, 0]])
        ax = axes[j]
        ax.add_patch(Ellipse((mean[p, 1], mean[p, 0]), 2 * std[p, 1], 2 * std[p, 0],
                             fill=False, color="tab:red", lw=1.0))
        ax.plot(mean[p, 1], mean[p, 0], "+", color="tab:red", ms=4)
        ax.annotate(lab, (mean[p, 1], mean[p, 0]), fontsize=5, color="tab:red")
    save_figure(fig, path, dpi=100)
    return rows
