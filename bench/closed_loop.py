"""Closed loop vs batch simulator: fly published primitives with `mfswarm sim` + `mfswarm onboard
--sim 10` (real processes, MAVLink over loopback UDP, accelerated time) and compare the
descriptors computed from the recorded telemetry with `sim.evaluate` of the same genome.

    python bench/closed_loop.py [--labels LLL,LHL,HHH,HLH] [--flights 10] [--speed 10]

Flight i flies emitter case i mod 5 with seed i (start positions, RSS noise, node draws), like
evaluation i of the batch simulator. Results are written after every flight (resumable) to
bench/results/closed_loop.json, and the table to docs/closed_loop.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from sim.bench import read_results, write_json_atomic  # noqa: E402

NAMES = ("exploration", "network", "localization")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repertoire", default=str(ROOT / "repertoires/frontiers2020-published.npz"))
    ap.add_argument("--labels", default="LLL,LHL,HHH,HLH")
    ap.add_argument("--flights", type=int, default=10)
    ap.add_argument("--speed", type=float, default=10.0)
    ap.add_argument("--batch-runs", type=int, default=200)
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/closed_loop.json")
    a = ap.parse_args()
    from onboard.repfile import read_flight_repertoire
    from sim import evaluate
    from sim.flightlog import flight_descriptors
    from sim.flighttest import fly

    rep = read_flight_repertoire(a.repertoire)
    res = read_results(a.out)
    res.setdefault("flights", {})
    res.update({"repertoire": a.repertoire, "speed": a.speed, "vehicles": 10})
    for label in a.labels.split(","):
        flights = res["flights"].setdefault(label, [])
        for i in range(len(flights), a.flights):
            t = time.time()
            try:
                r = fly(10, a.speed, a.repertoire, label, seed=i, emitter=i % 5)
            except AssertionError as exc:
                print(f"{label} flight {i}: FAILED ({exc}); retrying once", flush=True)
                r = fly(10, a.speed, a.repertoire, label, seed=i, emitter=i % 5)
            d = flight_descriptors(r["log"], r["scenario"])
            problems = [m.text for _, _, m in r["gcs"].log if m.get_type() == "STATUSTEXT"
                        and any(w in m.text for w in ("LOST", "vehicle left", "Failsafe"))]
            flights.append({"seed": i, "emitter": i % 5, "descriptors": d.tolist(),
                            "wall_s": time.time() - t, "problems": problems})
            write_json_atomic(a.out, res)
            print(f"{label} flight {i}: {np.round(d, 3)} ({time.time() - t:.0f} s)", flush=True)
        if "batch" not in res or label not in res["batch"]:
            flat = rep.resolve(label)
            from mfbase.scenario import Scenario

            scn = Scenario.from_yaml(rep.scenario_yaml)
            ev = evaluate(rep.genome_of(flat), scn, evals=a.batch_runs, seed=12345)
            res.setdefault("batch", {})[label] = {
                "runs": a.batch_runs, "mean": ev.descriptors[0].tolist(),
                "std": ev.descriptor_std[0].tolist()}
            write_json_atomic(a.out, res)
    write_table(res, ROOT / "docs/closed_loop.md")
    return 0


def write_table(res: dict, path: Path) -> None:
    lines = ["| primitive | descriptor | closed loop (mean ± std, n) | batch (mean ± std) | "
             "difference / batch std |", "|---|---|---|---|---|"]
    for label, flights in res["flights"].items():
        if not flights or label not in res.get("batch", {}):
            continue
        d = np.array([f["descriptors"] for f in flights])
        b = res["batch"][label]
        for i, n in enumerate(NAMES):
            diff = (d[:, i].mean() - b["mean"][i]) / max(b["std"][i], 1e-9)
            lines.append(f"| {label} | {n} | {d[:, i].mean():.3f} ± {d[:, i].std():.3f} "
                         f"(n={len(d)}) | {b['mean'][i]:.3f} ± {b['std'][i]:.3f} | "
                         f"{diff:+.2f} |")
    path.parent.mkdir(parents=True, exist_ok=True)
    head = path.read_text().split("<!-- table -->")[0] if path.exists() else (
        "# Closed loop vs batch simulator\n\n")
    path.write_text(head + "<!-- table -->\n" + "\n".join(lines) + "\n")


if __name__ == "__main__":
    sys.exit(main())
