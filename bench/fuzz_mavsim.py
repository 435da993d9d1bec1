"""Seeded fuzz of a running ``mfswarm sim`` over UDP (issue 16): does it survive, and serve after?

Starts the simulator as a separate process (``python -m sim.mavsim``, N vehicles on a random port
base, telemetry to a sink in this process), sends it ``sim.mavsim.fuzz.HostileTraffic``
datagrams for ``--seconds`` of wall time at up to ``--rate`` datagrams/s on its autopilot ports
and its swarm radio port (hostile field values in every handled message, PARAM_SET of huge
finite values, SET_MESSAGE_INTERVAL of 3e9 / 1e30 us, takeoffs to 5000 m, corrupt, glued and
random bytes), then checks that

1. the simulator is still running,
2. every vehicle still sends HEARTBEAT and answers PARAM_REQUEST_READ (a fresh client, with a
   client's usual retries: UDP under a flood may drop),
3. SIGINT stops it with exit code 0, and its final counters show no handler error.

Prints the figures and writes ``bench/results/fuzz_mavsim.json`` atomically; exits 1 if a check
fails.

    python bench/fuzz_mavsim.py [--seconds 30] [--vehicles 5] [--seed 0] [--rate 3000]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import select
import signal
import socket
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pymavlink.dialects.v20 import common as M  # noqa: E402

from mfbase.atomic import write_json_atomic  # noqa: E402
from sim.mavsim.fuzz import HostileTraffic  # noqa: E402
from sim.simprocess import SimProcess  # noqa: E402


def drain(sock: socket.socket, seconds: float) -> list:
    """Messages received on ``sock`` within ``seconds``."""
    rx = M.MAVLink(None, 0, 0)
    rx.robust_parsing = True
    out = []
    end = time.monotonic() + seconds
    while (left := end - time.monotonic()) > 0:
        r, _, _ = select.select([sock], [], [], left)
        if not r:
            break
        data, _ = sock.recvfrom(65535)
        out += [m for m in rx.parse_buffer(data) or [] if m.get_type() != "BAD_DATA"]
    return out


def check_vehicle(sysid: int, base: int) -> dict:
    """A fresh client asks vehicle ``sysid`` for COM_OF_LOSS_T and listens for its heartbeat."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    mav = M.MAVLink(None, 255, 190)
    got_hb = got_param = False
    tries = 0
    try:
        while tries < 5 and not (got_hb and got_param):
            tries += 1
            sock.sendto(M.MAVLink_param_request_read_message(sysid, 1, b"COM_OF_LOSS_T", -1)
                        .pack(mav), ("127.0.0.1", base + sysid))
            mav.seq = (mav.seq + 1) & 0xFF
            for m in drain(sock, 1.5):
                if m.get_srcSystem() != sysid:
                    continue
                got_hb |= m.get_type() == "HEARTBEAT"
                got_param |= m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OF_LOSS_T"
    finally:
        sock.close()
    return {"sysid": sysid, "heartbeat": got_hb, "param_value": got_param, "tries": tries}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="wall seconds of fuzzing (30)")
    ap.add_argument("--vehicles", type=int, default=5, help="simulated vehicles (5)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the traffic and the sim (0)")
    ap.add_argument("--rate", type=float, default=3000.0, help="max datagrams/s (3000)")
    ap.add_argument("--out", type=Path, default=ROOT / "bench" / "results" / "fuzz_mavsim.json")
    args = ap.parse_args(argv)

    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    tmp = Path(tempfile.mkdtemp(prefix="fuzz_mavsim_"))
    stats_path = tmp / "stats.json"
    # not quiet: the tail of its event lines goes into the result
    sim = SimProcess("--seed", str(args.seed), vehicles=args.vehicles,
                     gcs_port=sink.getsockname()[1], stats=stats_path, quiet=False,
                     attempts=10).start()
    proc, base = sim.proc, sim.base
    traffic = HostileTraffic(args.seed, args.vehicles)
    sources = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(4)]
    for s in sources:
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
    sent = dropped_local = 0
    t0 = time.monotonic()
    cpu0 = time.process_time()
    period = 1.0 / args.rate
    next_t = t0
    while (now := time.monotonic()) - t0 < args.seconds and proc.poll() is None:
        if now < next_t:
            time.sleep(min(next_t - now, 0.01))
            continue
        data, target = traffic.datagram()
        try:
            sources[sent % len(sources)].sendto(data, ("127.0.0.1", base + target))
        except (BlockingIOError, OSError):
            dropped_local += 1
        sent += 1
        next_t += period
        if sent % 256 == 0:  # keep the sink from filling (its content is not needed here)
            try:
                while True:
                    sink.recv(65535)
            except BlockingIOError:
                pass
    fuzz_wall = time.monotonic() - t0
    alive_after_fuzz = proc.poll() is None
    time.sleep(1.0)
    checks = [check_vehicle(s, base) for s in range(1, args.vehicles + 1)] \
        if alive_after_fuzz else []
    stderr = sim.stop(signal.SIGINT, timeout_s=20)  # Ctrl-C, SIGKILL after 20 s
    rc = sim.returncode
    stats = json.loads(stats_path.read_text()) if stats_path.exists() else {}
    counters = stats.get("counters", {})
    rx = stats.get("rx", {})
    ok_vehicles = all(c["heartbeat"] and c["param_value"] for c in checks) and len(checks) == \
        args.vehicles
    handler_errors = counters.get("handler_errors", 0)
    passed = alive_after_fuzz and ok_vehicles and rc == 0 and handler_errors == 0
    result = {
        "benchmark": "fuzz_mavsim", "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "platform": platform.platform(), "loadavg_1min_after": os.getloadavg()[0]},
        "settings": {"seconds": args.seconds, "vehicles": args.vehicles, "seed": args.seed,
                     "max_rate_per_s": args.rate},
        "datagrams_sent": sent, "sent_per_s": round(sent / fuzz_wall, 1),
        "datagrams_by_kind": traffic.counts, "send_errors_local": dropped_local,
        "fuzzer_cpu_s": round(time.process_time() - cpu0, 2),
        "alive_after_fuzz": alive_after_fuzz, "vehicle_checks": checks,
        "sigint_exit_code": rc,
        "sim": {"rx_datagrams": rx.get("datagrams"), "rx_packets": rx.get("packets"),
                "garbage_bytes": rx.get("garbage_bytes"), "bad_frames": rx.get("bad_frames"),
                "unknown_msgid": rx.get("unknown_msgid"),
                "radio_garbage_bytes": stats.get("radio", {}).get("rx", {}).get("garbage_bytes"),
                "handler_errors": handler_errors, "fields_clamped": stats.get("fields_clamped"),
                "param_set_refused": counters.get("param_set_refused", 0),
                "cpu_fraction": stats.get("cpu_fraction"), "overruns": stats.get("overruns"),
                "sim_time_s": stats.get("sim_time_s")},
        "stderr_tail": stderr.strip().splitlines()[-3:],
        "passed": passed,
    }
    write_json_atomic(args.out, result, indent=1)
    s = result["sim"]
    print(f"fuzzed {args.vehicles} vehicles for {fuzz_wall:.1f} s: {sent} datagrams "
          f"({result['sent_per_s']:.0f}/s; {traffic.counts}); simulator decoded "
          f"{s['rx_packets']} packets, {s['garbage_bytes']} garbage bytes, {s['bad_frames']} bad "
          f"frames; handler errors {handler_errors}, fields clamped {s['fields_clamped']}, "
          f"PARAM_SET refused {s['param_set_refused']}, sim CPU {s['cpu_fraction']} core")
    print(f"after: alive {alive_after_fuzz}; heartbeat + PARAM_VALUE from "
          f"{sum(c['heartbeat'] and c['param_value'] for c in checks)}/{args.vehicles} vehicles; "
          f"SIGINT exit code {rc}; {'PASS' if passed else 'FAIL'}; written {args.out}")
    for s_ in sources:
        s_.close()
    sink.close()
    return 0 if passed else 1


if __name__ == "__main__":
    sys.exit(main())
