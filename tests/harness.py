"""Test harness: start `mfswarm sim` and `mfswarm onboard --sim N` as real processes and talk to
them over loopback UDP as a ground station would (sysid 255, compid 190)."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

ROOT = Path(__file__).resolve().parents[1]
M = mavlink


def free_port_block(n: int) -> int:
    """A base port such that base..base+n are free UDP ports (best effort)."""
    for _ in range(200):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        base = s.getsockname()[1]
        s.close()
        if base + n >= 65000 or base < 20000:
            continue
        socks = []
        try:
            for p in range(base, base + n + 1):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                t.bind(("127.0.0.1", p))
                socks.append(t)
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RuntimeError("no free port block")


def free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def mfswarm(*args: str) -> subprocess.Popen:
    env = dict(os.environ)
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))
    return subprocess.Popen([sys.executable, "-m", "mfswarm_cli", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def stop(p: subprocess.Popen, timeout: float = 5.0) -> tuple[str, str]:
    if p.poll() is None:
        p.terminate()
        try:
            return p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
    return p.communicate()


class Gcs:
    """A minimal MAVLink ground station on two sockets: the simulator's GCS link (telemetry in,
    autopilot commands out) and a member socket on the swarm radio."""

    def __init__(self, gcs_port: int, swarm_port: int) -> None:
        self.mav = M.MAVLink(None, 255, 190)
        self.mav.robust_parsing = True
        self.direct = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.direct.bind(("127.0.0.1", gcs_port))
        self.direct.setblocking(False)
        self.radio = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.radio.bind(("127.0.0.1", 0))
        self.radio.setblocking(False)
        self.swarm_addr = ("127.0.0.1", swarm_port)
        self.vehicle_addr: dict[int, tuple[str, int]] = {}
        self.log: list[tuple[float, str, object]] = []  # (wall time, source, message)
        self.latest: dict[tuple[int, int, str], object] = {}

    def close(self) -> None:
        self.direct.close()
        self.radio.close()

    def _pack(self, msg) -> bytes:  # noqa: ANN001
        buf = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return buf

    def heartbeat(self) -> None:
        hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                         M.MAV_STATE_ACTIVE, 3)
        self.radio.sendto(self._pack(hb), self.swarm_addr)
        for addr in self.vehicle_addr.values():
            self.direct.sendto(self._pack(hb), addr)

    def poll(self, duration: float = 0.0) -> None:
        end = time.time() + duration
        while True:
            got = False
            for sock, src in ((self.direct, "direct"), (self.radio, "radio")):
                while True:
                    try:
                        data, addr = sock.recvfrom(65536)
                    except BlockingIOError:
                        break
                    got = True
                    try:
                        msgs = self.mav.parse_buffer(data) or []
                    except Exception:  # noqa: BLE001
                        continue
                    for m in msgs:
                        if m.get_type() == "BAD_DATA":
                            continue
                        key = (m.get_srcSystem(), m.get_srcComponent(), m.get_type())
                        self.latest[key] = m
                        self.log.append((time.time(), src, m))
                        if src == "direct" and m.get_srcComponent() == 1:
                            self.vehicle_addr.setdefault(m.get_srcSystem(), addr)
            if time.time() >= end:
                return
            if not got:
                time.sleep(0.005)

    def wait(self, pred, timeout: float, what: str, heartbeat: bool = True) -> None:  # noqa: ANN001
        end = time.time() + timeout
        last_hb = 0.0
        while time.time() < end:
            if heartbeat and time.time() - last_hb > 0.2:
                self.heartbeat()
                last_hb = time.time()
            self.poll(0.05)
            if pred():
                return
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def command_vehicle(self, sysid: int, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        msg = M.MAVLink_command_long_message(sysid, 1, command, 0, *p)
        self.direct.sendto(self._pack(msg), self.vehicle_addr[sysid])

    def command_swarm(self, sysid: int, compid: int, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        msg = M.MAVLink_command_long_message(sysid, compid, command, 0, *p)
        self.radio.sendto(self._pack(msg), self.swarm_addr)

    def acks(self, command: int, compid: int, result: int | None = None) -> set[int]:
        """sysids that acknowledged ``command`` from ``compid`` (with ``result`` if given)."""
        return {m.get_srcSystem() for _, _, m in self.log
                if m.get_type() == "COMMAND_ACK" and m.command == command
                and m.get_srcComponent() == compid and (result is None or m.result == result)}


@contextmanager
def swarm(n: int, speed: float, *onboard_args: str, sim_args: tuple[str, ...] = ()):
    """Simulator + onboard nodes + a Gcs; yields (gcs, base)."""
    base = free_port_block(n + 1)
    gport = free_port()
    sim = mfswarm("sim", "--vehicles", str(n), "--speed", str(speed), "--port-base", str(base),
                  "--gcs", f"udp:127.0.0.1:{gport}", "--quiet", *sim_args)
    gcs = Gcs(gport, base)
    nodes = None
    try:
        gcs.wait(lambda: len(gcs.vehicle_addr) == n, 30, f"{n} vehicles' telemetry")
        nodes = mfswarm("onboard", "--sim", str(n), "--port-base", str(base), "--speed",
                        str(speed), *onboard_args)
        yield gcs, base
    finally:
        outs = []
        if nodes is not None:
            outs.append(stop(nodes))
        outs.append(stop(sim))
        gcs.close()
        for out, err in outs:
            if "Traceback" in (err or ""):
                print(err, file=sys.stderr)
