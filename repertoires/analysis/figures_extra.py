"""Repertoire figures (``analyze repertoire``; the paper's Figures 4-5).

* ``heatmap.png``: the flattened-slices heatmap of ``--repertoire`` (default: the shipped
  published repertoire) coloured by fitness;
* an evolution at the budget's size (seed ``--seed``) evolved in stages: ``progression.png``
  shows the repertoire after the budget's progression generations (paper: 1st, 100th, last),
  ``progression.csv`` their elites / coverage / QD-score, ``curve.csv`` the run's per-generation
  log;
* ``budget.combined_runs`` runs (seeds ``seed .. seed + k - 1``, the first is the progression
  run) merged cell by cell (fittest wins): ``combined.png``, ``combined.csv`` (elites per run and
  combined), ``combined.npz``; and how the merge grows run by run: ``cumulative.csv`` /
  ``cumulative.png`` (elites and QD-score of the first 1, 2, ..., k runs merged, with
  ``--repertoire`` as a reference line when it is of the same scenario: by default the
  published 8-run repertoire, for ``--scenario frontiers2020``).
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

from repertoires.analysis.budgets import Budget
from repertoires.analysis.evolution import combine, run_evolution
from repertoires.analysis.io import new_figure, save_figure, write_csv, write_json
from repertoires.figures import draw_repertoire, save_repertoire_figure
from repertoires.repertoire import Repertoire
from sim import Scenario


def stats(rep: Repertoire) -> dict[str, float]:
    """Elites, coverage [%], QD-score and max fitness of ``rep``."""
    f = rep.elites.fitness
    return {"elites": len(rep), "coverage_pct": 100.0 * rep.coverage,
            "qd_score": float(rep.qd_score), "max_fitness": float(f.max()) if len(f) else 0.0}


def draw_many(path: Path, reps: list[Repertoire], titles: list[str], title: str) -> None:
    """Several repertoires of one scenario side by side, on one colour scale (fitness)."""
    dims = reps[0].dims
    vals = [r.elites.fitness for r in reps if len(r)]
    vmin = min(float(v.min()) for v in vals) if vals else 0.0
    vmax = max(float(v.max()) for v in vals) if vals else 1.0
    fig = new_figure((6.0 * len(reps), 1.0 + 0.5 * dims[2]))
    subs = fig.subfigures(1, len(reps), squeeze=False)[0]
    for sf, rep, t in zip(subs, reps, titles, strict=True):
        e = rep.elites
        axes = draw_repertoire(sf, dims, e.cells, e.fitness, ranges=rep.ranges, vmin=vmin,
                               vmax=vmax, title=t)
        axes[0].set_title("")  # the long per-panel explanation goes once into the suptitle
    fig.suptitle(f"{title}\none panel per localization bin (top = lowest); network on x, "
                 "exploration on y within a panel; blank = empty cell", fontsize=9)
    save_figure(fig, path, dpi=90)


def draw_cumulative(path: Path, cum: list[dict[str, float]],
                    reference: dict[str, float] | None, title: str) -> None:
    """Elites and QD-score of the first k runs merged, k = 1..len(cum), with a reference
    repertoire's (its :func:`stats`; None: no reference) as dashed lines."""
    fig = new_figure((9.0, 3.4))
    axes = fig.subplots(1, 2)
    k = list(range(1, len(cum) + 1))
    for ax, key, name in zip(axes, ("elites", "qd_score"), ("elites", "QD-score"), strict=True):
        ax.plot(k, [c[key] for c in cum], "o-", label="our runs merged")
        if reference is not None:
            ax.axhline(reference[key], ls="--", color="gray",
                       label=f"reference ({reference['elites']} elites)")
        ax.set_xlabel("runs merged")
        ax.set_ylabel(name)
        ax.set_xticks(k)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="best")
    fig.suptitle(title, fontsize=10)
    save_figure(fig, path)


