"""Benchmark of the ground station with 250 simulated vehicles.

``mfswarm sim --vehicles 250 --speed 1`` runs as a separate process streaming its default
telemetry (about 33 messages/s per vehicle, ~8000/s in all) to the GCS, which runs in this process
under Textual's headless test driver at 120 x 40 (everything but the terminal write: decoding,
the model, the widgets and the compositor). The GCS is also a member of the swarm radio. After a
warm-up until every vehicle is in the table, it measures, per view (fleet table, map):

* the update time per refresh: the wall time of ``GcsApp.refresh_view`` (model -> widgets), p50,
  p95 and max [ms], its CPU time (p50, p95 [ms]; robust on a loaded machine), and the CPU time of
  the whole process per refresh period (decoding, model, widgets, rendering) [ms];
* the map's full redraw time (braille canvas, 250 vehicles, trails, links, shading) [ms];
* CPU use of this process (the GCS alone; the simulator is another process) [cores];
* resident memory: current and peak [MB].

Goals: <= 100 ms per refresh, <= 0.5 core, < 400 MB. Writes ``bench/results/gcs.json``
atomically (temp file + rename).

    python bench/bench_gcs.py [--vehicles 250] [--seconds 15]
"""

from __future__ import annotations

import argparse
import asyncio
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs.app import GcsApp  # noqa: E402
from gcs.cli import PUBLISHED_REPERTOIRE  # noqa: E402
from gcs.link import parse_url  # noqa: E402
from mfbase.atomic import write_json_atomic  # noqa: E402
from repertoires.repertoire import Repertoire  # noqa: E402
from sim.flighttest import free_port as free_udp_port  # noqa: E402
from sim.simprocess import SimProcess  # noqa: E402

GOALS = {"refresh_ms": 100.0, "cpu_cores": 0.5, "rss_mb": 400.0}


def rss_mb() -> tuple[float, float]:
    """(current, peak) resident set size of this process [MB]."""
    cur = peak = 0.0
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                cur = int(line.split()[1]) / 1024
            elif line.startswith("VmHWM:"):
                peak = int(line.split()[1]) / 1024
    return cur, peak


def percentile(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(q * (len(s) - 1))))]


async def measure(app: GcsApp, pilot, view: str, seconds: float) -> dict:  # noqa: ANN001
    await pilot.press({"fleet": "1", "map": "2", "repertoire": "3"}[view])
    await pilot.pause(1.0)
    app.refresh_ms.clear()
    app.refresh_cpu_ms.clear()
    the_map = app.query_one("#map")
    the_map.draw_ms.clear()
    rx0 = app.link.stats.frames
    c0, w0 = time.process_time(), time.monotonic()
    await asyncio.sleep(seconds)
    c1, w1 = time.process_time(), time.monotonic()
    ms = list(app.refresh_ms)
    cpu_ms = list(app.refresh_cpu_ms)
    draw = list(the_map.draw_ms)
    cpu = (c1 - c0) / (w1 - w0)
    cur, peak = rss_mb()
    return {
        "view": view,
        "seconds": round(w1 - w0, 2),
        "refreshes": len(ms),
        "refresh_ms_p50": round(percentile(ms, 0.5), 2),
        "refresh_ms_p95": round(percentile(ms, 0.95), 2),
        "refresh_ms_max": round(max(ms) if ms else float("nan"), 2),
        "refresh_cpu_ms_p50": round(percentile(cpu_ms, 0.5), 2),
        "refresh_cpu_ms_p95": round(percentile(cpu_ms, 0.95), 2),
        "map_draw_ms_p50": round(percentile(draw, 0.5), 2) if draw else None,
        "map_draw_ms_p95": round(percentile(draw, 0.95), 2) if draw else None,
        "cpu_ms_per_refresh_period": round(cpu * app.refresh_s * 1000, 1),
        "cpu_cores": round(cpu, 3),
        "rx_packets_per_s": round((app.link.stats.frames - rx0) / (w1 - w0)),
        "rss_mb": round(cur, 1),
        "rss_peak_mb": round(peak, 1),
    }


async def run(vehicles: int, seconds: float) -> dict:
    port = free_udp_port()
    sim = SimProcess(vehicles=vehicles, gcs_port=port, speed=1).start()
    base = sim.base
    rep = Repertoire.load(PUBLISHED_REPERTOIRE)
    tmp = Path(tempfile.mkdtemp(prefix="bench-gcs-"))
    app = GcsApp(endpoint=parse_url(f"udpin:127.0.0.1:{port}"),
                 swarm_endpoint=parse_url(f"udpout:127.0.0.1:{base}"), repertoire=rep,
                 tlog_path=tmp / "bench.tlog", audit_path=tmp / "bench.audit.jsonl")
    results: list[dict] = []
    try:
        async with app.run_test(size=(120, 40)) as pilot:
            t0 = time.monotonic()
            while len(app.fleet) < vehicles and time.monotonic() - t0 < 30:
                await pilot.pause(0.2)
            warm = time.monotonic() - t0
            await pilot.pause(2.0)
            for view in ("fleet", "map"):
                results.append(await measure(app, pilot, view, seconds))
            tlog_packets = app.tlog.packets
    finally:
        sim.stop()
    return {"vehicles": vehicles, "heard": len(app.fleet), "warmup_s": round(warm, 2),
            "tlog_packets": tlog_packets, "views": results}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--vehicles", type=int, default=250)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "gcs.json")
    args = ap.parse_args()
    res = asyncio.run(run(args.vehicles, args.seconds))
    worst = {
        "refresh_ms": max(max(v["refresh_ms_p95"], v["map_draw_ms_p95"] or 0.0)
                          for v in res["views"]),
        "cpu_cores": max(v["cpu_cores"] for v in res["views"]),
        "rss_mb": max(v["rss_peak_mb"] for v in res["views"]),
    }
    res.update(goals=GOALS, worst=worst,
               meets_goals={k: worst[k] <= GOALS[k] for k in GOALS},
               machine={"python": platform.python_version(), "cpus": os.cpu_count(),
                        "platform": platform.platform()},
               date=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    print(f"{'view':<8} {'refresh p50/p95/max ms':>24} {'map draw p50/p95':>17} "
          f"{'cpu ms/period':>14} {'cores':>6} {'rx/s':>6} {'RSS MB':>7}")
    for v in res["views"]:
        draw = (f"{v['map_draw_ms_p50']:.1f}/{v['map_draw_ms_p95']:.1f}"
                if v["map_draw_ms_p50"] is not None else "-")
        print(f"{v['view']:<8} {v['refresh_ms_p50']:>8.1f}/{v['refresh_ms_p95']:.1f}/"
              f"{v['refresh_ms_max']:<8.1f} {draw:>17} {v['cpu_ms_per_refresh_period']:>14.1f} "
              f"{v['cpu_cores']:>6.2f} {v['rx_packets_per_s']:>6} {v['rss_peak_mb']:>7.1f}")
    print(f"goals met: {res['meets_goals']}")
    write_json_atomic(args.out, res, indent=1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
