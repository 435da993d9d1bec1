"""Batch simulator benchmark: ``python bench/bench_sim.py [--scenario default]``.

Prints simulations/s over all cores, the single-thread breakdown and the speed-up over the
kernel of commit 3aeefc6 measured side by side (alternating pairs) in the same run; writes
``bench/results/sim.json``. Same as ``mfswarm bench sim``.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mfbase.errors import MfswarmError  # noqa: E402
from sim.bench import BASELINE_COMMIT, format_result, run_bench  # noqa: E402

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--genomes", type=int, default=200)
    ap.add_argument("--evals", type=int, default=5)
    ap.add_argument("--out", default="bench/results/sim.json")
    ap.add_argument("--baseline", default=BASELINE_COMMIT, metavar="COMMIT",
                    help="kernel to measure side by side (default %(default)s)")
    ap.add_argument("--no-baseline", action="store_true", help="the current kernel alone")
    ap.add_argument("--pairs", type=int, default=5, help="alternating old/new pairs (5)")
    a = ap.parse_args()
    try:
        r = run_bench(a.scenario, a.genomes, a.evals, out=a.out,
                      baseline=None if a.no_baseline else a.baseline, pairs=a.pairs)
    except MfswarmError as exc:
        print(f"bench_sim: {exc}", file=sys.stderr)
        sys.exit(2)
    print(format_result(r))
