"""Test support shared by the test modules (``tests/`` is on ``sys.path``): the repository
paths and the helpers several test modules use: the pymavlink client :class:`Link` of the
simulator's tests (``tests/test_mavsim*.py``, ``tests/test_ardupilot_clients.py``) and its
lockstep participants (:class:`Participant`, :class:`LockstepStreamer`), a refused simulator
command line (:func:`sim_refuses`); a MAVSDK ground station
(:func:`mavsdk_ground_station`, :func:`poll_until`); the onboard nodes of a simulator started by
a test (:func:`onboard_nodes`); ``mfswarm demo`` in tmux (:func:`demo_in_tmux`, read with
:func:`screen`, :func:`wait_screen`, :func:`rows`; ended with :func:`end_demo_session`) and
headless (:func:`headless_demo`), and the processes it started (:func:`children_alive`).

Every test that starts the simulator itself uses :class:`SimProcess` (the library's one
implementation, :mod:`sim.simprocess`, also used by ``bench/``; directly or through the
``sim_process`` fixture of ``tests/conftest.py``); flight tests go through
:mod:`sim.flighttest`. Fixtures live in ``tests/conftest.py``.
"""

from __future__ import annotations

import asyncio
import re
import select
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import AsyncIterator, Awaitable, Callable, Iterator
from contextlib import asynccontextmanager, contextmanager
from pathlib import Path
from typing import Any, TypeVar

from pymavlink.dialects.v20 import common as M

from mfbase.mavlink import Encoder
from sim.flighttest import free_port, mfswarm, stop
from sim.simprocess import PORT_BASES, SimProcess, draw_port_base

__all__ = ["PORT_BASES", "PUBLISHED", "ROOT", "Link", "LockstepStreamer", "Participant",
           "SimProcess", "children_alive", "demo_in_tmux", "demo_port_base", "end_demo_session",
           "headless_demo", "mavsdk_ground_station", "onboard_nodes", "poll_until", "rows",
           "screen", "sim_refuses", "status_lines", "tmux", "wait_children_gone", "wait_screen"]

T = TypeVar("T")

ROOT = Path(__file__).resolve().parents[1]
#: The shipped conversion of the published repertoire (``repertoires.published.SHIPPED_NPZ``).
PUBLISHED = ROOT / "repertoires" / "frontiers2020-published.npz"


