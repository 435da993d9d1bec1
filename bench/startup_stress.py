"""Flight start-up under load: how often does the closed-loop tests' swarm fail to come up?

    python bench/startup_stress.py [--runs 200] [--loops 2] [--base REV]

Each loop is one process that starts, ``--runs`` times over, the swarm of
``tests/test_closed_loop.py``'s first test (:func:`sim.flighttest.swarm`: ``mfswarm sim
--vehicles 10 --lockstep --speed max --autopilot px4,ardupilot`` and ``mfswarm onboard --sim 10
--lockstep``, real processes on loopback UDP), waits until every vehicle and node is heard,
arms and takes off all ten (:func:`sim.flighttest.takeoff_all`), and stops them. ``--loops``
such processes run at once, as the suite's xdist workers do, so each loop's port-0 sockets and
CPU load fall on the others. A failed start-up is recorded with its exception and what the
flight helpers printed (the processes' stderr tails, where the tree's helpers print them).

``--base REV`` runs the same loops on another revision first (exported with ``git archive``,
:func:`sim.bench.baseline_tree`; its own numba cache), then on this tree: the rate before and
after a change. The loop code below uses only ``swarm`` and ``takeoff_all``, which every
revision since lockstep has, so it runs inside older trees unchanged.

Measured on 2026-12-25 (2 cores, the loops' own load), ``--runs 200 --loops 2 --base f1088d6``:
at f1088d6, where the flight tests drew their port base from the ephemeral ports, **1 of 400**
start-ups failed exactly as the closed-loop test did once that day (``timed out after 60 s
waiting for 10 vehicles and their onboard nodes``; the simulator had exited with ``cannot bind
... Address already in use``), mean 6.0 s per start-up, load 2.4; with the bases below the
ephemeral ports (3522c06 on; measured at f5984f6), **0 of 400**, mean 5.5 s, load 3.2.

Prints the figures and writes (atomically) ``bench/results/startup_stress.json``, one entry per
tree measured (other entries are kept).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim.bench import baseline_tree, read_results, write_json_atomic  # noqa: E402

#: One loop, run with the tree as the working directory (its code first on sys.path): one JSON
#: line per start-up on stdout.
LOOP = """
import contextlib, io, json, os, sys, time, traceback
sys.path.insert(0, os.getcwd())
from sim.flighttest import swarm, takeoff_all
runs, loop = int(sys.argv[1]), int(sys.argv[2])
rep = os.path.join(os.getcwd(), "repertoires", "frontiers2020-published.npz")
for i in range(runs):
    seed = 1000 * loop + i
    err = io.StringIO()
    t0 = time.monotonic()
    try:
        with contextlib.redirect_stderr(err):
            with swarm(10, "max", "--repertoire", rep, "--seed", str(seed),
                       sim_args=("--seed", str(seed), "--emitter", "3",
                                 "--autopilot", "px4,ardupilot")) as (gcs, _base):
                takeoff_all(gcs, 10)
        failure = None
    except Exception as exc:
        failure = {"error": f"{type(exc).__name__}: {exc}", "printed": err.getvalue()[-4000:],
                   "traceback": traceback.format_exc()[-2000:]}
    print(json.dumps({"run": i, "seed": seed, "wall_s": round(time.monotonic() - t0, 2),
                      "failure": failure}), flush=True)
"""


def measure(tree: Path, runs: int, loops: int, cache: Path) -> dict:
    """``loops`` loops of ``runs`` start-ups each, at once, in ``tree``; their record."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "PYTHONUNBUFFERED": "1"}
    t0 = time.monotonic()
    procs = [subprocess.Popen([sys.executable, "-c", LOOP, str(runs), str(k)], cwd=tree,
                              env=env, stdout=subprocess.PIPE, text=True) for k in range(loops)]
    loads = []
    records: list[dict] = []
    for p in procs:
        out, _ = p.communicate()
        loads.append(os.getloadavg()[0])
        for line in out.splitlines():
            if line.startswith("{"):
                records.append(json.loads(line))
        if p.returncode != 0:
            raise SystemExit(f"startup_stress: a loop in {tree} exited with {p.returncode}")
    failures = [r for r in records if r["failure"] is not None]
    return {"start_ups": len(records), "failures": len(failures),
            "failure_records": failures, "loops": loops, "runs_per_loop": runs,
            "mean_start_up_wall_s": round(sum(r["wall_s"] for r in records)
                                          / max(1, len(records)), 2),
            "wall_s": round(time.monotonic() - t0, 1),
            "load_average_1min_at_loop_ends": [round(x, 2) for x in loads]}


def _revision(tree: Path) -> str:
    res = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                         capture_output=True, text=True)
    return res.stdout.strip() or "unknown"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=200, help="start-ups per loop (200)")
    ap.add_argument("--loops", type=int, default=2, help="loops running at once (2)")
    ap.add_argument("--base", help="also measure this revision, first (git archive)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "startup_stress.json")
    a = ap.parse_args(argv)
    if a.runs < 1 or a.loops < 1:
        ap.error("--runs and --loops must be at least 1")
    trees = []
    if a.base:
        base = baseline_tree(a.base)
        trees.append((f"{a.base} ({base.name})", base, base / ".numba_cache"))
    here_cache = Path(os.environ.get("NUMBA_CACHE_DIR", ROOT / ".numba_cache"))
    trees.append((f"this tree ({_revision(ROOT)})", ROOT, here_cache))
    data = read_results(a.out)
    for label, tree, cache in trees:
        print(f"{label}: {a.loops} loops x {a.runs} start-ups ...", flush=True)
        r = measure(tree, a.runs, a.loops, cache)
        r["date"] = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        data.setdefault("trees", {})[label] = r
        print(f"{label}: {r['failures']} of {r['start_ups']} start-ups failed "
              f"(mean {r['mean_start_up_wall_s']} s each, {r['wall_s']} s in all, load "
              f"{r['load_average_1min_at_loop_ends']})")
        for f in r["failure_records"]:
            print(f"  seed {f['seed']}: {f['failure']['error']}")
            print("    " + "\n    ".join(f["failure"]["printed"].splitlines()[-6:]))
    write_json_atomic(a.out, data)
    print(f"written {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
