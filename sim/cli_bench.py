"""``mfswarm bench``: the project's benchmarks, printing their figures and writing
``bench/results/*.json``.

``bench sim`` is library code (:mod:`sim.bench`). The others run ``bench/bench_NAME.py``, which
measure a source checkout and record into its ``bench/results/``: they are not part of the
installed package (``bench/`` is no package, the wheel has none), so the dependency goes one way,
the scripts import the packages and the packages never import the scripts. This command only
*finds* them, through :func:`checkout_bench_dir`: in the checkout mfswarm runs from (a clone,
``pip install -e .``), else a one-line error saying so.
"""

from __future__ import annotations

import argparse
import runpy
import sys
from pathlib import Path

from mfbase.errors import MfswarmError

#: Where mfswarm's packages sit: a source checkout's root, or site-packages when installed.
_PACKAGE_ROOT = Path(__file__).resolve().parents[1]
#: The benchmark scripts ``mfswarm bench NAME`` runs (all but ``sim``).
SCRIPTS = ("evolve", "mavsim", "onboard", "gcs")


def checkout_bench_dir(name: str | None = None) -> Path:
    """The ``bench/`` folder of the source checkout mfswarm runs from (checked: the root holds
    mfswarm's ``pyproject.toml`` and ``bench/``, and ``bench/bench_NAME.py`` when ``name`` is
    given). An installed mfswarm has none: :class:`MfswarmError` naming the fix."""
    root = _PACKAGE_ROOT
    bench = root / "bench"
    project = root / "pyproject.toml"
    is_checkout = (bench.is_dir() and project.is_file()
                   and 'name = "mfswarm"' in project.read_text(encoding="utf-8", errors="replace"))
    if not is_checkout:
        what = f"bench/bench_{name}.py" if name else "bench/"
        raise MfswarmError(f"mfswarm bench{' ' + name if name else ''} runs {what} of a source "
                           f"checkout, and this mfswarm ({root}) is installed without one: clone "
                           "the repository, `pip install -e .` in it and run it from there")
    if name is not None and not (bench / f"bench_{name}.py").is_file():
        raise MfswarmError(f"{bench / f'bench_{name}.py'} not found: is the checkout complete?")
    return bench


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="run a benchmark and write bench/results/NAME.json",
                       description="Benchmarks (figures printed and written to "
                       "bench/results/NAME.json): sim = batch simulator throughput and breakdown;"
                       " evolve = a MAP-Elites run at the paper budget; mavsim = MAVLink "
                       "simulator capacity; onboard = onboard nodes per core; gcs = ground "
                       "station refresh with 250 vehicles. All but sim run bench/bench_NAME.py "
                       "of the source checkout mfswarm runs from (pass its flags after the "
                       "name).")
    p.add_argument("name", choices=("sim", *SCRIPTS),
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
    p.add_argument("--out", default=None, help="result file (default: the checkout's "
                   "bench/results/NAME.json; needed when mfswarm is installed without one)")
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
        if args.out is None:
            try:
                out = checkout_bench_dir() / "results" / "sim.json"
            except MfswarmError as exc:
                raise MfswarmError(f"bench sim: give --out FILE ({exc})") from None
        else:
            out = args.out
        r = run_bench(args.scenario, genomes=args.genomes, evals=args.evals, out=out,
                      baseline=baseline, pairs=args.pairs)
        print(format_result(r))
        return 0
    script = checkout_bench_dir(args.name) / f"bench_{args.name}.py"
    argv = sys.argv
    sys.argv = [str(script), *(args.rest or [])]
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:
        return int(exc.code or 0)
    finally:
        sys.argv = argv
    return 0