def sim_refuses(*args: str) -> str:
    """``python -m sim.mavsim ARGS`` must refuse its command line (exit code 2); its stderr."""
    r = subprocess.run([sys.executable, "-m", "sim.mavsim", *args], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, (args, r.stderr)
    return r.stderr


@contextmanager
def onboard_nodes(vehicles: int, sim: SimProcess, *flags: str,
                  repertoire: Path = PUBLISHED) -> Iterator[subprocess.Popen]:
    """``mfswarm onboard --sim VEHICLES`` for the simulator ``sim`` (its port base), on
    ``repertoire``, with further ``flags`` (``--lockstep``, ``--speed 4``...); their output is
    discarded. Stopped (SIGTERM, SIGKILL after 10 s) when the block ends."""
    nodes = mfswarm("onboard", "--sim", str(vehicles), "--port-base", str(sim.base), *flags,
                    "--repertoire", str(repertoire), output=subprocess.DEVNULL)
    try:
        yield nodes
    finally:
        stop(nodes, timeout=10.0)


# ------------------------------------------------------------------------------- MAVLink clients


class Link:
    """A pymavlink endpoint on a UDP socket (a GCS, an onboard node or a radio member)."""

    def __init__(self, sysid: int = 255, compid: int = 190, port: int = 0,
                 key: bytes | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.port = self.sock.getsockname()[1]
        self.enc = Encoder(sysid, compid, key)  # sequence numbers, signing with ``key``
        self.mav = self.enc.mav
        # received with pymavlink's own parser: an oracle independent of mfbase.mavlink's
        self.rx = M.MAVLink(None, 0, 0)
        self.rx.robust_parsing = True
        self.addr: dict[int, tuple[str, int]] = {}
        self.last: dict[tuple[int, str], M.MAVLink_message] = {}
        self.log: list[M.MAVLink_message] = []
        self.pending: list[M.MAVLink_message] = []  # received but not yet examined by wait()

    def send(self, msg: M.MAVLink_message, addr: tuple[str, int]) -> None:
        self.sock.sendto(self.enc.pack(msg), addr)

    def send_raw(self, data: bytes, addr: tuple[str, int]) -> None:
        self.sock.sendto(data, addr)

    def pump(self, seconds: float) -> list[M.MAVLink_message]:
        """Receive for ``seconds``; return the messages."""
        out = []
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            got = self._receive(left)
            if got is None:
                break
            out.extend(got)
        return out

    def _receive(self, timeout: float) -> list[M.MAVLink_message] | None:
        """Wait up to ``timeout`` s for a datagram, then read every datagram already queued;
        return their messages (logged), or None if none came."""
        if not select.select([self.sock], [], [], max(0.0, timeout))[0]:
            return None
        out = []
        while True:
            data, a = self.sock.recvfrom(65535)
            for m in self.rx.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    continue
                self.addr.setdefault(m.get_srcSystem(), a)
                self.last[(m.get_srcSystem(), m.get_type())] = m
                out.append(m)
            if not select.select([self.sock], [], [], 0)[0]:
                break
        self.log.extend(out)
        return out

    def wait(self, pred: Callable[[M.MAVLink_message], bool], timeout: float = 10.0,
             tick: Callable[[], None] | None = None) -> M.MAVLink_message:
        """Receive until a message satisfies ``pred`` (looked at as soon as it arrives: a
        lockstep participant answers each tick at once); ``tick`` runs every 50 ms meanwhile."""
        end = time.monotonic() + timeout
        next_tick = 0.0
        while (now := time.monotonic()) < end:
            if tick is not None and now >= next_tick:
                tick()
                next_tick = now + 0.05
            wait_s = min(end, next_tick if tick is not None else end) - now
            batch = self.pending + (self._receive(min(wait_s, 0.05)) or [])
            self.pending = []
            for i, m in enumerate(batch):
                if pred(m):
                    self.pending = batch[i + 1:]
                    return m
        raise AssertionError("timed out waiting for a message")

    def command(self, sysid: int, cmd: int, *params: float, addr: tuple[str, int] | None = None,
                timeout: float = 5.0, compid: int = 1) -> int:
        """COMMAND_LONG to ``sysid``; return the COMMAND_ACK result."""
        p = list(params) + [0.0] * (7 - len(params))
        self.send(M.MAVLink_command_long_message(sysid, compid, cmd, 0, *p),
                  addr or self.addr[sysid])
        ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd
                        and m.get_srcSystem() == sysid, timeout)
        return ack.result

    def close(self) -> None:
        self.sock.close()


class Participant(Link):
    """A scripted lockstep participant (an onboard computer, compid 191) on vehicle ``sysid``'s
    autopilot port: it joins by asking for SYSTEM_TIME and echoing it (docs/mavsim.md)."""

    def __init__(self, sysid: int, port: int) -> None:
        super().__init__(sysid, 191)
        self.vehicle = ("127.0.0.1", port)

    def join(self, timeout: float = 10.0) -> M.MAVLink_message:
        self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER,
                                              M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3), self.vehicle)
        self.send(M.MAVLink_command_long_message(0, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                                 M.MAVLINK_MSG_ID_SYSTEM_TIME, 0, 0, 0, 0, 0,
                                                 0), self.vehicle)
        tick = self.tick(timeout)
        self.done(tick)
        return tick

    def tick(self, timeout: float = 10.0) -> M.MAVLink_message:
        return self.wait(lambda m: m.get_type() == "SYSTEM_TIME", timeout)

    def done(self, tick: M.MAVLink_message) -> None:
        self.send(M.MAVLink_system_time_message(tick.time_unix_usec, tick.time_boot_ms),
                  self.vehicle)


