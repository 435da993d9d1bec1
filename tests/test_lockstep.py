"""Lockstep with real processes: ``mfswarm sim --lockstep`` and ``mfswarm onboard --lockstep``.

* Determinism (issue 12 point 3): the same seeds and a flight scripted in simulated time
  (``sim --autostart ALT``, ``onboard --primitive X --engage``) give identical position
  telemetry in two runs, however the host schedules the processes.
* A participant killed mid-flight (kill -9 of one vehicle's node process): the others fly on,
  simulated time keeps moving, and the simulator's exit summary names who left.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M

from sim.flighttest import HHH_CELL, free_port
from sim.simprocess import SimProcess

ROOT = Path(__file__).resolve().parents[1]
REP = str(ROOT / "repertoires" / "frontiers2020-published.npz")
pytestmark = pytest.mark.timeout(300)


def start(*args: str) -> tuple[subprocess.Popen, tempfile._TemporaryFileWrapper]:
    """``mfswarm ARGS`` with stdout/stderr to a temporary file (a full pipe never blocks it)."""
    out = tempfile.TemporaryFile(mode="w+")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))
    proc = subprocess.Popen([sys.executable, "-m", "mfswarm_cli", *args], cwd=ROOT, env=env,
                            stdout=out, stderr=subprocess.STDOUT, text=True)
    return proc, out


def finish(proc: subprocess.Popen, out, sig: int = signal.SIGINT, timeout: float = 60) -> str:  # noqa: ANN001
    """Stop ``proc`` (``sig`` if it still runs) and return what it printed."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10)
        raise AssertionError(f"pid {proc.pid} did not stop within {timeout} s") from None
    out.seek(0)
    return out.read()


class Recorder:
    """A ground-station socket that only listens: every message the simulator sends to it,
    read by a thread into ``msgs`` (a large receive buffer: at --speed max nothing is lost
    unless the host starves this process, and the comparisons only use what both runs got)."""

    def __init__(self) -> None:
        self.port = free_port()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(("127.0.0.1", self.port))
        self.sock.settimeout(0.2)
        self.mav = M.MAVLink(None, 255, 190)
        self.mav.robust_parsing = True
        self.msgs: list = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    self.msgs.append(m)

    def latest(self, sysid: int, kind: str):  # noqa: ANN201
        for m in reversed(self.msgs):
            if m.get_srcSystem() == sysid and m.get_srcComponent() == 1 and m.get_type() == kind:
                return m
        return None

    def wait(self, pred, timeout: float, what: str) -> None:  # noqa: ANN001
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return
            time.sleep(0.1)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.sock.close()


def positions(msgs: list) -> dict[tuple[int, str, int], tuple]:
    """(sysid, message, time_boot_ms) -> the message's fields, for every GLOBAL_POSITION_INT and
    LOCAL_POSITION_NED of a vehicle in ``msgs``."""
    out = {}
    for m in msgs:
        kind = m.get_type()
        if kind in ("GLOBAL_POSITION_INT", "LOCAL_POSITION_NED") and m.get_srcComponent() == 1:
            out[(m.get_srcSystem(), kind, m.time_boot_ms)] = tuple(
                getattr(m, f) for f in m.fieldnames)
    return out


def scripted_flight(n: int, duration_s: float) -> tuple[dict, list, str]:
    """One lockstep flight scripted in simulated time: every vehicle armed and taking off at
    t = 0 (--autostart), each node engaging HHH once airborne (--engage); ``duration_s``
    simulated seconds at --speed max. Returns (positions, STATUSTEXTs, the sim's summary)."""
    rec = Recorder()
    try:
        sim = SimProcess("--lockstep", "--speed", "max", "--autostart", "20", "--seed", "3",
                         "--emitter", "3", "--rate", "ATTITUDE=0", "--duration",
                         str(duration_s), vehicles=n, gcs_port=rec.port).start()
    except BaseException:
        rec.close()
        raise
    nodes, nodes_out = start("onboard", "--sim", str(n), "--lockstep", "--port-base",
                             str(sim.base), "--repertoire", REP, "--primitive", HHH_CELL,
                             "--engage", "--seed", "3")
    try:
        sim.proc.wait(240)  # --duration: it stops by itself
    finally:
        text = sim.stop(signal.SIGINT, timeout_s=60)
        finish(nodes, nodes_out)
        rec.close()
    assert sim.returncode == 0, text
    texts = [m.text for m in rec.msgs if m.get_type() == "STATUSTEXT"]
    return positions(rec.msgs), texts, text


