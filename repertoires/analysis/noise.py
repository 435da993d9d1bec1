"""The noise study (``analyze noise``; the paper's Table 1 and its before/after figures).

For each ``E`` in ``budget.noise_evals`` (paper: 1, 5, 10) a repertoire is evolved with ``E``
simulations per genome (sizes ``budget.noise_evolution``, seed ``--seed``), then re-evaluated
(:func:`repertoires.reevaluate.reevaluate_many`, seed ``--seed + 1``) with each ``R`` in
``budget.reevals`` (paper: 20, 50, 100) simulations per elite; the R-simulation estimate is the
first R of the largest R's simulations, which is exactly ``reevaluate(rep, R)``.
An elite is *retained* if its new mean lies in its old cell.

Files: ``table1.csv`` (evolve_evals, elites, reeval_evals, retained, retained_pct,
elites_after, qd_before, qd_after), ``table1.png`` (retained % against R, one line per E),
``before_after_E{E}.png`` (the repertoire before and after the largest re-evaluation),
``summary.json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from repertoires.analysis.budgets import Budget
from repertoires.analysis.evolution import run_evolution
from repertoires.analysis.figures_extra import draw_many
from repertoires.analysis.io import new_figure, save_figure, write_csv, write_json
from repertoires.reevaluate import reevaluate_many
from repertoires.repertoire import Repertoire
from sim import Scenario


def run_noise(scn: Scenario, out: Path, budget: Budget, *, seed: int = 0) -> dict[str, Any]:
    """Evolve, re-evaluate and tabulate (module docstring). Returns the summary."""
    out.mkdir(parents=True, exist_ok=True)
    rows: list[list[Any]] = []
    table: list[dict[str, Any]] = []
    for E in budget.noise_evals:
        rep, _ = run_evolution(out / "runs" / f"{budget.name}-evals{E}-seed{seed}", scn,
                               budget.noise_evolution, seed=seed, evals=E)
        after: Repertoire | None = None
        # one simulation run per elite serves every R (bit-identical to separate runs)
        for R, (new, report) in zip(budget.reevals,
                                    reevaluate_many(rep, budget.reevals, seed=seed + 1),
                                    strict=True):
            after = new
            row = {"evolve_evals": E, "elites": len(rep), "reeval_evals": R,
                   "retained": report.retained, "retained_pct": report.retained_pct,
                   "elites_after": report.elites_after, "qd_before": report.qd_before,
                   "qd_after": report.qd_after}
            table.append(row)
            rows.append(list(row.values()))
        if after is not None:
            draw_many(out / f"before_after_E{E}.png", [rep, after],
                      [f"evolved with {E} evaluation(s): {len(rep)} elites",
                       f"re-evaluated with {budget.reevals[-1]}: {len(after)} elites"],
                      f"{scn.name}: noise study, before / after re-evaluation")
    header = ["evolve_evals", "elites", "reeval_evals", "retained", "retained_pct",
              "elites_after", "qd_before", "qd_after"]
    write_csv(out / "table1.csv", header, rows)
    plot_table1(table, out / "table1.png", scn.name)
    summary = {"analysis": "noise", "budget": budget.name, "seed": seed,
               "scenario": scn.name, "evolution": budget.noise_evolution.__dict__,
               "table1": table,
               "files": ["table1.csv", "table1.png"] +
                        [f"before_after_E{E}.png" for E in budget.noise_evals]}
    write_json(out / "summary.json", summary)
    return summary


def plot_table1(table: list[dict[str, Any]], path: Path, scenario: str) -> None:
    """Two panels against the re-evaluation count, one line per training evaluation count:
    the elites that stay in their cell, and the size of the re-filed repertoire, both as % of
    the elites before (``table``: the rows of ``table1.csv`` as dicts)."""
    fig = new_figure((8.0, 3.4))
    left, right = fig.subplots(1, 2)
    top = 0.0
    for E in sorted({int(r["evolve_evals"]) for r in table}):
        pts = sorted((int(r["reeval_evals"]), float(r["retained_pct"]),
                      100.0 * float(r["elites_after"]) / max(1.0, float(r["elites"])))
                     for r in table if int(r["evolve_evals"]) == E)
        x = [p[0] for p in pts]
        left.plot(x, [p[1] for p in pts], "o-", label=f"evolved with {E}")
        right.plot(x, [p[2] for p in pts], "o-", label=f"evolved with {E}")
        top = max(top, *(p[1] for p in pts))
    left.set_ylim(0, max(1.0, 1.25 * top))
    left.set_ylabel("elites staying in their cell [%]")
    right.set_ylim(0, 100)
    right.set_ylabel("elites after re-filing [% of before]")
    for ax in (left, right):
        ax.set_xlabel("simulations per elite in the re-evaluation")
        ax.legend(fontsize=8)
    fig.suptitle(f"{scenario}: noise study (Table 1)", fontsize=9)
    save_figure(fig, path)
