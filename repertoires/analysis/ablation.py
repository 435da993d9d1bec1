"""The input ablation (``analyze ablation``; the paper's Figures 10-11).

Conditions: ``all`` (every input enabled) and ``no{i}`` for each selected input ``i`` (0-based:
0-5 neighbours by distance rank, 6 least-visited cell, 7 emitter estimate) disabled during the
whole evolution. Each condition is evolved ``budget.ablation_runs`` times (seeds ``seed ..
seed + k - 1``; the same seeds in every condition) at ``budget.ablation_evolution``. Per
condition: the elite count of each run, and a two-sided Wilcoxon rank-sum (Mann-Whitney U) test
of its counts against ``all`` (:func:`rank_sum_test`: exact p-values for the small samples of
this study, where the normal approximation of :func:`scipy.stats.ranksums` is optimistic; e.g.
2 runs vs 2 can never give p < 0.33); p-values are Bonferroni-corrected by the number of ablated
conditions (``p_bonferroni = min(1, p * m)``).

Parameter heatmaps: per condition (elites of its runs pooled) and localization slice, the mean
force magnitude a_i(100) = Sigmoid-Well(r = 100 m; k_i, t_i, c_i, sigma_i) of each input after the
genome's decoding (MODEL 5.1/5.3; input 6 has no range: a_6 = k_6 if k_6 >= 0.01 else 0) and the
mean scale sigma_i. Files: ``counts.csv``, ``ranksum.csv``, ``boxplot.png``, ``params.csv``,
``params_a100.png``, ``params_sigma.png``, ``summary.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mfbase.errors import MfswarmError
from onboard.controller import CTRL_K7_MIN, INPUT_NAMES, decode_genome, sigmoid_well
from repertoires.analysis.budgets import Budget
from repertoires.analysis.evolution import run_evolution
from repertoires.analysis.io import new_figure, save_figure, write_csv, write_json
from repertoires.repertoire import Repertoire
from sim import Scenario
from sim.kernel import kernel_params

RANGE_M = 100.0


def rank_sum_test(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Two-sided Wilcoxon rank-sum / Mann-Whitney U test of samples ``x`` and ``y`` (1-D).

    Returns:
        (U statistic of ``x``, p-value): exact when a sample has at most 8 values and there are
        no ties (scipy's ``method="auto"``), else the normal approximation with tie correction;
        p = 1 when the samples are identical constants (no evidence of a difference).
    """
    from scipy.stats import mannwhitneyu

    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if np.ptp(np.concatenate([x, y])) == 0:
        return float(len(x) * len(y) / 2), 1.0
    res = mannwhitneyu(x, y, alternative="two-sided", method="auto")
    p = float(res.pvalue)
    return float(res.statistic), min(1.0, p) if np.isfinite(p) else 1.0


def force_at(genomes: np.ndarray, ctrl: np.ndarray, r: float = RANGE_M) -> np.ndarray:
    """a_i(r) per genome and input.

    Args:
        genomes: (G, 32). ctrl: the controller constants. r: range [m].
    Returns:
        (G, 8) float64 force magnitudes (positive = toward the input).
    """
    out = np.zeros((genomes.shape[0], 8))
    for g in range(genomes.shape[0]):
        p = decode_genome(np.ascontiguousarray(genomes[g], dtype=np.float64))
        for i in range(8):
            if i == 6:
                out[g, i] = p[0, i] if p[0, i] >= ctrl[CTRL_K7_MIN] else 0.0
            else:
                out[g, i] = sigmoid_well(r, p[0, i], p[1, i], p[2, i], p[3, i], ctrl)
    return out


def sigmas(genomes: np.ndarray) -> np.ndarray:
    """(G, 8) decoded scales sigma_i [m] (neighbour pairs sorted as the controller does)."""
    return np.stack([decode_genome(np.ascontiguousarray(g, dtype=np.float64))[3]
                     for g in genomes]) if len(genomes) else np.zeros((0, 8))


def slice_means(rep_cells: np.ndarray, values: np.ndarray, n_slices: int) -> np.ndarray:
    """(8, n_slices) mean of ``values`` (E, 8) per localization slice (NaN if empty)."""
    out = np.full((values.shape[1], n_slices), np.nan)
    for j in range(n_slices):
        m = rep_cells[:, 2] == j
        if m.any():
            out[:, j] = values[m].mean(axis=0)
    return out


def bonferroni(p: np.ndarray, m: int) -> np.ndarray:
    """Bonferroni-corrected p-values min(1, p * m)."""
    return np.minimum(1.0, np.asarray(p, dtype=np.float64) * max(1, int(m)))


