"""The MAVLink vehicle simulator (``mfswarm sim``, i.e. ``python -m sim.mavsim``) as a child
process on a random free port base, started once its ``ready`` line is out.

The one implementation of "start the simulator and wait until it serves", for the tests
(``tests/support.py``, ``tests/conftest.py``'s ``sim_process`` fixture, the lockstep and
ArduPilot flights), the flight tests' swarm (:func:`sim.flighttest.swarm`, which then starts the
onboard nodes and waits for their telemetry on the swarm radio) and the benchmarks
(``bench/bench_gcs.py``, ``bench/bench_mavsim.py``, ``bench/fuzz_mavsim.py``).
"""

from __future__ import annotations

import json
import os
import random
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Port bases are drawn here: below the ephemeral ports the kernel hands to sockets bound to
#: port 0 (Linux 32768-60999, macOS and Windows 49152-65535), so that no such socket of any
#: process (an onboard node's ``udpout`` link, a ground station's, another test's) can take a
#: vehicle's port between the draw and the simulator's bind; 256 apart, so that two bases'
#: blocks (the port plan: base .. base + vehicles) never overlap for up to 255 vehicles.
PORT_BASES = range(20000, 31000, 256)
#: Single ports (a ground station's, a recorder's: :func:`free_port`) are drawn here, above the
#: last base's block (30752 + 255) and below the ephemeral ports, for the same reason.
SINGLE_PORTS = range(31100, 32700)


def _worker_share(ports: range) -> list[int]:
    """``ports`` split between the workers of a pytest-xdist session (worker k of W takes every
    W-th from the k-th), so that two workers of one session never draw the same one; outside
    xdist, all of them."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1") or 1)
    if worker.startswith("gw") and worker[2:].isdigit() and count > 1:
        return list(ports)[int(worker[2:]) % count::count]
    return list(ports)


def port_bases() -> list[int]:
    """The port bases this process may draw from: its worker's share of :data:`PORT_BASES`."""
    return _worker_share(PORT_BASES)


def block_free(base: int, ports: int, host: str = "127.0.0.1") -> bool:
    """Whether UDP ports ``base .. base + ports - 1`` on ``host`` can all be bound now."""
    socks: list[socket.socket] = []
    try:
        for p in range(base, base + ports):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(s)
            s.bind((host, p))
        return True
    except OSError:
        return False
    finally:
        for s in socks:
            s.close()


def draw_port_base(vehicles: int, *, attempts: int = 50) -> int:
    """A random base from :func:`port_bases` whose block (the swarm radio and ``vehicles``
    autopilot ports) is free now. Another test session drawing from the same range can still
    take it before the simulator binds: :class:`SimProcess` retries on a taken base. Raises
    RuntimeError if ``attempts`` draws found none free."""
    if not 0 < vehicles < 256:
        raise ValueError(f"vehicles must be 1..255 for a 256-port block, got {vehicles}")
    bases = port_bases()
    return _draw_free(bases, vehicles + 1, attempts,
                      f"no free block of {vehicles + 1} UDP ports among the port bases "
                      f"{bases[0]}..{bases[-1]}: are many simulators running?")


def free_port(*, attempts: int = 50) -> int:
    """A UDP port on 127.0.0.1 that is free now, for a socket a test or bench binds itself or
    hands to a child process (a ground station's port the simulator sends to): drawn from this
    worker's share of :data:`SINGLE_PORTS`, outside the ephemeral ports, so that no socket
    bound to port 0 (an onboard node's ``udpout`` link, say) can take it before its owner binds
    it, seconds later. Raises RuntimeError if ``attempts`` draws found none free."""
    ports = _worker_share(SINGLE_PORTS)
    return _draw_free(ports, 1, attempts, f"no free UDP port among {ports[0]}..{ports[-1]}")


def _draw_free(starts: list[int], width: int, attempts: int, error: str) -> int:
    """A random element of ``starts`` whose ``width`` ports from it are free now (up to
    ``attempts`` draws); RuntimeError(``error``) if none was."""
    for _ in range(attempts):
        start = random.choice(starts)
        if block_free(start, width):
            return start
    raise RuntimeError(error)


