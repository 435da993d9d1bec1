"""``mfswarm bench``: the project's benchmarks, printing their figures and writing
``bench/results/*.json``."""

from __future__ import annotations

import argparse
import runpy
import sys
from pathlib import Path

from mfbase.errors import MfswarmError

BENCH_DIR = Path(__file__).resolve().parents[1] / "bench"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark and write bench/results/NAME.json",
                       description="Benchmarks (figures printed and written to "
                       "bench/results/NAME.json): sim = batch simulator throughput and breakdown;"
                       " evolve = a MAP-Elites run at the paper budget; mavsim = MAVLink "
                       "simulator capacity; onboard = onboard nodes per core; gcs = ground "
                       "station refresh with 250 vehicles. All but sim run bench/bench_NAME.py "
                       "(pass its flags after the name).")
    p.add_argument("name", choices=("sim", "evolve", "mavsim", "onboard", "gcs"),
                   help="which benchmark")
    _sim_flags(p)
    p.add_argument("rest", nargs=argparse.REMAINDER,
                   help="evolve / mavsim: further flags passed to bench/bench_NAME.py")
    p.set_defaults(func=run)


SIM_FLAGS = ("scenario", "genomes", "evals", "out", "baseline", "no_baseline", "pairs")


def _sim_flags(p: argparse.ArgumentParser) -> None:
    """The sim benchmark's flags, accepted before the name and (see ``run``) after it."""
    p.add_argument("--scenario", default="default", help="scenario (default: default)")
    p.add_argument("--genomes", type=int, default=200, help="sim: genomes per batch (200)")
    p.add_argument("--evals", type=int, default=5, help="sim: evaluations per genome (5)")
    p.add_argument("--out", default=None, help="result file (default bench/results/NAME.json)")
    p.add_argument("--baseline", default=None, metavar="COMMIT",
                   help="sim: the kernel to measure side by side with the current one "
                   "(default: 3aeefc6, the kernel before issue 13; needs git and a clone that "
                   "has the commit)")
    p.add_argument("--no-baseline", action="store_true",
                   help="sim: measure the current kernel alone (no side-by-side ratio)")
    p.add_argument("--pairs", type=int, default=5,
                   help="sim: alternating old/new pairs of the side-by-side run (5)")


def run(args: argparse.Namespace) -> int:
    if args.name == "sim":
        # REMAINDER swallows everything after the name: parse it here, so that
        # `bench sim --out F` (or --help) does what it says instead of running the default
        # benchmark and overwriting bench/results/sim.json
        if args.rest:
            sim_p = argparse.ArgumentParser(prog="mfswarm bench sim",
                                            description="batch simulator throughput")
            _sim_flags(sim_p)
            sim_p.set_defaults(**{k: getattr(args, k) for k in SIM_FLAGS})
            known, unknown = sim_p.parse_known_args(args.rest)
            if unknown:
                raise MfswarmError(f"bench sim: unrecognised arguments {' '.join(unknown)} "
                                   "(sim takes --scenario, --genomes, --evals, --out, "
                                   "--baseline, --no-baseline, --pairs)")
            for k, v in vars(known).items():
                setattr(args, k, v)
        from sim.bench import BASELINE_COMMIT, format_result, run_bench

        if args.pairs < 1:
            raise MfswarmError(f"bench sim: --pairs must be at least 1, got {args.pairs}")
        baseline = None if args.no_baseline else (args.baseline or BASELINE_COMMIT)
        r = run_bench(args.scenario, genomes=args.genomes, evals=args.evals,
                      out=args.out or "bench/results/sim.json", baseline=baseline,
                      pairs=args.pairs)
        print(format_result(r))
        return 0
    script = BENCH_DIR / f"bench_{args.name}.py"
    if not script.exists():
        raise MfswarmError(f"{script} not found: the benchmarks run from a source checkout")
    argv = sys.argv
    sys.argv = [str(script), *(args.rest or [])]
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:
        return int(exc.code or 0)
    finally:
        sys.argv = argv
    return 0
