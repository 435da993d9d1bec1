"""Lockstep flight speed side by side: this tree against another revision, alternating.

    python bench/bench_lockstep_ab.py [--base main] [--pairs 3] [--duration 200]

Each run is the closed-loop tests' flight (:func:`sim.flighttest.fly`: ten vehicles, ``sim
--lockstep --speed max`` and ``onboard --sim 10 --lockstep`` as real processes, a ground station
taking off, selecting and engaging HHH, then ``--duration`` simulated seconds in OFFBOARD), in a
subprocess started from the tree's root, so that it imports that tree's code. The base revision
is exported (``git archive``) to a temporary directory with its own numba cache, warmed by one
flight that is not counted. Runs alternate A B, B A, ... so that a change of the machine's load
falls on both sides; the load average is recorded with each. Measured: wall seconds from the
start of the processes to the end of the flight, and the simulator's own rate (simulated
seconds per wall second once every node joined, ``lockstep.sim_s_per_wall_s`` of its
``--stats``). The speed-up is base wall / this tree's wall, per pair and over the means.
Results: bench/results/lockstep_ab.json (atomically).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from statistics import mean

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mfbase.atomic import write_json_atomic  # noqa: E402
from sim.bench import baseline_tree  # noqa: E402

#: One flight, run with the tree as the working directory (its code first on sys.path).
FLIGHT = """
import json, os, sys, tempfile, time
from pathlib import Path
sys.path.insert(0, os.getcwd())
from sim import flighttest as ft
with tempfile.TemporaryDirectory() as tmp:
    stats = Path(tmp) / "sim.json"
    load = os.getloadavg()[0]
    t0 = time.monotonic()
    r = ft.fly(10, "max", "repertoires/frontiers2020-published.npz", ft.HHH_CELL, seed=3,
               emitter=3, duration_s=float(sys.argv[1]), sim_args=("--stats", str(stats)))
    wall = time.monotonic() - t0
    st = json.loads(stats.read_text())
print(json.dumps({"wall_s": round(wall, 2), "sim_time_s": st["sim_time_s"],
                  "sim_s_per_wall_s": st["lockstep"]["sim_s_per_wall_s"],
                  "sim_cpu_s": st["cpu_time_s"], "left": len(st["lockstep"]["left"]),
                  "loadavg_before": round(load, 2),
                  "loadavg_after": round(os.getloadavg()[0], 2)}))
"""


def run(tree: Path, duration_s: float) -> dict:
    """One flight from ``tree`` (module docstring); its figures."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tree / ".numba_cache")}
    out = subprocess.run([sys.executable, "-c", FLIGHT, str(duration_s)], cwd=tree, env=env,
                         capture_output=True, text=True, timeout=1800)
    if out.returncode != 0:
        raise SystemExit(f"bench_lockstep_ab: the flight from {tree} failed:\n{out.stderr}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--base", default="main", help="the revision to compare with (main)")
    ap.add_argument("--pairs", type=int, default=3, help="alternating pairs (3)")
    ap.add_argument("--duration", type=float, default=200.0,
                    help="simulated seconds in OFFBOARD per flight (200)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/lockstep_ab.json")
    a = ap.parse_args()
    if a.pairs < 1 or a.duration <= 0:
        raise SystemExit("bench_lockstep_ab: --pairs must be >= 1 and --duration > 0")
    head = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=ROOT, check=True,
                          capture_output=True, text=True).stdout.strip()
    with tempfile.TemporaryDirectory() as tmp:
        base_tree = baseline_tree(a.base, ROOT, Path(tmp))  # sim.bench's git-archive export
        base_sha = base_tree.name
        sides = {"base": base_tree, "new": ROOT}
        print(f"warming: base {base_sha}, new {head}", flush=True)
        for tree in sides.values():
            run(tree, 20.0)  # numba caches, imports: not counted
        runs: dict[str, list[dict]] = {"base": [], "new": []}
        for i in range(a.pairs):
            for side in (("base", "new") if i % 2 == 0 else ("new", "base")):
                r = run(sides[side], a.duration)
                runs[side].append(r)
                print(f"pair {i + 1} {side}: {r['wall_s']:.1f} s wall, {r['sim_time_s']:.0f} "
                      f"simulated s, sim rate {r['sim_s_per_wall_s']:.1f}x, load "
                      f"{r['loadavg_before']:.1f}", flush=True)
    pairs = [round(b["wall_s"] / n["wall_s"], 3) for b, n in zip(runs["base"], runs["new"])]
    wb, wn = mean([r["wall_s"] for r in runs["base"]]), mean([r["wall_s"] for r in runs["new"]])
    res = {"base": base_sha, "new": head, "duration_s": a.duration, "pairs": a.pairs,
           "cpus": os.cpu_count(), "runs": runs, "speedup_per_pair": pairs,
           "mean_wall_s": {"base": round(wb, 2), "new": round(wn, 2)},
           "speedup_of_means": round(wb / wn, 3),
           "rate_speedup_of_means": round(
               mean([r["sim_s_per_wall_s"] for r in runs["new"]])
               / mean([r["sim_s_per_wall_s"] for r in runs["base"]]), 3)}
    print(f"speed-up (base wall / new wall): pairs {pairs}, of the means "
          f"{res['speedup_of_means']:.2f}x ({wb:.1f} s -> {wn:.1f} s); simulator rate "
          f"{res['rate_speedup_of_means']:.2f}x", flush=True)
    write_json_atomic(a.out, res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