class LockstepStreamer:
    """An offboard client as a lockstep participant: from its own thread, on each tick of
    vehicle ``sysid`` it sends the current setpoint (if any) and then answers, so the stream
    runs on simulated time and can never lapse because the host is slow."""

    def __init__(self, sysid: int, port: int) -> None:
        self.p = Participant(sysid, port)
        self._msg: M.MAVLink_message | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def set(self, msg: M.MAVLink_message | None) -> None:
        """Send ``msg`` on every tick from now on (None: nothing)."""
        with self._lock:
            self._msg = msg

    def _run(self) -> None:
        self.p.join(30)
        while not self._stop.is_set():
            try:
                tick = self.p.tick(1.0)
            except AssertionError:  # no tick within a second: look at the stop flag again
                continue
            self.p.log.clear()
            with self._lock:
                if self._msg is not None:
                    self.p.send(self._msg, self.p.vehicle)
            self.p.done(tick)

    def __enter__(self) -> LockstepStreamer:
        # Simulated time waits for this thread's answer to every tick, while the test's main
        # thread parses telemetry: at the default 5 ms GIL switch interval each tick waited up
        # to 5 ms for the GIL (a 50 ms physics step ran ~8x, with --speed max or not).
        self._switch = sys.getswitchinterval()
        sys.setswitchinterval(0.0002)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
        self.p.close()
        sys.setswitchinterval(self._switch)


# ---------------------------------------------------------------------------------------- MAVSDK


