"""``mfswarm analyze``: the paper's experiments at a budget (see :mod:`repertoires.analysis`).

Subcommands ``repertoire``, ``noise``, ``uncertainty``, ``transitions``, ``ablation``, ``traces``
and ``all``; each takes ``--budget quick|small|medium|paper``, ``--out DIR`` and ``--seed`` and
writes PNG figures, CSV tables and ``summary.json`` into ``DIR`` (``all``: one sub-directory per
analysis plus ``DIR/summary.json``). Exit codes: 0 ok, 2 bad input (:class:`MfswarmError`).
Evolution runs live under ``DIR/runs`` and are reused when the same command is run again.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from mfbase.errors import MfswarmError
from repertoires.analysis.budgets import BUDGETS, Budget, get_budget
from repertoires.analysis.io import write_json
from repertoires.repertoire import Repertoire
from sim import Scenario

SUBCOMMANDS = ("repertoire", "noise", "uncertainty", "transitions", "ablation", "traces")


def _repertoire(args: argparse.Namespace) -> Repertoire:
    if args.repertoire is None:
        from repertoires.published import load_shipped

        return load_shipped()
    return Repertoire.load(args.repertoire)


def _scenario(args: argparse.Namespace) -> Scenario:
    return Scenario.load(args.scenario)


def _positive(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        v = 0
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _labels(text: str | None) -> list[str] | None:
    return None if text is None else [s.strip() for s in text.split(",") if s.strip()]


def _inputs(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise MfswarmError(f"--inputs {text!r}: expected comma-separated input indices 0..7, "
                           "e.g. 0,6,7") from None


def run_one(name: str, args: argparse.Namespace, out: Path, budget: Budget) -> dict[str, Any]:
    """Run analysis ``name`` into ``out``; returns its summary."""
    seed = int(args.seed)
    if name == "repertoire":
        from repertoires.analysis.figures_extra import run_repertoire

        return run_repertoire(_repertoire(args), out, budget, seed=seed,
                              scenario=_scenario(args),
                              evolve_runs=not getattr(args, "no_evolve", False),
                              runs=getattr(args, "runs", None))
    if name == "noise":
        from repertoires.analysis.noise import run_noise

        return run_noise(_scenario(args), out, budget, seed=seed)
    if name == "uncertainty":
        from repertoires.analysis.uncertainty import run_uncertainty

        return run_uncertainty(_repertoire(args), out, budget, seed=seed,
                               labels=_labels(getattr(args, "labels", None)),
                               runs=getattr(args, "runs", None))
    if name == "transitions":
        from repertoires.analysis.transitions import parse_pairs, run_transitions

        return run_transitions(_repertoire(args), out, budget, seed=seed,
                               pairs=parse_pairs(getattr(args, "pairs", None)),
                               runs=getattr(args, "runs", None))
    if name == "ablation":
        from repertoires.analysis.ablation import run_ablation

        return run_ablation(_scenario(args), out, budget, seed=seed,
                            inputs=_inputs(getattr(args, "inputs", "0,1,2,3,4,5,6,7")),
                            runs=getattr(args, "runs", None))
    if name == "traces":
        from repertoires.analysis.traces import run_traces

        return run_traces(_repertoire(args), out, budget, seed=seed,
                          labels=_labels(getattr(args, "labels", None)))
    raise MfswarmError(f"unknown analysis {name!r}")


def cmd_analyze(args: argparse.Namespace) -> int:
    """Entry point of every ``mfswarm analyze`` subcommand; returns the exit code."""
    try:
        budget = get_budget(args.budget)
        out = Path(args.out if args.out is not None else f"mfswarm-analysis/{args.analysis}")
        if out.exists() and not out.is_dir():
            raise MfswarmError(f"--out {out} exists and is not a directory; choose another")
        if args.analysis != "all":
            t0 = time.perf_counter()
            summary = run_one(args.analysis, args, out, budget)
            print(f"analyze {args.analysis} ({budget.name}): {time.perf_counter() - t0:.1f} s, "
                  f"files in {out}: {', '.join(summary.get('files', []))}")
            return 0
        overall: dict[str, Any] = {"budget": budget.as_dict(), "analyses": {}}
        for name in SUBCOMMANDS:
            t0 = time.perf_counter()
            s = run_one(name, args, out / name, budget)
            dt = time.perf_counter() - t0
            overall["analyses"][name] = {"wall_s": dt, "dir": name,
                                         "files": s.get("files", [])}
            print(f"analyze {name} ({budget.name}): {dt:.1f} s -> {out / name}")
        write_json(out / "summary.json", overall)
        return 0
    except MfswarmError as exc:
        print(f"mfswarm analyze: error: {exc}", file=sys.stderr)
        return 2


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``analyze`` with its subcommands to the top-level ``mfswarm`` parser."""
    p = sub.add_parser("analyze", help="run the paper's experiments (figures + CSV)",
                       description="Run the experiments of Engebraaten et al. (2020) at a "
                                   "budget; each writes PNG figures, CSV tables and "
                                   "summary.json into --out.")
    asub = p.add_subparsers(dest="analysis", required=True, metavar="ANALYSIS")
    helps = {
        "repertoire": "fitness heatmap of --repertoire, progression over generations and a "
                      "combined repertoire of several runs",
        "noise": "Table 1: evolve with 1/5/10 evaluations, re-evaluate with 20/50/100",
        "uncertainty": "descriptor distributions of primitives and one-std ellipses",
        "transitions": "primitive pairs switched at t = 900 s, averaged over runs",
        "ablation": "evolve with each input disabled; rank-sum tests; parameter heatmaps",
        "traces": "trace plots of the 16 boundary primitives in one figure",
        "all": "every analysis, one sub-directory each",
    }
    for name in (*SUBCOMMANDS, "all"):
        q = asub.add_parser(name, help=helps[name], description=helps[name])
        q.add_argument("--budget", default="quick", choices=tuple(BUDGETS),
                       help="simulation budget (default quick; paper = the paper's numbers)")
        q.add_argument("--out", default=None, help="output directory (default "
                       "mfswarm-analysis/ANALYSIS)")
        q.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
        if name in ("repertoire", "uncertainty", "transitions", "traces", "all"):
            q.add_argument("--repertoire", default=None, metavar="FILE",
                           help="repertoire .npz (default: the shipped published one)")
        if name in ("repertoire", "noise", "ablation", "all"):
            q.add_argument("--scenario", default="default",
                           help="scenario of the evolutions (preset name or YAML; default "
                                "'default')")
        if name in ("uncertainty", "traces"):
            q.add_argument("--labels", default=None,
                           help="comma-separated primitive labels (default: the 16 boundary "
                                "labels LLL..HHH with localization L/4/7/H)")
        if name in ("repertoire", "uncertainty", "transitions", "ablation"):
            q.add_argument("--runs", type=_positive, default=None,
                           help="runs (combined / per primitive / pair / condition); default "
                                "from budget")
        if name == "transitions":
            q.add_argument("--pairs", default=None,
                           help="FROM:TO label pairs, comma-separated (default "
                                "LLL:HHH,HHH:LLL,LHL:HLH)")
        if name == "ablation":
            q.add_argument("--inputs", default="0,1,2,3,4,5,6,7",
                           help="inputs to disable, one condition each (default all 8)")
        if name == "repertoire":
            q.add_argument("--no-evolve", action="store_true",
                           help="only the heatmap of --repertoire (no evolution)")
        q.set_defaults(func=cmd_analyze)