def run_repertoire(rep: Repertoire | None, out: Path, budget: Budget, *, seed: int = 0,
                   scenario: Scenario | None = None, evolve_runs: bool = True,
                   runs: int | None = None) -> dict[str, Any]:
    """Write the repertoire figures (module docstring).

    Args:
        rep: repertoire for ``heatmap.png`` (None: skip it).
        scenario: the world of the evolutions (default: ``rep``'s, else ``default``).
        evolve_runs: run the progression / combined evolutions.
        runs: runs merged into the combined repertoire (default ``budget.combined_runs``).
    """
    out.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {"analysis": "repertoire", "budget": budget.name, "seed": seed,
                               "files": []}
    if rep is not None:
        save_repertoire_figure(rep, out / "heatmap.png",
                               title=f"{rep.scenario.name}: {len(rep)} elites, "
                                     f"{100 * rep.coverage:.1f} % coverage")
        summary["heatmap"] = stats(rep)
        summary["files"].append("heatmap.png")
    if not evolve_runs:
        write_json(out / "summary.json", summary)
        return summary
    scn = scenario or (rep.scenario if rep is not None else Scenario.load("default"))
    eb = budget.evolution
    run_dir = out / "runs" / f"{budget.name}-seed{seed}"
    final, stages = run_evolution(run_dir, scn, eb, seed=seed, stages=budget.progression)
    gens = sorted(stages)
    draw_many(out / "progression.png", [stages[g] for g in gens],
              [f"generation {g}: {len(stages[g])} elites" for g in gens],
              f"{scn.name}: repertoire progression (seed {seed})")
    write_csv(out / "progression.csv", ["generation", "elites", "coverage_pct", "qd_score",
                                        "max_fitness"],
              [[g, *stats(stages[g]).values()] for g in gens])
    with open(run_dir / "log.csv", newline="") as f:
        log = list(csv.reader(f))
    write_csv(out / "curve.csv", log[0], log[1:])
    n_runs = int(runs or budget.combined_runs)
    finals = [final]
    for k in range(1, n_runs):
        r, _ = run_evolution(out / "runs" / f"{budget.name}-seed{seed + k}", scn, eb,
                             seed=seed + k)
        finals.append(r)
    comb = combine(finals)
    comb.save(out / "combined.npz")
    save_repertoire_figure(comb, out / "combined.png",
                           title=f"{scn.name}: combined repertoire of {len(finals)} runs, "
                                 f"{len(comb)} elites ({100 * comb.coverage:.1f} %)")
    rows = [[f"seed{seed + k}", *stats(r).values()] for k, r in enumerate(finals)]
    rows.append(["combined", *stats(comb).values()])
    write_csv(out / "combined.csv", ["run", "elites", "coverage_pct", "qd_score",
                                     "max_fitness"], rows)
    cum = [stats(combine(finals[:k])) for k in range(1, len(finals))] + [stats(comb)]
    write_csv(out / "cumulative.csv", ["runs_combined", "elites", "coverage_pct", "qd_score",
                                       "max_fitness"],
              [[k, *c.values()] for k, c in enumerate(cum, 1)])
    ref = stats(rep) if rep is not None and rep.scenario == scn else None
    draw_cumulative(out / "cumulative.png", cum, ref,
                    f"{scn.name}: the combined repertoire run by run (seeds {seed}.."
                    f"{seed + len(finals) - 1})")
    summary.update({"scenario": scn.name, "evolution": eb.__dict__,
                    "progression": {str(g): stats(stages[g]) for g in gens},
                    "runs": [stats(r) for r in finals], "combined": stats(comb),
                    "cumulative": cum,
                    "reference": ref})
    summary["files"] += ["progression.png", "progression.csv", "curve.csv", "combined.png",
                         "combined.csv", "combined.npz", "cumulative.csv", "cumulative.png"]
    write_json(out / "summary.json", summary)
    return summary