class SimProcess:
    """``python -m sim.mavsim`` in a subprocess.

    Args:
        *args: further simulator flags (``--fault``, ``--lockstep``, ``--duration``...).
        vehicles: ``--vehicles``.
        gcs_port: telemetry goes to ``udp:127.0.0.1:GCS_PORT`` (None: ``--gcs none``).
        speed: ``--speed`` (None: the simulator's default).
        stats: ``--stats`` file (read back with :meth:`read_stats`).
        quiet: ``-q`` (no event lines on stderr; the exit summary is written all the same).
        ready_timeout_s: wall seconds to wait for the ready line.
        attempts: port bases tried when the drawn one is taken.

    Use as a context manager (or :meth:`start` / :meth:`stop`). A port base that is taken is
    retried with another (up to ``attempts``); any other start failure raises RuntimeError with
    the simulator's stderr. stderr goes to a temporary file, so that a chatty simulator never
    blocks on a full pipe (read it with :meth:`stderr`).
    """

    def __init__(self, *args: str, vehicles: int = 2, gcs_port: int | None = None,
                 speed: float | None = None, stats: Path | None = None, quiet: bool = True,
                 ready_timeout_s: float = 60.0, attempts: int = 5) -> None:
        self.args = list(args)
        self.vehicles = vehicles
        self.gcs_port = gcs_port
        self.speed = speed
        self.stats_path = stats
        self.quiet = quiet
        self.ready_timeout_s = ready_timeout_s
        self.attempts = attempts
        self.proc: subprocess.Popen | None = None
        self.base = 0
        self.err = None

    def command(self) -> list[str]:
        """The command line for the current port base."""
        cmd = [sys.executable, "-m", "sim.mavsim", *(["-q"] if self.quiet else []),
               "--vehicles", str(self.vehicles), "--port-base", str(self.base),
               "--gcs", f"udp:127.0.0.1:{self.gcs_port}" if self.gcs_port is not None else "none"]
        if self.speed is not None:
            cmd += ["--speed", str(self.speed)]
        if self.stats_path is not None:
            cmd += ["--stats", str(self.stats_path)]
        return cmd + self.args

    def start(self) -> SimProcess:
        """Start the simulator and wait for its ready line (RuntimeError if it does not come)."""
        for _ in range(self.attempts):
            self.base = draw_port_base(self.vehicles)
            if self.err is not None:
                self.err.close()
            self.err = tempfile.TemporaryFile(mode="w+")
            self.proc = subprocess.Popen(self.command(), cwd=ROOT, stdout=subprocess.PIPE,
                                         stderr=self.err, text=True,
                                         env={**os.environ, "PYTHONUNBUFFERED": "1"})
            line = self._first_line()
            if "ready" in line:
                return self
            if self.proc.poll() is None:
                self.proc.kill()
            self.proc.wait(10)
            err = self.stderr()
            if "cannot bind" not in err and "collides" not in err:
                raise RuntimeError(f"simulator failed to start: {line}{err}")
        raise RuntimeError("no free port base found")

    def _first_line(self) -> str:
        assert self.proc is not None and self.proc.stdout is not None
        end = time.monotonic() + self.ready_timeout_s
        while (left := end - time.monotonic()) > 0:
            if select.select([self.proc.stdout], [], [], min(left, 0.5))[0]:
                return self.proc.stdout.readline()
            if self.proc.poll() is not None:
                return self.proc.stdout.readline()
        return ""

    def port(self, sysid: int) -> int:
        """Vehicle ``sysid``'s autopilot port."""
        return self.base + sysid

    @property
    def radio_port(self) -> int:
        """The swarm radio's port (the port base)."""
        return self.base

    @property
    def returncode(self) -> int | None:
        """The simulator's exit code (None while it runs or before it started)."""
        return None if self.proc is None else self.proc.poll()

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 15.0) -> str:
        """Stop: ``sig`` (SIGTERM; SIGINT is Ctrl-C) if it still runs, SIGKILL after
        ``timeout_s`` wall seconds; return stderr. Its exit code is then :attr:`returncode`."""
        if self.proc is None:
            return ""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        try:
            self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.communicate()
        return self.stderr()

    def stderr(self) -> str:
        """What the simulator wrote on stderr so far."""
        if self.err is None:
            return ""
        self.err.seek(0)
        return self.err.read()

    def read_stats(self) -> dict:
        """The ``--stats`` file, parsed (written when the simulator stops)."""
        assert self.stats_path is not None
        return json.loads(self.stats_path.read_text())

    def __enter__(self) -> SimProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
