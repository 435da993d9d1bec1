"""Markdown tables from ``mfswarm analyze`` output directories, for ``docs/results.md``.

``python -m repertoires.analysis.report DIR [DIR ...]`` prints one section per analysis found
(``DIR`` is an ``analyze all`` directory or a single analysis directory, recognised by its
``summary.json``). Nothing is simulated.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path
from typing import Any


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _table(header: list[str], rows: list[list[Any]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    return "\n".join(out)


def _f(x: Any, nd: int = 3) -> str:
    try:
        return f"{float(x):.{nd}f}"
    except (TypeError, ValueError):
        return str(x)


def section(d: Path) -> str:
    """Markdown for one analysis directory (empty string if not recognised)."""
    s = json.loads((d / "summary.json").read_text())
    kind = s.get("analysis")
    scn = f", scenario {s['scenario']}" if s.get("scenario") else ""
    head = f"#### {kind} ({s.get('budget')}, seed {s.get('seed')}{scn}) — `{d}`\n\n"
    if kind == "noise":
        rows = [[r["evolve_evals"], r["elites"], r["reeval_evals"], r["retained"],
                 _f(r["retained_pct"], 1), r["elites_after"], _f(r["qd_before"], 2),
                 _f(r["qd_after"], 2)] for r in _rows(d / "table1.csv")]
        return head + _table(["evolve evals", "elites", "re-eval evals", "retained",
                              "retained %", "elites after", "QD before", "QD after"], rows)
    if kind == "uncertainty":
        rows = [[r["label"], f"({r['i_exploration']},{r['i_network']},{r['i_localization']})",
                 *(f"{_f(r[f'{k}_mean'])} ± {_f(r[f'{k}_std'])}"
                   for k in ("exploration", "network", "localization")),
                 f"{_f(r['stored_exploration'])} / {_f(r['stored_network'])} / "
                 f"{_f(r['stored_localization'])}"] for r in _rows(d / "stats.csv")]
        return head + f"{s['runs']} runs per primitive.\n\n" + _table(
            ["label", "cell", "exploration", "network", "localization", "stored (e/n/l)"],
            rows)
    if kind == "transitions":
        rows = []
        for name, p in s["pairs"].items():
            rows.append([name.replace(":", " → "), p.get("stalled_runs", 0),
                         *(f"{_f(p['before'][k])} → {_f(p['after'][k])}"
                           for k in ("exploration_surrogate", "network", "localization"))])
        return head + f"{s['runs']} runs per pair; means over 0-900 s → 900-1800 s.\n\n" + \
            _table(["pair", "stalled runs", "exploration surrogate", "network",
                    "localization"], rows)
    if kind == "traces":
        rows = [[r["label"], _f(r["exploration"], 2), _f(r["network"], 2),
                 _f(r["localization"], 2), _f(r["path_length_m"], 0),
                 _f(r["cells_visited_fraction"], 2)] for r in _rows(d / "traces.csv")]
        return head + _table(["label", "exploration", "network", "localization",
                              "path per agent [m]", "cells visited"], rows)
    if kind == "repertoire":
        parts = [head]
        if "heatmap" in s:
            h = s["heatmap"]
            parts.append(f"Heatmap repertoire: {h['elites']} elites, "
                         f"{_f(h['coverage_pct'], 1)} % coverage, QD {_f(h['qd_score'], 1)}.\n\n")
        if (d / "progression.csv").exists():
            parts.append(_table(["generation", "elites", "coverage %", "QD-score",
                                 "max fitness"],
                                [[r["generation"], r["elites"], _f(r["coverage_pct"], 2),
                                  _f(r["qd_score"], 1), _f(r["max_fitness"])]
                                 for r in _rows(d / "progression.csv")]) + "\n\n")
            parts.append(_table(["run", "elites", "coverage %", "QD-score", "max fitness"],
                                [[r["run"], r["elites"], _f(r["coverage_pct"], 2),
                                  _f(r["qd_score"], 1), _f(r["max_fitness"])]
                                 for r in _rows(d / "combined.csv")]))
        if (d / "cumulative.csv").exists():
            ref = s.get("reference")
            rows = [[r["runs_combined"], r["elites"], _f(r["coverage_pct"], 2),
                     _f(r["qd_score"], 1), _f(r["max_fitness"])]
                    for r in _rows(d / "cumulative.csv")]
            if ref:
                rows.append(["reference (--repertoire)", ref["elites"],
                             _f(ref["coverage_pct"], 2), _f(ref["qd_score"], 1),
                             _f(ref["max_fitness"])])
            parts.append("\n\n" + _table(["runs merged", "elites", "coverage %", "QD-score",
                                           "max fitness"], rows))
        return "".join(parts)
    if kind == "ablation":
        rows = [[r["condition"], r["input_name"], _f(r["mean_elites"], 1),
                 _f(r["mean_elites_all"], 1), _f(r["p"], 4), _f(r["p_bonferroni"], 4)]
                for r in _rows(d / "ranksum.csv")]
        return head + f"{s['runs']} runs per condition.\n\n" + _table(
            ["condition", "disabled input", "mean elites", "mean elites (all)", "p",
             "p (Bonferroni)"], rows)
    return ""


def main(argv: list[str] | None = None) -> int:
    """Print the sections of every analysis directory under the given directories."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print(__doc__, file=sys.stderr)
        return 2
    for top in map(Path, argv):
        dirs = [top] if (top / "summary.json").exists() and "analysis" in json.loads(
            (top / "summary.json").read_text()) else sorted(
            p.parent for p in top.glob("*/summary.json"))
        for d in dirs:
            text = section(d)
            if text:
                print(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
