"""Noise-robust evolution against the paper's plain method at one simulation budget:
``python bench/bench_noise.py [--budget paper] [--strategies plain,adaptive,...]``.

For each strategy of ``mfswarm evolve --noise`` (:mod:`repertoires.noise`) it evolves one
repertoire under ``default`` with the same number of simulations (the paper budget: 200 + 200 x
200 genomes x 5 evaluations = 201,000, every re-evaluation counted), re-files every elite by the
mean of ``--refile`` (100) fresh simulations (seed 1, independent of evolution; ``mfswarm
reevaluate``) and reports the paper's Table 1 figures:

* reproducibility = elites after re-filing / elites before (the paper: 724 / 1957 = 37.0 % for
  its 5-evaluation repertoire),
* the corrected QD-score and coverage (of the re-filed repertoire), beside the stored ones,
* retained (elites whose fresh mean stays in their cell), and
* wall time of the evolution and of the re-filing (seconds; the machine's load is recorded).

Runs live in ``--work`` (default ``bench/runs/noise``): a finished run and its re-filing are
reused, an interrupted one is resumed, so strategies can be run one at a time (``--strategies
adaptive``) and the table assembled afterwards. Results: ``bench/results/noise_strategies.json``
(written atomically; entries of strategies not run this time are kept).

A strategy is ``NAME`` or ``NAME:key=value,key=value`` (e.g. ``archive-sampling:depth=8``);
its label in the results is the spec text.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: The paper's Table 1, 5-evaluation repertoire re-evaluated with 100 simulations.
PAPER = {"elites_before": 1957, "elites_after_100": 724, "reproducibility_pct": 37.0,
         "source": "Engebraaten et al. 2020, Table 1 (5-evaluation repertoire, 100 sims)"}
GOAL_PCT = 70.0
BUDGETS = {"small": (100, 100, 20, 5), "medium": (200, 200, 50, 5), "paper": (200, 200, 200, 5)}
DEFAULT_STRATEGIES = "plain,adaptive,deep-grid,archive-sampling"


def parse_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """``NAME[:k=v,...]`` -> (name, params) with ints and floats parsed."""
    name, _, rest = spec.partition(":")
    params: dict[str, Any] = {}
    for part in filter(None, rest.split(",")):
        k, sep, v = part.partition("=")
        if not sep:
            raise SystemExit(f"bench_noise: bad strategy parameter {part!r} in {spec!r} "
                             "(expected key=value)")
        params[k.strip().replace("-", "_")] = float(v) if "." in v else int(v)
    return name.strip(), params


def _label_dir(spec: str) -> str:
    return spec.replace(":", "__").replace(",", "_").replace("=", "-")


def run_one(spec: str, *, scenario: str, budget: tuple[int, int, int, int], seed: int,
            refile: int, refile_seed: int, work: Path, progress: bool) -> dict[str, Any]:
    """Evolve (or reuse / resume) one strategy's run and re-file it; the result entry."""
    from repertoires.evolve import CHECKPOINT, REPERTOIRE, SUMMARY, evolve
    from repertoires.reevaluate import reevaluate
    from repertoires.repertoire import Repertoire, atomic_write

    noise, params = parse_spec(spec)
    init, batch, generations, evals = budget
    d = work / _label_dir(spec)
    run_dir = d / "run"
    if not (run_dir / REPERTOIRE).exists():
        kw = dict(init=init, batch=batch, generations=generations, evals=evals, seed=seed,
                  noise=noise, noise_params=params, progress=progress, figure=True)
        if (run_dir / CHECKPOINT).exists():
            evolve(run_dir, resume=True, **kw)
        else:
            evolve(run_dir, scenario, **kw)
    rep = Repertoire.load(run_dir / REPERTOIRE)
    summary = json.loads((run_dir / SUMMARY).read_text())
    cache = d / f"refile{refile}_seed{refile_seed}.json"
    if cache.exists() and json.loads(cache.read_text()).get("repertoire_id") == rep.repertoire_id:
        rf = json.loads(cache.read_text())
    else:
        t0 = time.perf_counter()
        load0 = os.getloadavg()[0]
        new, report = reevaluate(rep, refile, seed=refile_seed, progress=progress)
        rf = {"repertoire_id": rep.repertoire_id, "report": report.as_dict(),
              "coverage_after_pct": 100 * new.coverage, "wall_s": time.perf_counter() - t0,
              "load_average_1min_before": round(load0, 2),
              "load_average_1min_after": round(os.getloadavg()[0], 2)}
        text = (json.dumps(rf, indent=2) + "\n").encode()
        atomic_write(cache, lambda f: f.write(text))
    r = rf["report"]
    tot = summary["totals"]
    nev = rep.elites.n_evals
    return {
        "strategy": spec, "noise": noise, "params": summary["config"].get("noise_params", {}),
        "budget_simulations": summary.get("budget_simulations"),
        "simulations": tot["simulations"], "resimulations": tot.get("resimulations", 0),
        "genomes": tot["genomes"], "generations_run": summary.get("generations_run"),
        "evolve_wall_s": round(tot["wall_s"], 1), "evolve_eval_s": round(tot["eval_s"], 1),
        "elites_before": r["elites_before"], "qd_before": round(r["qd_before"], 3),
        "coverage_before_pct": round(100 * rep.coverage, 3),
        "elite_sims_median": float(sorted(nev.tolist())[len(nev) // 2]) if len(nev) else 0.0,
        "elite_sims_min_max": [int(nev.min()), int(nev.max())] if len(nev) else [0, 0],
        "refile_evals": refile, "refile_seed": refile_seed,
        "elites_after": r["elites_after"],
        "reproducibility_pct": round(100 * r["elites_after"] / r["elites_before"], 2)
        if r["elites_before"] else 0.0,
        "retained": r["retained"], "retained_pct": round(r["retained_pct"], 2),
        "qd_after": round(r["qd_after"], 3),
        "coverage_after_pct": round(rf["coverage_after_pct"], 3),
        "mean_shift": [round(x, 4) for x in r["mean_shift"]],
        "refile_wall_s": round(rf["wall_s"], 1),
        "repertoire_id": rep.repertoire_id, "run_dir": str(run_dir),
    }


def format_table(rows: list[dict[str, Any]]) -> str:
    """The comparison as a markdown table."""
    head = ("| strategy | sims (re-eval) | elites before | QD before | elites after | "
            "reproducibility | corrected QD | coverage after | evolve wall |")
    out = [head, "|" + "---|" * 9]
    for r in rows:
        out.append(f"| {r['strategy']} | {r['simulations']:,} ({r['resimulations']:,}) | "
                   f"{r['elites_before']} | {r['qd_before']:.1f} | {r['elites_after']} | "
                   f"{r['reproducibility_pct']:.1f} % | {r['qd_after']:.1f} | "
                   f"{r['coverage_after_pct']:.2f} % | {r['evolve_wall_s'] / 60:.1f} min |")
    out.append(f"| paper (5 evals, Table 1) | 201,000 (0) | {PAPER['elites_before']} | | "
               f"{PAPER['elites_after_100']} | {PAPER['reproducibility_pct']} % | | | |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(prog="bench_noise", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget", choices=sorted(BUDGETS), default="paper",
                    help="init, batch, generations, evals: small 100/100/20/5, medium "
                         "200/200/50/5, paper 200/200/200/5 (default)")
    ap.add_argument("--strategies", default=DEFAULT_STRATEGIES,
                    help="strategies separated by commas, each NAME or NAME:key=value,... "
                         f"(default {DEFAULT_STRATEGIES})")
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--seed", type=int, default=0, help="evolution seed (default 0)")
    ap.add_argument("--refile", type=int, default=100, help="fresh simulations per elite")
    ap.add_argument("--refile-seed", type=int, default=1)
    ap.add_argument("--work", default=str(ROOT / "bench" / "runs" / "noise"),
                    help="run directories (kept, reused, resumed)")
    ap.add_argument("--result", default=str(ROOT / "bench" / "results" / "noise_strategies.json"))
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    import numba

    from repertoires.repertoire import atomic_write

    specs = _split_specs(a.strategies)
    work = Path(a.work) / f"{a.scenario}-{a.budget}-seed{a.seed}"
    rows = []
    for spec in specs:
        rows.append(run_one(spec, scenario=a.scenario, budget=BUDGETS[a.budget], seed=a.seed,
                            refile=a.refile, refile_seed=a.refile_seed, work=work,
                            progress=not a.quiet and sys.stderr.isatty()))
        if not a.quiet:
            print(format_table(rows[-1:]).splitlines()[-2], flush=True)
    result = Path(a.result)
    old: dict[str, Any] = {}
    if result.exists():
        try:
            old = json.loads(result.read_text())
        except ValueError:
            old = {}
    key = f"{a.scenario}/{a.budget}/seed{a.seed}/refile{a.refile}"
    runs = dict(old.get("runs", {}))
    entries = {r["strategy"]: r for r in runs.get(key, {}).get("strategies", [])}
    entries.update({r["strategy"]: r for r in rows})
    runs[key] = {"scenario": a.scenario, "budget": dict(zip(("init", "batch", "generations",
                                                               "evals"), BUDGETS[a.budget],
                                                              strict=True)),
                 "seed": a.seed, "refile_evals": a.refile, "refile_seed": a.refile_seed,
                 "strategies": list(entries.values()),
                 "date": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
                 "load_average_1min": round(os.getloadavg()[0], 2),
                 "machine": {"cpus": os.cpu_count(), "numba_threads": numba.get_num_threads(),
                             "python": platform.python_version()}}
    out = {"benchmark": "noise_strategies", "paper": PAPER, "goal_reproducibility_pct": GOAL_PCT,
           "runs": runs}
    text = (json.dumps(out, indent=2) + "\n").encode()
    atomic_write(result, lambda f: f.write(text))
    if not a.quiet:
        print(format_table(list(entries.values())))
        print(f"written {result}")
    return 0


def _split_specs(text: str) -> list[str]:
    """Split ``a,b:x=1,y=2,c`` into specs: a comma followed by ``key=`` continues the previous
    strategy's parameters."""
    out: list[str] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if out and "=" in part and ":" not in part and ":" in out[-1]:
            out[-1] += "," + part
        else:
            out.append(part)
    return out


if __name__ == "__main__":
    sys.exit(main())
