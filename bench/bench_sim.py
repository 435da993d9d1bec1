"""Batch simulator benchmark: ``python bench/bench_sim.py [--scenario default]``.

Prints simulations/s over all cores and the single-thread breakdown; writes
``bench/results/sim.json``. Same as ``mfswarm bench sim``.
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim.bench import format_result, run_bench  # noqa: E402

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--genomes", type=int, default=200)
    ap.add_argument("--evals", type=int, default=5)
    a = ap.parse_args()
    print(format_result(run_bench(a.scenario, a.genomes, a.evals)))