@asynccontextmanager
async def mavsdk_ground_station(port: int, vehicles: int) -> AsyncIterator[dict[int, Any]]:
    """MAVSDK as a ground station (``udpin://127.0.0.1:PORT``), once it has discovered
    ``vehicles`` systems (up to 100 looks, 0.1 s apart): yields {sysid: mavsdk ``System``} and
    asserts that the sysids are 1..``vehicles``."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        for _ in range(100):
            if await mavsdk.system_count() >= vehicles:
                break
            await asyncio.sleep(0.1)
        systems = {await s.get_system_id(): s for s in await mavsdk.get_systems()}
        assert set(systems) == set(range(1, vehicles + 1))
        yield systems


async def poll_until(read: Callable[[], Awaitable[T]], ok: Callable[[T], bool], tries: int,
                     every_s: float) -> T:
    """``await read()`` until ``ok`` holds of what it returns, at most ``tries`` times, ``every_s``
    wall seconds apart; returns the last value read (the caller asserts on it)."""
    value = await read()
    for _ in range(tries - 1):
        if ok(value):
            break
        await asyncio.sleep(every_s)
        value = await read()
    return value


# ------------------------------------------------------------------------------ mfswarm demo


def demo_port_base() -> int:
    """A random free port base for a demo (:func:`sim.simprocess.draw_port_base`: bases 256
    apart below the ephemeral ports, this xdist worker's share; the demo checks its port plan)."""
    return draw_port_base(255)


def children_alive(base: int) -> list[str]:
    """``ps`` lines of the processes a demo on port base ``base`` started (its simulator and
    onboard nodes), the demo itself left out."""
    out = subprocess.run(["ps", "-eww", "-o", "pid,args"], capture_output=True, text=True).stdout
    return [line for line in out.splitlines()
            if f"--port-base {base}" in line and "mfswarm_cli" in line and " demo " not in line]


def wait_children_gone(base: int, timeout_s: float = 10.0) -> list[str]:
    """Wait up to ``timeout_s`` wall seconds for the demo's children to exit; returns those still
    running (empty when all are gone)."""
    deadline = time.monotonic() + timeout_s
    while children_alive(base) and time.monotonic() < deadline:
        time.sleep(0.2)
    return children_alive(base)


def tmux(*args: str) -> str:
    return subprocess.run(["tmux", *args], capture_output=True, text=True, timeout=10).stdout


def screen(session: str) -> str:
    return tmux("capture-pane", "-p", "-t", session)


def wait_screen(session: str, pred, timeout: float, what: str) -> str:  # noqa: ANN001
    deadline = time.monotonic() + timeout
    text = ""
    while time.monotonic() < deadline:
        text = screen(session)
        if pred(text):
            return text
        time.sleep(0.3)
    raise AssertionError(f"timed out waiting for {what}; screen:\n{text}")


def rows(text: str) -> list[str]:
    """Fleet table rows: lines that start with an (optionally selected) sysid."""
    return [line for line in text.splitlines() if re.match(r"^[ *] {0,2}\d{1,3} [A-Z]", line)]


def demo_in_tmux(name: str, log_dir: Path, *flags: str, size: tuple[int, int] = (120, 40),
                 exec_demo: bool = False) -> tuple[str, int]:
    """``mfswarm demo FLAGS`` in a detached tmux session of ``size`` (columns, rows), on a random
    port base, its telemetry to a free UDP port, its logs in ``log_dir``; once the demo exits the
    pane shows ``DEMO-EXITED <exit code>`` for 30 s. ``exec_demo``: the pane's process is the
    demo itself instead (the terminal's SIGHUP goes to it; no exit line). Returns (session
    ``NAME-BASE``, base)."""
    base = demo_port_base()
    session = f"{name}-{base}"
    demo = (f"{sys.executable} -m mfswarm_cli demo {' '.join(flags)} "
            f"--gcs udp:127.0.0.1:{free_port()} --port-base {base} --log-dir {log_dir}")
    cmd = (f"cd {ROOT} && exec {demo}" if exec_demo else
           f"cd {ROOT} && {demo}; echo DEMO-EXITED $?; sleep 30")
    tmux("new-session", "-d", "-s", session, "-x", str(size[0]), "-y", str(size[1]), cmd)
    return session, base


def end_demo_session(session: str, base: int) -> None:
    """Kill the tmux session (SIGHUP: the demo still stops its children) and assert that the
    demo left no child behind; any that is left is killed first, even on failure."""
    text = screen(session)
    tmux("kill-session", "-t", session)
    leftover = wait_children_gone(base)
    for line in leftover:
        subprocess.run(["kill", line.split()[0]], check=False)
    assert not leftover, f"the demo left children behind: {leftover}\n{text}"


@contextmanager
def headless_demo(log_dir: Path, *flags: str) -> Iterator[tuple[subprocess.Popen, int]]:
    """``mfswarm demo --headless FLAGS`` on a random port base, its telemetry to a free UDP port,
    its logs in ``log_dir``; yields (process, port base), its status lines on the process's
    stdout. At the end of the block it gets SIGINT (Ctrl-C); if the block passed, the demo must
    then have exited cleanly (0 or 130, no traceback) and stopped every child."""
    base = demo_port_base()
    proc = subprocess.Popen(
        [sys.executable, "-m", "mfswarm_cli", "demo", "--headless", *flags, "--gcs",
         f"udp:127.0.0.1:{free_port()}", "--port-base", str(base), "--log-dir", str(log_dir)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        yield proc, base
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(20)
    err = proc.stderr.read()
    assert proc.returncode in (0, 130), err
    assert "Traceback" not in err
    assert not wait_children_gone(base)


def status_lines(proc: subprocess.Popen, until: Callable[[str], bool],
                 timeout_s: float) -> list[str]:
    """The lines a headless demo prints, up to the first for which ``until`` holds (or
    ``timeout_s`` wall seconds); AssertionError with its stderr if it exits first."""
    lines: list[str] = []
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:  # the demo ended before the line came: say why (its stderr)
            proc.wait(10)
            raise AssertionError(f"the demo exited ({proc.returncode}) after {lines}; stderr:\n"
                                 f"{proc.stderr.read()}")
        lines.append(line)
        if until(line):
            break
    return lines
