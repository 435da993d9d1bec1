"""``mfswarm bench``: the project's benchmarks, printing their figures and writing
``bench/results/*.json``."""

from __future__ import annotations

import argparse
import importlib
import sys


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark and write bench/results/NAME.json",
                       description="Benchmarks (figures printed and written to "
                       "bench/results/NAME.json): sim = batch simulator throughput and breakdown;"
                       " evolve = a MAP-Elites run at the paper budget; mavsim = MAVLink "
                       "simulator capacity.")
    p.add_argument("name", choices=("sim", "evolve", "mavsim"), help="which benchmark")
    p.add_argument("--scenario", default="default", help="scenario (default: default)")
    p.add_argument("--genomes", type=int, default=200, help="sim: genomes per batch (200)")
    p.add_argument("--evals", type=int, default=5, help="sim: evaluations per genome (5)")
    p.add_argument("--out", default=None, help="result file (default bench/results/NAME.json)")
    p.add_argument("rest", nargs=argparse.REMAINDER,
                   help="evolve / mavsim: further flags passed to bench/bench_NAME.py")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.name == "sim":
        from sim.bench import format_result, run_bench

        r = run_bench(args.scenario, genomes=args.genomes, evals=args.evals,
                      out=args.out or "bench/results/sim.json")
        print(format_result(r))
        return 0
    module = {"evolve": "repertoires.bench_evolve", "mavsim": "sim.mavsim.bench"}[args.name]
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError:
        print(f"mfswarm bench {args.name}: not available in this build ({module})",
              file=sys.stderr)
        return 2
    return int(mod.main(args.rest or []) or 0)
