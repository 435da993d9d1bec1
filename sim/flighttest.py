"""Scripted flight tests: start ``mfswarm sim`` and ``mfswarm onboard --sim N`` as real processes,
talk to them over loopback UDP as a ground station would (sysid 255, compid 190), fly a
primitive and record the flight. Used by the integration tests and by ``bench/closed_loop.py``.

The simulator and the nodes always run in lockstep (``--lockstep``, docs/mavsim.md): a busy
host slows a flight down but cannot change it, so no timeout needs loosening (PX4's 1-s
COM_OF_LOSS_T stays; nothing here sets it). The ground station here is not a participant: it
lives in wall time, its retries and timeouts are wall seconds, and it judges the flight on the
simulator's clock (``time_boot_ms``), however fast that runs.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mfbase.autopilots import Autopilot, of_heartbeat
from mfbase.mavlink import (
    VEHICLE_SYSIDS,
    DatagramSocket,
    Encoder,
    FrameDecoder,
    multicast_socket,
)
from sim.simprocess import SimProcess, free_port  # noqa: F401  (tests and benches import it here)

ROOT = Path(__file__).resolve().parents[1]
M = mavlink
GCS_SYSID, GCS_COMPID = 255, M.MAV_COMP_ID_MISSIONPLANNER  # DESIGN "MAVLink contract"
AUTOPILOT, ONBOARD = M.MAV_COMP_ID_AUTOPILOT1, M.MAV_COMP_ID_ONBOARD_COMPUTER
SELECT, ENGAGE = M.MAV_CMD_USER_1, M.MAV_CMD_USER_2  # select a primitive, engage / disengage


# Pass/fail thresholds of the closed-loop flight tests (tests/test_closed_loop.py). A flight is
# one random draw (the nodes' timing is not deterministic), so each threshold is set from the
# batch simulator's distribution of single runs of the same behaviour, far enough out that a
# correct system fails about never; bench/flight_test_calibration.py measures the rates and
# docs/closed_loop.md quotes them.
# The primitives are the published repertoire's cells the thresholds were calibrated on (the
# file's automatic labels HHH, LHL, HLH when they were chosen from the stored means; since the
# file carries predictions its labels follow the prediction means and name other cells).
HHH_CELL = "5,82,6"  # exploring, high network, high localization spread
FLIES_OFF_MPS = 1.5  # HHH: swarm mean speed [m/s] over the first 200 s must exceed this
SWITCH_FROM, SWITCH_TO, SWITCH_AT_S, SWITCH_END_S = "0,96,3", "4,22,7", 400.0, 600.0  # LHL, HLH
WEB_MIN = 0.35  # LHL: best network coverage over 200-400 s must reach this
BROKEN_MAX = 0.55  # HLH: mean network coverage over 500-600 s (after the switch) at most this
KEEPS_FLYING_MPS = 0.5  # swarm mean speed [m/s] over 500-600 s must exceed this


def network_series(pos: np.ndarray, scn) -> np.ndarray:  # noqa: ANN001
    """Network coverage of each sampled swarm state, under ``scn``'s descriptor rules.

    pos: (T, n, 2) float64 [m], area frame. Returns (T,) float64 (fraction of the normaliser).
    """
    from sim.descriptors import network_percent

    d = scn.descriptors
    return np.array([network_percent(np.ascontiguousarray(p), scn.comm_radius_m,
                                     d.network_grouping == "ffi2020",
                                     d.network_disc == "polygon64", d.network_pi) for p in pos])


def mean_speed_mps(pos: np.ndarray) -> float:
    """Swarm mean speed [m/s] from positions sampled once a second: pos (T, n, 2) [m]."""
    return float(np.linalg.norm(np.diff(pos, axis=0), axis=2).mean())


def mfswarm(*args: str, output: int = subprocess.PIPE) -> subprocess.Popen:
    """``mfswarm ARGS`` (``python -m mfswarm_cli``) in a subprocess, from the repository root;
    stdout and stderr to ``output`` (pipes, read by :func:`stop`; ``subprocess.DEVNULL`` for a
    process whose output nobody reads, which could otherwise fill a pipe and block)."""
    env = dict(os.environ)
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))
    return subprocess.Popen([sys.executable, "-m", "mfswarm_cli", *args], cwd=ROOT, env=env,
                            stdout=output, stderr=output, text=True)


def stop(p: subprocess.Popen, timeout: float = 5.0) -> tuple[str, str]:
    if p.poll() is None:
        p.terminate()
        try:
            return p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
    return p.communicate()


class Gcs:
    """A minimal MAVLink ground station on the swarm radio (a member socket), as in the field:
    vehicles are known from their swarm telemetry, autopilot commands reach them through their
    onboard nodes. A second socket can listen on the simulator's direct GCS link.

    Synchronous (the test's own thread, no event loop): :meth:`poll` drains both sockets. It
    packs, splits and sets up multicast with :mod:`mfbase.mavlink`, as the real ground station
    does."""

    def __init__(self, gcs_port: int, swarm_port: int, mcast_group: str | None = None) -> None:
        self.enc = Encoder(GCS_SYSID, GCS_COMPID)
        self.decoder = FrameDecoder()
        # a simulator far faster than real time: room for what arrives while this process waits
        direct = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        direct.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        direct.bind(("127.0.0.1", gcs_port))
        self.direct = DatagramSocket(direct, self._receiver("direct"), serve=False)
        if mcast_group is None:
            radio = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            radio.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
            radio.bind(("127.0.0.1", 0))
            self.swarm_addr = ("127.0.0.1", swarm_port)
        else:  # a member of a multicast swarm segment on loopback
            radio = multicast_socket(mcast_group, swarm_port, "127.0.0.1", rcvbuf=8 << 20)
            self.swarm_addr = (mcast_group, swarm_port)
        self.radio = DatagramSocket(radio, self._receiver("radio"), serve=False)
        self.vehicle_addr: dict[int, tuple[str, int]] = {}
        self.processes: dict[str, subprocess.Popen] = {}  # set by swarm()
        self.log: list[tuple[float, str, object]] = []  # (wall time, source, message)
        self.latest: dict[tuple[int, int, str], object] = {}

    def close(self) -> None:
        self.direct.close()
        self.radio.close()

    def send_swarm(self, msg) -> None:  # noqa: ANN001
        """Send ``msg`` (sequence-numbered, as the GCS) on the swarm radio."""
        self.radio.sendto(self.enc.pack(msg), self.swarm_addr)

    def heartbeat(self) -> None:
        self.send_swarm(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0,
                                                    0, M.MAV_STATE_ACTIVE, 3))

    def _receiver(self, src: str):  # noqa: ANN202
        def received(data: bytes, addr: tuple[str, int]) -> None:
            now = time.time()
            for m, _frame in self.decoder.decode(data):
                sysid, compid = m.get_srcSystem(), m.get_srcComponent()
                self.latest[(sysid, compid, m.get_type())] = m
                self.log.append((now, src, m))
                if compid == AUTOPILOT and sysid in VEHICLE_SYSIDS:
                    self.vehicle_addr.setdefault(sysid, addr)
        return received

    def poll(self, duration: float = 0.0) -> None:
        """Handle what both sockets hold, for ``duration`` wall seconds (0: once)."""
        end = time.time() + duration
        while True:
            got = self.direct.drain() + self.radio.drain()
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
        """A command to vehicle ``sysid``'s autopilot, over the swarm radio (its node relays)."""
        self.command_swarm(sysid, AUTOPILOT, command, *params)

    def command_swarm(self, sysid: int, compid: int, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.send_swarm(M.MAVLink_command_long_message(sysid, compid, command, 0, *p))

    def acks(self, command: int, compid: int, result: int | None = None) -> set[int]:
        """sysids that acknowledged ``command`` from ``compid`` (with ``result`` if given)."""
        return {m.get_srcSystem() for _, _, m in self.log
                if m.get_type() == "COMMAND_ACK" and m.command == command
                and m.get_srcComponent() == compid and (result is None or m.result == result)}


@contextmanager
def swarm(n: int, speed: float | str, *onboard_args: str, sim_args: tuple[str, ...] = ()):
    """Simulator + ``n`` onboard nodes + a :class:`Gcs` on the swarm radio; yields (gcs, base).

    The simulator gets no direct GCS link and puts no telemetry on the radio itself: everything
    the GCS hears comes through the onboard nodes' routing, as on real drones. The nodes are
    the simulator's lockstep participants and ``speed`` is a cap (``"max"``: none).

    The simulator is started first, on a port base of :func:`sim.simprocess.draw_port_base`
    (outside the ephemeral ports, retried if another session took it), and the nodes only once
    it has bound its ports and said so. Until 2026-12-25 the base was a free *ephemeral* port,
    so in the second or two before the simulator bound its block any socket bound to port 0
    (this ground station's radio socket, the other xdist worker's nodes and clients) could take
    a vehicle's port; the simulator then exited ("cannot bind", no traceback) and the flight
    waited 60 s for a swarm that was not there. Either process exiting during start-up now
    fails the flight at once, with its stderr.
    """
    speed = str(speed)
    sim = SimProcess("--speed", speed, "--radio-telemetry-hz", "0", "--lockstep", *sim_args,
                     vehicles=n).start()
    base = sim.base
    gcs = None
    nodes = None
    failed = False
    try:
        gcs = Gcs(0, base)  # inside the try: a ground station that cannot bind stops the sim
        nodes = mfswarm("onboard", "--sim", str(n), "--port-base", str(base), "--speed",
                        speed, "--lockstep", *onboard_args)
        gcs.processes = {"sim": sim.proc, "onboard": nodes}

        def nodes_heard() -> set[int]:
            return {s for (s, c, t) in gcs.latest if c == ONBOARD and t == "HEARTBEAT"}

        def up() -> bool:
            for name, code in (("sim", sim.returncode), ("onboard", nodes.poll())):
                if code is not None:
                    raise AssertionError(f"mfswarm {name} exited with code {code} during "
                                         "start-up (its stderr follows)")
            return len(gcs.vehicle_addr) == n and len(nodes_heard()) == n

        try:
            gcs.wait(up, 60, f"{n} vehicles and their onboard nodes on the swarm radio")
        except AssertionError:
            print(f"swarm start-up on port base {base}: vehicles heard "
                  f"{sorted(gcs.vehicle_addr)}, onboard nodes heard {sorted(nodes_heard())}; "
                  f"sim exit {sim.returncode}, onboard exit {nodes.poll()}", file=sys.stderr)
            raise
        yield gcs, base
    except BaseException:
        failed = True
        raise
    finally:
        outs = []
        if nodes is not None:
            outs.append(("onboard", stop(nodes)[1]))
        outs.append(("sim", sim.stop(timeout_s=5.0)))
        if gcs is not None:
            gcs.close()
        for name, err in outs:
            if failed or "Traceback" in (err or ""):  # a failed flight: what each process said
                tail = "\n".join((err or "").splitlines()[-40:])
                print(f"--- {name} stderr (last 40 lines) ---\n{tail}", file=sys.stderr)


def _pos_of(msg, scn) -> tuple[float, float]:  # noqa: ANN001
    from mfbase.geo import latlon_to_area

    return latlon_to_area(msg.lat * 1e-7, msg.lon * 1e-7, scn.area.origin_lat_deg,
                          scn.area.origin_lon_deg)


def autopilot_of(gcs: Gcs, sysid: int) -> Autopilot | None:
    """Vehicle ``sysid``'s autopilot personality, from its latest HEARTBEAT (None: unheard)."""
    return of_heartbeat(gcs.latest.get((sysid, AUTOPILOT, "HEARTBEAT")))


def in_companion_mode(gcs: Gcs, sysid: int) -> bool:
    """Vehicle ``sysid`` is in its autopilot's companion mode (PX4 OFFBOARD, ArduPilot
    GUIDED)."""
    hb = gcs.latest.get((sysid, AUTOPILOT, "HEARTBEAT"))
    ap = of_heartbeat(hb)
    return ap is not None and ap.is_mode(hb.custom_mode, ap.companion_mode)


def takeoff_all(gcs: Gcs, n: int, altitude: float = 20.0, timeout: float = 60.0) -> None:
    """Arm and take off vehicles 1..n (through their onboard nodes' routing, re-sending to those
    that have not acknowledged); wait until all are near ``altitude`` [m]. ArduPilot vehicles
    are put in GUIDED first (their take-off needs it) and get param7 above home; the scenario's
    origin is at 0 m AMSL, so PX4's AMSL param7 is the same number."""
    gcs.wait(lambda: len(gcs.vehicle_addr) == n and all(
        autopilot_of(gcs, s) is not None for s in range(1, n + 1)), timeout, "vehicle telemetry")
    nan = float("nan")
    aps = {s: autopilot_of(gcs, s) for s in range(1, n + 1)}

    def mode_params(s: int) -> tuple[float, ...] | None:
        ap = aps[s]
        return None if ap.takeoff_mode is None else ap.set_mode_params(ap.takeoff_mode)

    def takeoff_params(s: int) -> tuple[float, ...]:
        return 0, 0, 0, nan, nan, nan, aps[s].takeoff_param7(altitude, 0.0)

    for command, params in ((M.MAV_CMD_DO_SET_MODE, mode_params),
                            (M.MAV_CMD_COMPONENT_ARM_DISARM, lambda s: (1,)),
                            (M.MAV_CMD_NAV_TAKEOFF, takeoff_params)):
        since = len(gcs.log)
        end = time.time() + timeout
        targets = {s for s in range(1, n + 1) if params(s) is not None}
        while True:
            done = {m.get_srcSystem() for _, _, m in gcs.log[since:]
                    if m.get_type() == "COMMAND_ACK" and m.command == command
                    and m.get_srcComponent() == AUTOPILOT and m.result == M.MAV_RESULT_ACCEPTED}
            missing = targets - done
            if not missing:
                break
            if time.time() > end:
                raise AssertionError(f"vehicles {sorted(missing)} did not accept {command}")
            for s in missing:
                gcs.command_vehicle(s, command, *params(s))
            gcs.heartbeat()
            gcs.poll(0.5)

    def up() -> bool:
        return all(getattr(gcs.latest.get((s, AUTOPILOT, "GLOBAL_POSITION_INT")), "relative_alt", 0)
                   > (altitude - 1.0) * 1000 for s in range(1, n + 1))

    gcs.wait(up, timeout, "all vehicles at altitude")


def sweep(gcs: Gcs, n: int, command: int, *params: float, timeout: float = 60.0,
          since: int = 0) -> None:
    """Send ``command`` to every onboard node: broadcast, then re-send to each node that has not
    accepted it (in ``gcs.log`` after index ``since``) until all have, or ``timeout`` [wall s].
    Commands and acks may be lost on the radio, and a node refuses to engage until its vehicle
    is armed and in the air, so one broadcast is not enough."""
    end = time.time() + timeout
    gcs.command_swarm(0, ONBOARD, command, *params)

    def accepted() -> set[int]:
        return {m.get_srcSystem() for _, _, m in gcs.log[since:]
                if m.get_type() == "COMMAND_ACK" and m.command == command
                and m.get_srcComponent() == ONBOARD and m.result == M.MAV_RESULT_ACCEPTED}

    while True:
        gcs.poll(0.5)
        missing = set(range(1, n + 1)) - accepted()
        if not missing:
            return
        if time.time() > end:
            why = [m.text for _, _, m in gcs.log if m.get_type() == "STATUSTEXT"
                   and m.get_srcComponent() == ONBOARD and m.get_srcSystem() in missing][-5:]
            raise AssertionError(f"nodes {sorted(missing)} did not accept command {command}: "
                                 f"{why}")
        gcs.heartbeat()
        for s in missing:
            gcs.command_swarm(s, ONBOARD, command, *params)


def engage_all(gcs: Gcs, n: int, timeout: float = 60.0) -> None:
    """Engage every node (see :func:`sweep`)."""
    sweep(gcs, n, ENGAGE, 1, timeout=timeout, since=len(gcs.log))


def sim_time_s(log: list) -> float:
    """The simulator's clock [s]: ``time_boot_ms`` of the newest vehicle position in ``log``
    (a :attr:`Gcs.log`); 0 before any. One simulator process stamps every vehicle."""
    for _wall, _src, m in reversed(log):
        if m.get_type() == "GLOBAL_POSITION_INT" and m.get_srcComponent() == AUTOPILOT:
            return m.time_boot_ms / 1000.0
    return 0.0


def fly(n: int, speed: float | str, repertoire: str, primitive: str, *, seed: int = 0,
        emitter: int = 0, duration_s: float = 800.0, scenario: str | None = None,
        switch_to: str | None = None, switch_at_s: float | None = None,
        sim_args: tuple[str, ...] = (), onboard_args: tuple[str, ...] = (),
        stall_s: float = 60.0) -> dict:
    """Fly ``primitive`` of ``repertoire`` with ``n`` simulated vehicles for ``duration_s``
    simulated seconds after every vehicle is in its companion mode (PX4 OFFBOARD, ArduPilot
    GUIDED: ``sim_args`` may hold ``--autopilot``), and return the record.

    ``speed``: a cap on simulated seconds per wall second (lockstep), ``"max"`` for none. The
    flight fails if simulated time stands still for ``stall_s`` wall seconds.
    Returns a dict with ``log`` (:class:`sim.flightlog.FlightLog`, the simulator's time [s] from
    the moment every vehicle was in OFFBOARD), ``acks`` and ``gcs`` (the :class:`Gcs`, closed).
    ``switch_at_s`` is on the same clock: the switch is sent when the ground station hears
    that time, so in lockstep at a high rate it lands a little later (``switched_at_s``).
    """
    from mfbase.scenario import Scenario
    from onboard.repfile import read_flight_repertoire
    from sim.flightlog import FlightLog

    rep = read_flight_repertoire(repertoire)
    scn = (Scenario.load(scenario) if scenario
           else Scenario.from_yaml(rep.scenario_yaml))
    flat = rep.resolve(primitive)
    extra = ("--scenario", scenario) if scenario else ()
    with swarm(n, speed, "--repertoire", repertoire, "--seed", str(seed), *extra, *onboard_args,
               sim_args=("--seed", str(seed), "--emitter", str(emitter), *extra,
                         *sim_args)) as (gcs, _):
        takeoff_all(gcs, n)
        sweep(gcs, n, SELECT, flat, rep.repertoire_id, since=len(gcs.log))
        engage_all(gcs, n)
        gcs.wait(lambda: all(in_companion_mode(gcs, s) for s in range(1, n + 1)), 30,
                 "every vehicle in its companion mode (OFFBOARD, GUIDED)")
        # Times are the simulator's own (GLOBAL_POSITION_INT.time_boot_ms), not this process's
        # receive time x speed: a busy test process reads late, and that must not shift the log.
        t0 = sim_time_s(gcs.log)
        start = len(gcs.log)
        switched_at = None
        last_hb = 0.0
        progress = (t0, time.time())  # (simulated s, wall s) when it last moved
        while (now := sim_time_s(gcs.log)) - t0 < duration_s:
            if now > progress[0]:
                progress = (now, time.time())
            elif time.time() - progress[1] > stall_s:
                raise AssertionError(f"simulated time stopped at {now - t0:.0f} of "
                                     f"{duration_s:.0f} s for {stall_s:g} s (no vehicle "
                                     "telemetry?)")
            if time.time() - last_hb > 0.5:
                gcs.heartbeat()
                last_hb = time.time()
            if (switch_to is not None and switched_at is None and switch_at_s is not None
                    and now - t0 >= switch_at_s):
                gcs.command_swarm(0, ONBOARD, SELECT, rep.resolve(switch_to), rep.repertoire_id)
                switched_at = now - t0
            gcs.poll(0.02)
        log = FlightLog()
        t = t0
        for _wall, _src, m in gcs.log[start:]:
            kind = m.get_type()
            if kind == "GLOBAL_POSITION_INT" and m.get_srcComponent() == AUTOPILOT:
                t = m.time_boot_ms / 1000.0
                log.add_position(m.get_srcSystem(), t - t0, *_pos_of(m, scn))
            elif (kind == "DEBUG_VECT" and m.get_srcComponent() == ONBOARD
                  and str(m.name).rstrip("\x00") == "EMIT"):
                log.add_prediction(m.get_srcSystem(), t - t0, m.y, m.x)  # as heard then
        return {"log": log, "scenario": scn, "flat": flat, "gcs": gcs,
                "select_acks": gcs.acks(SELECT, ONBOARD), "switched_at_s": switched_at}
