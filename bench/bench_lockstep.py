"""Lockstep speed: an 830 s ten-vehicle flight commanded from an outside ground station, and the
rate of a lockstep swarm for 10, 50 and 100 vehicles.

    python bench/bench_lockstep.py [--skip-flight] [--rates 10,50,100] [--seed 3]

1. **The flight** (issue 12's goal): ``mfswarm sim --lockstep --speed max`` and ``mfswarm
   onboard --sim 10 --lockstep`` as real processes, commanded by a plain pymavlink ground
   station in this process on the swarm radio (:mod:`sim.flighttest`: arm and take off, the
   select sweep the GCS uses, engage), then 800 s of the primitive in OFFBOARD (about 830 s of
   simulated time in all). Measured: wall time from the start of the processes to the end of
   the flight, simulated time, failsafes and lost links (STATUSTEXT), and the flight's
   descriptors against the batch simulator's spread of the same genome (``sim.evaluate``, the
   closed-loop test's band: mean +- 3 std + 0.03).
2. **Rates**: a scripted lockstep flight (``sim --autostart 20``, ``onboard --primitive X
   --engage``, no ground station) of N vehicles; the simulator's own figure of simulated
   seconds per wall second once every node has joined (``lockstep.sim_s_per_wall_s`` in its
   ``--stats``), and its CPU seconds.

The machine's load average is recorded with each figure: the machine is shared, and a lockstep
flight is as fast as the CPU it gets. Results: bench/results/lockstep.json (atomically).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim.bench import read_results, write_json_atomic  # noqa: E402

REP = str(ROOT / "repertoires" / "frontiers2020-published.npz")
PROBLEMS = ("LOST", "left OFFBOARD", "Failsafe", "Lockstep:")


def flight(seed: int, emitter: int, primitive: str) -> dict:
    """The 830 s ten-vehicle flight (module docstring, 1)."""
    import numpy as np

    from onboard.repfile import read_flight_repertoire
    from sim import evaluate
    from sim.flightlog import flight_descriptors
    from sim.flighttest import fly

    with tempfile.TemporaryDirectory() as tmp:
        stats = Path(tmp) / "sim.json"
        load0 = os.getloadavg()
        t0 = time.monotonic()
        r = fly(10, "max", REP, primitive, seed=seed, emitter=emitter, duration_s=800.0,
                sim_args=("--stats", str(stats)))
        wall = time.monotonic() - t0
        st = json.loads(stats.read_text())
    d = flight_descriptors(r["log"], r["scenario"])
    rep = read_flight_repertoire(REP)
    ev = evaluate(rep.genome_of(r["flat"]), r["scenario"], evals=60, seed=1)
    mean, std = ev.descriptors[0], ev.descriptor_std[0]
    inside = np.abs(d - mean) <= 3.0 * std + 0.03
    problems = [m.text for _, _, m in r["gcs"].log if m.get_type() == "STATUSTEXT"
                and any(w in m.text for w in PROBLEMS)]
    ls = st["lockstep"]
    return {
        "vehicles": 10, "primitive": primitive, "seed": seed, "emitter": emitter,
        "wall_s": round(wall, 1), "sim_time_s": st["sim_time_s"],
        "sim_s_per_wall_s": round(st["sim_time_s"] / wall, 2),
        "goal_wall_s": 40.0, "goal_met": wall <= 40.0,
        "sim_cpu_s": st["cpu_time_s"], "sim_waiting_for_nodes_s": ls["waiting_wall_s"],
        "ticks_sent": ls["ticks_sent"], "physics_steps": st["physics_ticks"],
        "failsafes_and_losses": problems, "left": ls["left"],
        "descriptors": [round(float(x), 4) for x in d],
        "batch_mean": [round(float(x), 4) for x in mean],
        "batch_std": [round(float(x), 4) for x in std],
        "inside_spread": [bool(x) for x in inside],
        "loadavg_before": [round(x, 2) for x in load0],
        "loadavg_after": [round(x, 2) for x in os.getloadavg()],
    }


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (Linux /proc), nan if unknown."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rate(n: int, duration_s: float, seed: int) -> dict:
    """Simulated seconds per wall second of a scripted lockstep flight of ``n`` vehicles."""
    from sim.flighttest import HHH_CELL, mfswarm, stop
    from sim.simprocess import draw_port_base

    with tempfile.TemporaryDirectory() as tmp:
        stats = Path(tmp) / "sim.json"
        base = draw_port_base(n)
        load0 = os.getloadavg()
        sim = mfswarm("sim", "--vehicles", str(n), "--lockstep", "--speed", "max",
                      "--autostart", "20", "--seed", str(seed), "--port-base", str(base),
                      "--gcs", "none", "--radio-telemetry-hz", "0", "--duration",
                      str(duration_s), "--stats", str(stats), "--quiet")
        nodes = mfswarm("onboard", "--sim", str(n), "--lockstep", "--port-base", str(base),
                        "--repertoire", REP, "--primitive", HHH_CELL, "--engage", "--seed",
                        str(seed))
        try:
            # the CPU each process has used when the lockstep run starts (start-up: imports,
            # numba, binding) and at its end: the difference is the flight's
            start = None
            while sim.poll() is None:
                if start is None and stats.exists():
                    try:
                        st0 = json.loads(stats.read_text())
                    except ValueError:
                        st0 = {}
                    if st0.get("lockstep") and st0["lockstep"]["running_wall_s"] > 0:
                        start = (st0["sim_time_s"], st0["cpu_time_s"], cpu_s(nodes.pid))
                time.sleep(0.2)
            end_nodes = cpu_s(nodes.pid)
        finally:
            stop(nodes)
            stop(sim)
        st = json.loads(stats.read_text())
    ls = st["lockstep"]
    flown = st["sim_time_s"] - start[0] if start else float("nan")
    sim_cpu = st["cpu_time_s"] - start[1] if start else float("nan")
    node_cpu = end_nodes - start[2] if start else float("nan")
    return {"vehicles": n, "sim_time_s": st["sim_time_s"],
            "running_wall_s": ls["running_wall_s"], "sim_s_per_wall_s": ls["sim_s_per_wall_s"],
            "sim_cpu_ms_per_sim_s": round(1000 * sim_cpu / flown, 2),
            "nodes_cpu_ms_per_sim_s": round(1000 * node_cpu / flown, 2),
            "ticks_per_sim_s": round(ls["ticks_sent"] / st["sim_time_s"], 1),
            "sim_cpu_s": st["cpu_time_s"], "sim_waiting_for_nodes_s": ls["waiting_wall_s"],
            "participants": ls["participants"], "left": ls["left"],
            "loadavg_before": [round(x, 2) for x in load0],
            "loadavg_after": [round(x, 2) for x in os.getloadavg()]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-flight", action="store_true", help="only the rates")
    ap.add_argument("--rates", default="10,50,100", metavar="N,N,..",
                    help="swarm sizes for the rates ('' for none)")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--primitive", default="5,82,6", help="the flight's primitive (HHH)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/lockstep.json")
    a = ap.parse_args()
    res = read_results(a.out)
    res["cpus"] = os.cpu_count()
    if not a.skip_flight:
        f = flight(a.seed, 3, a.primitive)
        res["flight"] = f
        met = "met" if f["goal_met"] else "NOT met"
        print(f"flight: {f['sim_time_s']:.0f} simulated s in {f['wall_s']:.1f} wall s "
              f"({f['sim_s_per_wall_s']:.1f}x; goal <= 40 s: {met}), load "
              f"{f['loadavg_before'][0]:.1f}; problems {f['failsafes_and_losses']}; "
              f"descriptors {f['descriptors']} inside the batch spread: {f['inside_spread']}",
              flush=True)
        write_json_atomic(a.out, res)
    for n in [int(x) for x in a.rates.split(",") if x.strip()]:
        duration = {10: 200.0, 50: 60.0}.get(n, 30.0)
        r = rate(n, duration, a.seed)
        res.setdefault("rates", {})[str(n)] = r
        print(f"rate: {n} vehicles: {r['sim_s_per_wall_s']:.2f} simulated s per wall s "
              f"({r['sim_time_s']:.0f} s in {r['running_wall_s']:.1f} s; CPU per simulated s: "
              f"sim {r['sim_cpu_ms_per_sim_s']:.1f} ms, nodes {r['nodes_cpu_ms_per_sim_s']:.1f}"
              f" ms; load {r['loadavg_before'][0]:.1f})", flush=True)
        write_json_atomic(a.out, res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