def run_ablation(scn: Scenario, out: Path, budget: Budget, *, seed: int = 0,
                 inputs: tuple[int, ...] = tuple(range(8)),
                 runs: int | None = None) -> dict[str, Any]:
    """Evolve every condition, test and plot (module docstring)."""
    for i in inputs:
        if not 0 <= int(i) < 8:
            raise MfswarmError(f"--inputs: {i} is not an input index 0..7")
    out.mkdir(parents=True, exist_ok=True)
    runs = int(runs or budget.ablation_runs)
    eb = budget.ablation_evolution
    conds: list[tuple[str, tuple[int, ...]]] = [("all", ())] + [(f"no{i}", (int(i),))
                                                                  for i in inputs]
    reps: dict[str, list[Repertoire]] = {}
    for name, dis in conds:
        reps[name] = [run_evolution(out / "runs" / f"{budget.name}-{name}-seed{seed + k}", scn,
                                    eb, seed=seed + k, disabled_inputs=dis)[0]
                      for k in range(runs)]
    counts = {name: np.array([len(r) for r in reps[name]]) for name, _ in conds}
    write_csv(out / "counts.csv", ["condition", "disabled_input", "seed", "elites"],
              [[name, dis[0] if dis else "", seed + k, int(counts[name][k])]
               for name, dis in conds for k in range(runs)])
    m = len(inputs)
    test_rows = []
    tests: dict[str, dict[str, float]] = {}
    for name, dis in conds[1:]:
        stat, p = rank_sum_test(counts[name], counts["all"])
        pb = float(bonferroni(np.array([p]), m)[0])
        tests[name] = {"disabled_input": dis[0], "input_name": INPUT_NAMES[dis[0]],
                       "mean_elites": float(counts[name].mean()),
                       "statistic": stat,
                       "p": p, "p_bonferroni": pb, "significant_0.05": pb < 0.05}
        test_rows.append([name, dis[0], INPUT_NAMES[dis[0]], float(counts[name].mean()),
                          float(counts["all"].mean()), tests[name]["statistic"], p, pb])
    write_csv(out / "ranksum.csv", ["condition", "disabled_input", "input_name", "mean_elites",
                                    "mean_elites_all", "statistic", "p", "p_bonferroni"],
              test_rows)
    fig = new_figure((1.0 + 0.7 * len(conds), 3.4))
    ax = fig.subplots()
    ax.boxplot([counts[n] for n, _ in conds], tick_labels=[n for n, _ in conds])
    for x, (n, _) in enumerate(conds, start=1):
        ax.plot(np.full(runs, x), counts[n], ".", color="tab:blue", alpha=0.6)
        if n in tests and tests[n]["significant_0.05"]:
            ax.annotate("*", (x, counts[n].max()), ha="center", fontsize=12)
    ax.set_ylabel("elites")
    ax.set_title(f"{scn.name}: elites per run with one input disabled ({runs} runs each; "
                 "* = Bonferroni p < 0.05)", fontsize=8)
    save_figure(fig, out / "boxplot.png")
    _, ctrl = kernel_params(scn)
    L = scn.archive.dims[2]
    prow = []
    grids: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, _ in conds:
        cells = np.concatenate([r.elites.cells for r in reps[name]]).reshape(-1, 3)
        gen = np.concatenate([r.elites.genome for r in reps[name]]).reshape(-1, 32)
        a = slice_means(cells, force_at(gen, ctrl), L)
        s = slice_means(cells, sigmas(gen), L)
        grids[name] = (a, s)
        for i in range(8):
            for j in range(L):
                prow.append([name, i, j, a[i, j], s[i, j]])
    write_csv(out / "params.csv", ["condition", "input", "slice", "mean_a100", "mean_sigma_m"],
              prow)
    for which, fname, label in ((0, "params_a100.png", "mean a_i(100 m)"),
                                (1, "params_sigma.png", "mean sigma_i [m]")):
        _param_figure(out / fname, grids, which, label, L)
    summary = {"analysis": "ablation", "budget": budget.name, "seed": seed, "runs": runs,
               "scenario": scn.name, "evolution": eb.__dict__,
               "counts": {n: counts[n] for n, _ in conds}, "tests": tests,
               "bonferroni_m": m,
               "files": ["counts.csv", "ranksum.csv", "boxplot.png", "params.csv",
                         "params_a100.png", "params_sigma.png"]}
    write_json(out / "summary.json", summary)
    return summary


def _param_figure(path: Path, grids: dict[str, Any], which: int, label: str, L: int) -> None:
    names = list(grids)
    vals = np.concatenate([grids[n][which].ravel() for n in names])
    vals = vals[np.isfinite(vals)]
    # colour limit at the 95th percentile of |value|: a few extreme slices would wash out the rest
    lim = float(np.percentile(np.abs(vals), 95)) if vals.size else 1.0
    cmap, vmin = ("coolwarm", -lim) if which == 0 else ("viridis", 0.0)
    fig = new_figure((1.6 * len(names) + 1.0, 3.2))
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    img = None
    for ax, n in zip(axes, names, strict=True):
        img = ax.imshow(grids[n][which], aspect="auto", cmap=cmap, vmin=vmin, vmax=lim or 1.0,
                        interpolation="nearest", origin="upper")
        ax.set_title(n, fontsize=8)
        ax.set_xlabel("loc. slice", fontsize=7)
        ax.set_yticks(range(8))
        ax.set_yticklabels([f"{i}" for i in range(8)] if n != names[0] else
                           [f"{i} {INPUT_NAMES[i]}" for i in range(8)], fontsize=6)
        ax.tick_params(labelsize=6)
        ax.set_xticks(range(0, L, max(1, L // 5)))
    if img is not None:
        fig.colorbar(img, ax=list(axes), fraction=0.03).set_label(label, fontsize=8)
    fig.suptitle(f"{label} per input and localization slice, per condition", fontsize=9)
    save_figure(fig, path, dpi=100)