def test_same_seeds_same_scripted_flight_identical_positions() -> None:
    """Two lockstep runs of the same scripted flight (3 vehicles, 60 simulated s: take-off,
    engage, fly HHH) give identical GLOBAL_POSITION_INT and LOCAL_POSITION_NED streams, compared
    message by message on the vehicles' time_boot_ms; and the vehicles did fly (they left their
    start points in OFFBOARD, with no failsafe)."""
    n, duration = 3, 60.0
    a, texts_a, _ = scripted_flight(n, duration)
    b, texts_b, _ = scripted_flight(n, duration)
    # 5 Hz each, 2 messages, n vehicles: what a run should hold; both runs got nearly all
    expected = 2 * 5 * n * duration
    common = a.keys() & b.keys()
    assert len(common) >= 0.95 * expected, (len(a), len(b), len(common), expected)
    diff = [k for k in sorted(common) if a[k] != b[k]]
    assert not diff, f"{len(diff)} of {len(common)} differ, first {diff[0]}: {a[diff[0]]} vs " \
        f"{b[diff[0]]}"
    # the flight is not trivially identical: the vehicles flew off after engaging
    last = max(k[2] for k in common)
    for s in range(1, n + 1):
        first = a[(s, "LOCAL_POSITION_NED", min(k[2] for k in common if k[0] == s
                                                 and k[1] == "LOCAL_POSITION_NED"))]
        end = a[(s, "LOCAL_POSITION_NED", max(k[2] for k in common if k[0] == s
                                               and k[1] == "LOCAL_POSITION_NED"))]
        assert abs(end[1] - first[1]) + abs(end[2] - first[2]) > 20.0, (s, first, end)
        assert end[3] < -15.0, f"vehicle {s} not at altitude: z = {end[3]}"  # NED: up is -
    assert last >= (duration - 1) * 1000
    for texts in (texts_a, texts_b):
        assert not [t for t in texts if "Failsafe" in t], texts


