"""Benchmark of ``mfswarm sim``: the largest swarm that keeps real time on at most one core.

For each N the simulator runs as a separate process at speed 1 with the default telemetry rates,
streaming to one GCS endpoint (a sink in this process that counts what arrives). N keeps real
time when the run has no overruns (never more than 5 physics ticks behind), a mean tick lag below
one physics period, its CPU use is below 0.9 of one core, and the sink receives >= 95 % of the
telemetry the default rates promise. Prints a table and writes ``bench/results/mavsim.json``
atomically (temp file + rename).

A second table repeats the run with one onboard member per vehicle (and a GCS) on the swarm
radio, whose cost grows as vehicles x members.

    python bench/bench_mavsim.py [--sizes 50,100,150,200,250] [--radio-sizes 10,25,50,75]
                                 [--seconds 15]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mfbase.atomic import write_json_atomic  # noqa: E402
from sim.mavsim.config import DEFAULT_RATES_HZ  # noqa: E402
from sim.simprocess import SimProcess  # noqa: E402

# messages/s per vehicle promised by the default rates (POSITION_TARGET only in OFFBOARD)
PER_VEHICLE_HZ = sum(v for k, v in DEFAULT_RATES_HZ.items() if k != "POSITION_TARGET_LOCAL_NED")


class Sink(threading.Thread):
    """Counts datagrams arriving on a UDP port."""

    def __init__(self) -> None:
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.count = 0
        self.stop = False

    def run(self) -> None:
        while not self.stop:
            try:
                self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                break
            self.count += 1


class RadioMembers(threading.Thread):
    """One radio member per vehicle (an onboard node, sysid i, compid 191) plus a GCS (255):
    each joins and sends a HEARTBEAT every second; arrivals are counted."""

    def __init__(self, n: int) -> None:
        super().__init__(daemon=True)
        from pymavlink.dialects.v20 import common as mavlink

        self.socks = []
        self.frames = []
        for sysid in [*range(1, n + 1), 255]:
            sk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            sk.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            sk.bind(("127.0.0.1", 0))
            sk.setblocking(False)
            self.socks.append(sk)
            mav = mavlink.MAVLink(None, sysid, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
                                  if sysid != 255 else 190)
            self.frames.append(mavlink.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3).pack(mav))
        self.count = 0
        self.sent = 0
        self.stop = False
        self.radio: tuple[str, int] | None = None

    def run(self) -> None:
        import select

        next_hb = 0.0
        while not self.stop:
            now = time.monotonic()
            if self.radio is not None and now >= next_hb:
                next_hb = now + 1.0
                for sk, f in zip(self.socks, self.frames, strict=True):
                    sk.sendto(f, self.radio)
                    self.sent += 1
            r, _, _ = select.select(self.socks, [], [], 0.05)
            for sk in r:
                while True:
                    try:
                        sk.recvfrom(65535)
                    except BlockingIOError:
                        break
                    self.count += 1


def run_one(n: int, seconds: float, rss_hz: float, radio: bool = False) -> dict:
    """Run N vehicles for ``seconds`` of real time; return the figures."""
    sink = Sink()
    sink.start()
    with tempfile.TemporaryDirectory() as tmp:
        stats_path = Path(tmp) / "stats.json"
        members = RadioMembers(n) if radio else None
        # a random port base may collide with someone else's port: SimProcess draws another
        sim = SimProcess("--duration", str(seconds), "--rss-hz", str(rss_hz), vehicles=n,
                         gcs_port=sink.port, stats=stats_path, attempts=6).start()
        if members is not None:
            members.radio = ("127.0.0.1", sim.radio_port)
            members.start()
        try:
            sim.proc.wait(timeout=seconds * 3 + 60)  # it stops by itself after --duration
        finally:
            err = sim.stop()
        if sim.returncode != 0:
            raise RuntimeError(f"simulator failed: {err[-2000:]}")
        time.sleep(0.3)
        sink.stop = True
        sink.join()
        if members is not None:
            members.stop = True
            members.join()
        st = json.loads(stats_path.read_text())
    expected = n * (PER_VEHICLE_HZ + rss_hz) * st["sim_time_s"]
    delivered = sink.count / expected if expected else 0.0
    radio_row = {}
    if members is not None:
        # each vehicle's GLOBAL_POSITION_INT (2 Hz) + HEARTBEAT (1 Hz) to n + 1 members, and
        # every member heartbeat to the n other members
        # (members join a moment after the simulator starts, hence "promised" is approximate;
        # "delivered" compares what arrived with what the radio says it sent)
        r_promised = n * 3.0 * st["sim_time_s"] * (n + 1) + members.sent * n
        r_sent = st["radio"]["delivered"]
        r_frac = members.count / r_sent if r_sent else 0.0
        radio_row = {"radio_members": n + 1, "radio_sent": r_sent,
                     "radio_received": members.count,
                     "radio_sent_vs_promised": round(r_sent / r_promised, 4),
                     "radio_delivered_fraction": round(r_frac, 4)}
        delivered = min(delivered, r_frac)
        if r_sent < 0.9 * r_promised:
            delivered = min(delivered, r_sent / r_promised)
    ok = (st["overruns"] == 0 and st["lag_mean_s"] < 0.05 and st["cpu_fraction"] < 0.9
          and delivered >= 0.95)
    return {
        "vehicles": n, "sim_time_s": st["sim_time_s"], "wall_time_s": st["wall_time_s"],
        "cpu_fraction": st["cpu_fraction"],
        "cpu_ms_per_vehicle_per_s": round(1000 * st["cpu_time_s"] / st["wall_time_s"] / n, 3),
        "overruns": st["overruns"], "lag_mean_s": st["lag_mean_s"], "lag_max_s": st["lag_max_s"],
        "tx_packets": st["tx_packets"], "received": sink.count,
        "delivered_fraction": round(delivered, 4), "real_time": ok, **radio_row,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", default="50,100,150,200,250")
    ap.add_argument("--seconds", type=float, default=15.0, help="wall seconds per run")
    ap.add_argument("--rss-hz", type=float, default=1.0)
    ap.add_argument("--radio-sizes", default="10,25,50,75",
                    help="sizes for the second table: every vehicle with an onboard node on the "
                    "swarm radio, plus a GCS ('' to skip)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "mavsim.json")
    args = ap.parse_args(argv)

    def table(sizes: list[int], radio: bool) -> list[dict]:
        rows = []
        print(f"{'N':>4} {'cpu':>6} {'ms/veh/s':>9} {'overruns':>8} {'lag mean':>9} "
              f"{'lag max':>8} {'delivered':>9} real-time")
        for n in sizes:
            r = run_one(n, args.seconds, args.rss_hz, radio)
            rows.append(r)
            print(f"{n:>4} {r['cpu_fraction']:>6.3f} {r['cpu_ms_per_vehicle_per_s']:>9.3f} "
                  f"{r['overruns']:>8} {r['lag_mean_s']:>9.4f} {r['lag_max_s']:>8.3f} "
                  f"{r['delivered_fraction']:>9.3f} {r['real_time']}", flush=True)
        return rows

    print("GCS link only (default rates, one --gcs endpoint):")
    rows = table([int(s) for s in args.sizes.split(",")], False)
    radio_rows = []
    if args.radio_sizes:
        print("with the swarm radio: one onboard member per vehicle + a GCS member, "
              "radio telemetry 2 Hz + heartbeats:")
        radio_rows = table([int(s) for s in args.radio_sizes.split(",")], True)
    passing = [r["vehicles"] for r in rows if r["real_time"]]
    largest = max(passing) if passing else 0
    rpass = [r["vehicles"] for r in radio_rows if r["real_time"]]
    result = {
        "benchmark": "mavsim", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "platform": platform.platform()},
        "settings": {"seconds": args.seconds, "speed": 1.0, "physics_hz": 20.0,
                     "rates_hz": DEFAULT_RATES_HZ, "rss_hz": args.rss_hz, "gcs_endpoints": 1,
                     "radio_members": 0},
        "criteria": "no overruns, mean tick lag < 0.05 s, CPU < 0.9 core, >= 95 % of the "
                    "promised telemetry received",
        "largest_real_time_n": largest,
        "runs": rows,
        "largest_real_time_n_with_radio_members": max(rpass) if rpass else 0,
        "radio_runs": radio_rows,
    }
    write_json_atomic(args.out, result, indent=1)
    print(f"largest N in real time: {largest} (GCS only), "
          f"{result['largest_real_time_n_with_radio_members']} (with radio members); "
          f"written {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
