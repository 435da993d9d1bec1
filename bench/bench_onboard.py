"""Onboard node capacity: N nodes in one process (`mfswarm onboard --sim N`), flying, in real
time; CPU of that process per node per simulated second.

    python bench/bench_onboard.py [--nodes 100] [--seconds 30]

The vehicles are `mfswarm sim` (its own process, default telemetry rates to every node). The swarm
network is a multicast group on loopback (`--swarm udpmcast:...`), the shape of a mesh radio that
presents the swarm as one broadcast segment, so the kernel does the fan-out and the measurement is
the nodes' own cost, not a Python radio's. A ground-station member arms, takes off, selects and
engages every node through the swarm; then the nodes' process is measured for --seconds while
all fly. Writes bench/results/onboard.json.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def cpu_seconds(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024
    return 0.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=100)
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/onboard.json")
    a = ap.parse_args()
    from onboard.repfile import read_flight_repertoire
    from sim.bench import write_json_atomic
    from sim.flighttest import (
        ENGAGE,
        ONBOARD,
        SELECT,
        Gcs,
        M,
        free_port,
        in_companion_mode,
        mfswarm,
        stop,
        sweep,
    )
    from sim.simprocess import draw_port_base

    n = a.nodes
    rep_path = str(ROOT / "repertoires/frontiers2020-published.npz")
    rep = read_flight_repertoire(rep_path)
    base = draw_port_base(n)
    mport = free_port()
    group = "239.255.14.60"
    sim = mfswarm("sim", "--vehicles", str(n), "--port-base", str(base), "--gcs", "none",
                  "--radio-telemetry-hz", "0", "--quiet", "--scenario", "frontiers2020")
    nodes = mfswarm("onboard", "--sim", str(n), "--port-base", str(base), "--repertoire",
                    rep_path, "--swarm", f"udpmcast:{group}:{mport}:127.0.0.1")
    gcs = Gcs(free_port(), mport, mcast_group=group)
    result: dict = {"benchmark": "onboard", "nodes": n}
    try:
        gcs.wait(lambda: len({s for (s, c, t) in gcs.latest if c == ONBOARD and t == "HEARTBEAT"})
                 == n and len(gcs.vehicle_addr) == n, 120, "every node and vehicle")
        nan = float("nan")
        for command, params in ((M.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
                                (M.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, nan, nan, nan, 20.0))):
            gcs.command_swarm(0, 1, command, *params)
            gcs.poll(2.0)
        gcs.wait(lambda: all(getattr(gcs.latest.get((s, 1, "GLOBAL_POSITION_INT")),
                                     "relative_alt", 0) > 15000 for s in range(1, n + 1)),
                 120, "all airborne")
        sweep(gcs, n, SELECT, rep.resolve("HHH"), rep.repertoire_id, timeout=120,
              since=len(gcs.log))
        sweep(gcs, n, ENGAGE, 1, timeout=120, since=len(gcs.log))
        gcs.poll(3.0)
        mark = len(gcs.log)
        c0, t0 = cpu_seconds(nodes.pid), time.time()
        sim0 = cpu_seconds(sim.pid)
        gcs.wait(lambda: False if time.time() - t0 < a.seconds else True, a.seconds + 5,
                 "measurement window")
        c1, t1 = cpu_seconds(nodes.pid), time.time()
        sim1 = cpu_seconds(sim.pid)
        window = gcs.log[mark:]
        hb = sum(1 for _, _, m in window if m.get_type() == "HEARTBEAT"
                 and m.get_srcComponent() == ONBOARD)
        problems = [m.text for _, _, m in window if m.get_type() == "STATUSTEXT"
                    and any(w in m.text for w in ("LOST", "Failsafe", "vehicle left"))]
        offboard = sum(in_companion_mode(gcs, s) for s in range(1, n + 1))
        frac = (c1 - c0) / (t1 - t0)
        result.update({
            "window_s": t1 - t0,
            "nodes_process_cpu_fraction_of_one_core": frac,
            "cpu_ms_per_node_per_simulated_s": 1e3 * frac / n,
            "nodes_process_rss_mb": rss_mb(nodes.pid),
            "simulator_cpu_fraction": (sim1 - sim0) / (t1 - t0),
            "node_heartbeats_per_node_per_s": hb / n / (t1 - t0),
            "vehicles_in_offboard_at_end": offboard,
            "link_or_failsafe_messages": len(problems),
            "real_time": frac < 1.0 and not problems and offboard == n,
            "load_average_1min": os.getloadavg()[0],
            "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        })
    finally:
        stop(nodes)
        stop(sim)
        gcs.close()
    write_json_atomic(a.out, result)
    for k, v in result.items():
        print(f"{k:40s} {v:.3f}" if isinstance(v, float) else f"{k:40s} {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