def test_killed_participant_is_dropped_the_others_fly_on(tmp_path: Path) -> None:
    """One node process per vehicle; kill -9 one of them in flight: the simulator drops it
    after --lockstep-timeout (a STATUSTEXT from its vehicle), simulated time goes on, the
    other vehicles stay in OFFBOARD with their nodes alive, the orphaned vehicle falls back to
    holding (PX4's offboard-loss failsafe, on simulated time), and the exit summary lists the
    dropped participant with the reason."""
    n, victim = 3, 2
    rec = Recorder()
    stats = tmp_path / "stats.json"
    try:
        sim = SimProcess("--lockstep", "--speed", "max", "--lockstep-timeout", "2",
                         "--autostart", "20", "--seed", "1", "--rate", "ATTITUDE=0",
                         vehicles=n, gcs_port=rec.port, stats=stats).start()
    except BaseException:
        rec.close()
        raise
    base = sim.base
    nodes = [start("onboard", "--lockstep", "--sysid", str(s), "--autopilot",
                   f"udpout:127.0.0.1:{base + s}", "--swarm", f"udpout:127.0.0.1:{base}",
                   "--repertoire", REP, "--primitive", HHH_CELL, "--engage", "--seed", "1")
             for s in range(1, n + 1)]
    try:
        def offboard(s: int) -> bool:
            hb = rec.latest(s, "HEARTBEAT")
            return hb is not None and (hb.custom_mode >> 16) & 0xFF == 6

        rec.wait(lambda: all(offboard(s) for s in range(1, n + 1)), 120,
                 "every vehicle in OFFBOARD")
        os.kill(nodes[victim - 1][0].pid, signal.SIGKILL)
        t_kill = rec.latest(1, "GLOBAL_POSITION_INT").time_boot_ms
        rec.wait(lambda: any(m.get_type() == "STATUSTEXT" and m.get_srcSystem() == victim
                             and f"Lockstep: {victim}/191 dropped" in m.text
                             for m in list(rec.msgs)), 60, "the dead node dropped")
        # simulated time goes on without it: 60 s more for every vehicle
        rec.wait(lambda: all((m := rec.latest(s, "GLOBAL_POSITION_INT")) is not None
                             and m.time_boot_ms > t_kill + 60_000 for s in range(1, n + 1)),
                 120, "60 simulated seconds after the kill")
        assert all(offboard(s) for s in range(1, n + 1) if s != victim)
        assert not offboard(victim)
        failsafe = {m.get_srcSystem() for m in list(rec.msgs) if m.get_type() == "STATUSTEXT"
                    and "Failsafe: offboard signal lost" in m.text}
        assert failsafe == {victim}, failsafe
        assert all(p.poll() is None for i, (p, _) in enumerate(nodes) if i != victim - 1)
    finally:
        outs = [finish(p, o) for p, o in nodes]
        sim_text = sim.stop(signal.SIGINT, timeout_s=60)
        rec.close()
    assert sim.returncode == 0, sim_text
    assert "Traceback" not in "".join(outs), outs
    summary = json.loads(sim_text.split("mfswarm sim: stopped: ")[1].splitlines()[0])
    left = summary["lockstep"]["left"]
    dropped = [x for x in left if x["reason"] != "left"]
    assert [(x["vehicle"], x["participant"], x["reason"]) for x in dropped] == [
        (victim, f"{victim}/191", "no answer for 2 s")], left
    assert dropped[0]["at_s"] * 1000 >= t_kill - 1000
    assert json.loads(stats.read_text())["lockstep"]["left"] == left


def test_flight_start_up_fails_at_once_with_what_the_exited_process_said(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A flight whose onboard nodes cannot start (here: their repertoire file is missing) fails
    as soon as the process has exited, naming it, with its stderr, instead of waiting a minute
    for a swarm that will never be heard (as the one unexplained closed-loop failure of
    2026-12-25 did, with nothing printed)."""
    from sim.flighttest import swarm

    missing = tmp_path / "missing.npz"
    with (pytest.raises(AssertionError, match="mfswarm onboard exited with code 2 during "
                                              "start-up"),
          swarm(2, "max", "--repertoire", str(missing))):
        pass
    err = capsys.readouterr().err
    assert "--- onboard stderr" in err and f"repertoire file {missing}: cannot read it" in err
    assert "onboard exit 2" in err


def test_flight_whose_ground_station_cannot_start_leaves_no_simulator_running(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """If the test's ground station cannot be built (its socket cannot bind, say) after the
    simulator has started, ``swarm()`` raises that error and stops the simulator: no process
    is left running for the rest of the session."""
    import sim.flighttest as ft

    started: list[ft.SimProcess] = []

    class Recorded(ft.SimProcess):
        def start(self) -> ft.SimProcess:
            started.append(self)
            return super().start()

    def no_gcs(*args: object, **kwargs: object) -> None:
        raise OSError("no socket for the ground station (test)")

    monkeypatch.setattr(ft, "SimProcess", Recorded)
    monkeypatch.setattr(ft, "Gcs", no_gcs)
    with pytest.raises(OSError, match="no socket for the ground station"), ft.swarm(2, "max"):
        pass
    assert len(started) == 1 and started[0].proc is not None
    assert started[0].returncode is not None  # stopped, not left running
