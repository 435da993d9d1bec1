"""The MAVLink vehicle simulator: N vehicles, their sockets, the physics loop and the radio.

One asyncio event loop runs everything; nothing blocks it. Each physics tick (``physics_hz`` in
simulated time) the world

1. lets every vehicle choose its setpoints (:meth:`Vehicle.update`),
2. steps the horizontal motion of all vehicles at once with :func:`sim.dynamics.step_point_masses`
   (the batch simulator's dynamics, MODEL 3) and the vertical motion with an acceleration- and
   rate-limited climb-rate tracker,
3. sends the telemetry that is due (a heap of per-vehicle, per-message deadlines), the RSS readings
   and the swarm-radio telemetry.

Free-running, the loop follows the wall clock x ``speed``: if it falls behind, it catches up with
back-to-back fixed-dt steps; beyond ``CATCHUP_TICKS`` ticks behind it steps once over the whole gap
(the dynamics work at any dt, up to ``MAX_STEP_S``) and counts an overrun. ``stats()`` reports
both. In lockstep (:mod:`sim.mavsim.lockstep`) every step is one fixed dt, taken when every
participant has answered the previous one, no faster than ``speed`` (``inf``: as fast as the
participants go).

Layout: the two loops are :class:`~sim.mavsim._world_run.RunLoopsMixin` (``_world_run``); this
module holds the world's state, receive path, physics, telemetry schedule and statistics, and
:func:`serve`.
"""

from __future__ import annotations

import asyncio
import heapq
import json
import math
import os
import signal
import sys
import time
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mfbase.cliutil import stop_event_on_signals
from mfbase.mavlink import DatagramSocket, FrameDecoder, LinkStats
from mfbase.ports import autopilot_port, swarm_port
from sim.dynamics import step_point_masses
from sim.rf import rss_db_d2

from ._world_run import CATCHUP_TICKS as CATCHUP_TICKS
from ._world_run import MAX_STEP_S as MAX_STEP_S
from ._world_run import RunLoopsMixin
from .clock import SimClock
from .config import SimConfig
from .lockstep import Lockstep
from .personality import SIM_AUTOPILOTS
from .radio import SwarmRadio
from .vehicle import STREAMS, Vehicle

M = mavlink
RSS = -1
RADIO_HB = -2
RADIO_GPI = -3
SYSTEM_TIME = M.MAVLINK_MSG_ID_SYSTEM_TIME


class World(RunLoopsMixin):
    """The simulator. Build with a :class:`SimConfig`, then ``await run()``."""

    def __init__(self, cfg: SimConfig) -> None:
        cfg.validate()
        self.cfg = cfg
        scn = cfg.scenario
        n = cfg.vehicles
        self.n = n
        self.dt = 1.0 / cfg.physics_hz
        self.clock = SimClock(cfg.speed, lockstep=cfg.lockstep)
        self.sim_t = 0.0
        ss = np.random.SeedSequence(cfg.seed)
        s_start, s_rss, s_radio = ss.spawn(3)
        self.rng_rss = np.random.default_rng(s_rss)
        start = np.random.default_rng(s_start)
        w, h = scn.area.width_m, scn.area.height_m
        if scn.start_positions == "integer_uniform":
            self.pos = np.column_stack([start.integers(0, int(w) + 1, n),
                                        start.integers(0, int(h) + 1, n)]).astype(np.float64)
        else:
            self.pos = np.column_stack([start.uniform(0, w, n), start.uniform(0, h, n)])
        self.vel = np.zeros((n, 2))
        self.vsp = np.zeros((n, 2))
        self.acc = np.zeros((n, 2))
        self.alt = np.zeros(n)  # height above home [m], >= 0
        self.vz = np.zeros(n)  # climb rate, up [m/s]
        self.wsp = np.zeros(n)
        self.acc_up = np.full(n, 4.0)
        self.acc_dn = np.full(n, 3.0)
        self.emitter = scn.emitters[cfg.emitter]
        self.gcs = [(h_, p) for h_, p in cfg.gcs]
        self.tx = [0, 0]  # packets, bytes
        self.counters: dict[str, int] = defaultdict(int)
        self.rx = LinkStats()
        self.decoder = FrameDecoder(cfg.signing_key, self.rx)
        self.autopilots = cfg.autopilots()
        self.vehicles = [Vehicle(self, i, SIM_AUTOPILOTS[self.autopilots[i].key])
                         for i in range(n)]
        self.radio = SwarmRadio(self, np.random.default_rng(s_radio))
        self.lockstep = Lockstep(self) if cfg.lockstep else None
        self._heap: list[tuple[float, int, int, int, int]] = []
        self._defaults = {getattr(M, f"MAVLINK_MSG_ID_{name}"): (1.0 / hz if hz > 0 else -1.0)
                          for name, hz in cfg.rates_hz.items()}
        self._faults = sorted(cfg.faults, key=lambda f: f.at_s)
        self.lag_max = 0.0
        self.lag_sum = 0.0
        self.ticks = 0
        self.overruns = 0
        self.catchup_steps = 0
        self._cpu0 = time.process_time()
        self._wall0 = time.monotonic()
        self._transports: list[Any] = []
        self._events: list[str] = []

    # ------------------------------------------------------------------ utilities
    def log(self, text: str) -> None:
        """An event line on stderr (suppressed by ``quiet``)."""
        if not self.cfg.quiet:
            print(f"[sim t={self.sim_t:8.2f}] {text}", file=sys.stderr, flush=True)

    def default_interval(self, msgid: int) -> float:
        """Default stream interval of ``msgid`` [s] (<= 0: off)."""
        return self._defaults.get(msgid, -1.0)

    def set_interval(self, v: Vehicle, msgid: int, interval: float) -> None:
        """Change vehicle ``v``'s stream ``msgid`` to ``interval`` s (<= 0: off)."""
        v.intervals[msgid] = interval
        g = v.gen.get(msgid, 0) + 1
        v.gen[msgid] = g
        if interval > 0:
            heapq.heappush(self._heap, (self.sim_t + min(interval, self.dt), v.idx, msgid, g, 0))

    def _schedule_initial(self) -> None:
        n = self.n
        for v in self.vehicles:
            phase = v.idx / n  # spread the vehicles' messages over each period
            for msgid, iv in self._defaults.items():
                if msgid not in STREAMS:
                    continue
                v.intervals[msgid] = iv
                v.gen[msgid] = 0
                if iv > 0:
                    heapq.heappush(self._heap, (phase * iv, v.idx, msgid, 0, 0))
            for kind, hz in ((RSS, self.cfg.rss_hz), (RADIO_HB, 1.0 if self.cfg.radio_telemetry_hz
                                                      > 0 else 0.0),
                             (RADIO_GPI, self.cfg.radio_telemetry_hz)):
                if hz > 0:
                    v.intervals[kind] = 1.0 / hz
                    v.gen[kind] = 0
                    heapq.heappush(self._heap, (phase / hz, v.idx, kind, 0, 0))

    # ------------------------------------------------------------------ receive
    def vehicle_rx(self, v: Vehicle, data: bytes, addr: tuple[str, int]) -> None:
        """A datagram arrived on vehicle ``v``'s autopilot port."""
        t = max(self.clock.now(), self.sim_t)
        msgs = self.decoder.decode(data)
        ls = self.lockstep
        p = None
        if ls is not None:
            # the lockstep messages are the simulator's clock, not the vehicle's data link:
            # they pass link faults and dead vehicles (a companion's clock keeps running)
            kept = []
            for item in msgs:
                if item[0].get_msgId() == SYSTEM_TIME:
                    ls.on_system_time(v, addr, item[0])
                else:
                    kept.append(item)
            msgs = kept
            p = ls.participant(v, addr) if ls.started else None
        if not v.link_up(self.sim_t):
            self.counters["rx_dropped_link_down"] += len(msgs)
            return
        for msg, frame in msgs:
            if p is not None:
                p.queue.append((msg, frame))  # handled at the step boundary, in a fixed order
            else:
                self.handle(v, msg, frame, addr, t)

    def handle(self, v: Vehicle, msg: Any, frame: bytes, addr: tuple[str, int],
               t: float) -> None:
        """Let vehicle ``v`` act on one message; a handler error is counted, never raised."""
        try:
            v.handle(msg, frame, addr, t)
        except Exception as exc:  # noqa: BLE001
            # a well-formed packet with absurd content must not kill the simulator
            self.counters["handler_errors"] += 1
            self.log(f"vehicle {v.sysid}: dropped {msg.get_type()}: {exc!r}")

    # ------------------------------------------------------------------ physics
    def step(self, t: float, dt: float) -> None:
        """Advance every vehicle by ``dt`` seconds to time ``t``."""
        self.sim_t = t
        if self.lockstep is not None:
            self.clock.advance(t)
        while self._faults and self._faults[0].at_s <= t:
            f = self._faults.pop(0)
            for s in f.sysids:
                self.vehicles[s - 1].inject(f.kind, f.value, t)
        for v in self.vehicles:
            v.update(t, dt)
        scn = self.cfg.scenario
        a_max = scn.vehicle.max_accel_mps2
        v_max = scn.vehicle.max_speed_mps
        # per-vehicle limits from MPC_ACC_HOR / MPC_XY_VEL_MAX, grouped (usually one group)
        groups: dict[tuple[float, float], list[int]] = {}
        for v in self.vehicles:
            key = (min(a_max, v.q("acc_hor")), min(v_max, v.q("xy_vel_max")))
            groups.setdefault(key, []).append(v.idx)
        prev = self.vel.copy()
        w, h = scn.area.width_m, scn.area.height_m
        if len(groups) == 1:
            (acc, vmax), = groups.keys()
            step_point_masses(self.pos, self.vel, self.vsp, dt, acc, vmax, w, h)
        else:
            for (acc, vmax), idx in groups.items():
                ix = np.asarray(idx)
                p, vv, sp = self.pos[ix], self.vel[ix], self.vsp[ix]
                step_point_masses(p, vv, sp, dt, acc, vmax, w, h)
                self.pos[ix] = p
                self.vel[ix] = vv
        np.divide(self.vel - prev, dt, out=self.acc)
        # vertical: climb-rate tracker with acceleration limits, ground at 0
        dw = np.clip(self.wsp - self.vz, -self.acc_dn * dt, self.acc_up * dt)
        self.vz += dw
        self.alt += self.vz * dt
        ground = self.alt <= 0.0
        if ground.any():
            self.alt[ground] = 0.0
            self.vz[ground] = np.maximum(self.vz[ground], 0.0)

    def rss(self, v: Vehicle) -> float:
        """One RSS reading [dBm] of vehicle ``v`` (MODEL 4.3): P = tx - 10 alpha log10(d) + n."""
        rf = self.cfg.scenario.rf
        dx = v.x - self.emitter[0]
        dy = v.y - self.emitter[1]
        d2 = dx * dx + dy * dy
        if self.cfg.rss_distance == "3d":
            d2 += v.h * v.h
        noise = float(self.rng_rss.normal(0.0, rf.noise_std_db)) if rf.noise_std_db > 0 else 0.0
        return rss_db_d2(d2, rf.tx_power_db, rf.path_loss_exponent) + noise

    def send_due(self, t: float) -> None:
        """Send every message whose deadline is <= ``t``."""
        vehicles = self.vehicles
        for idx, items in self.collect_due(t).items():
            self.send_items(vehicles[idx], items, t)

    def collect_due(self, t: float) -> dict[int, list[tuple[int, float | None]]]:
        """The first half of :meth:`send_due`: pop every deadline <= ``t`` (in deadline order)
        and return what each vehicle has to send, ``{vehicle index: [(kind, RSS dBm or
        None), ...]}`` in that order, for :meth:`send_items`. The parts that depend on the
        order across vehicles happen here, in deadline order: the RSS noise draws and the
        radio telemetry (delivered now; what its vehicle had due before it is sent first, as
        both share the vehicle's sequence numbers). The lockstep loop then sends vehicle by
        vehicle, each with its tick, so that the first participants start on their step while
        the simulator still encodes the others' telemetry."""
        heap = self._heap
        vehicles = self.vehicles
        radio = self.radio
        out: dict[int, list[tuple[int, float | None]]] = {}
        while heap and heap[0][0] <= t:
            due, idx, kind, gen, _ = heapq.heappop(heap)
            v = vehicles[idx]
            if v.gen.get(kind) != gen:
                continue
            iv = v.intervals.get(kind, -1.0)
            if iv <= 0:
                continue
            nxt = due + iv
            if nxt <= t:
                nxt = t + iv
            heapq.heappush(heap, (nxt, idx, kind, gen, 0))
            if v.dead:
                continue
            if kind >= 0:
                if v.link_up(t):
                    out.setdefault(idx, []).append((kind, None))
            elif kind == RSS:
                if v.link_up(t):
                    out.setdefault(idx, []).append((RSS, self.rss(v)))
            elif radio.members:
                msg = v.msg_heartbeat(t) if kind == RADIO_HB else v.msg_global_position_int(t)
                if msg is not None:
                    self.send_items(v, out.pop(idx, ()), t)
                    radio.deliver(v.enc.pack(msg), v.sysid, None)
        return out

    def send_items(self, v: Vehicle, items: Iterable[tuple[int, float | None]], t: float) -> None:
        """Build and send vehicle ``v``'s telemetry ``items`` of :meth:`collect_due` at ``t``."""
        for kind, dbm in items:
            if kind == RSS:
                v.send(v.msg_rss(t, dbm))
            else:
                msg = STREAMS[kind](v, t)
                if msg is not None:
                    v.send(msg)

    # ------------------------------------------------------------------ run
    async def start(self) -> None:
        """Bind every socket (raises MfswarmError-friendly OSError messages)."""
        cfg = self.cfg
        for v in self.vehicles:
            port = autopilot_port(v.sysid, cfg.port_base)
            v.transport = DatagramSocket.bind(
                cfg.bind, port, lambda data, addr, v=v: self.vehicle_rx(v, data, addr),
                self._socket_error)
            self._transports.append(v.transport)
        radio = DatagramSocket.bind(cfg.bind, swarm_port(cfg.port_base),
                                    self.radio.datagram_received, self._socket_error)
        self.radio.transport = radio
        self._transports.append(radio)
        # warm the numba kernel (JIT or cache load) before the clock starts
        step_point_masses(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)), 0.1, 1.0, 1.0,
                          10.0, 10.0)
        self.clock = SimClock(cfg.speed, lockstep=cfg.lockstep)
        self._cpu0 = time.process_time()
        self._wall0 = time.monotonic()
        self._schedule_initial()

    def _socket_error(self, exc: Exception) -> None:
        self.counters["socket_errors"] += 1

    def autostart(self, t: float) -> None:
        """``--autostart ALT``: arm every vehicle and take off to ALT [m] above home, through
        the vehicles' own command handling (with its checks and STATUSTEXT); an ArduPilot
        vehicle is put in GUIDED first, as a ground station does."""
        alt = self.cfg.autostart_alt_m
        if alt is None:
            return
        home_amsl = self.cfg.scenario.area.origin_alt_m
        nan = float("nan")
        for v in self.vehicles:
            ap = v.ap.ap
            if ap.takeoff_mode is not None:
                v.command(M.MAV_CMD_DO_SET_MODE, [*ap.set_mode_params(ap.takeoff_mode), 0, 0, 0, 0],
                          None, None, t)
            r = v.command(M.MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0, 0, 0, 0, 0, 0], None, None, t)
            if r == M.MAV_RESULT_ACCEPTED:
                v.command(M.MAV_CMD_NAV_TAKEOFF,
                          [0.0, 0, 0, nan, nan, nan, ap.takeoff_param7(alt, home_amsl)],
                          None, None, t)
        self.log(f"autostart: {self.n} vehicles armed, taking off to {alt:g} m")

    def close(self) -> None:
        for tr in self._transports:
            tr.close()
        self._transports.clear()

    def stats(self) -> dict:
        """Counters and timing figures (JSON-serialisable)."""
        wall = time.monotonic() - self._wall0
        cpu = time.process_time() - self._cpu0
        return {
            "vehicles": self.n,
            "speed": self.cfg.speed if math.isfinite(self.cfg.speed) else "max",
            "mode": "lockstep" if self.lockstep is not None else "free-running",
            "sim_time_s": round(self.sim_t, 3),
            "wall_time_s": round(wall, 3),
            "cpu_time_s": round(cpu, 3),
            "cpu_fraction": round(cpu / wall, 4) if wall > 0 else 0.0,
            "physics_ticks": self.ticks,
            "overruns": self.overruns,
            "catchup_steps": self.catchup_steps,
            "lag_max_s": round(self.lag_max, 4),
            "lag_mean_s": round(self.lag_sum / self.ticks, 5) if self.ticks else 0.0,
            "tx_packets": self.tx[0],
            "tx_bytes": self.tx[1],
            "rx": self.rx.as_dict(),
            "counters": dict(self.counters),
            "radio": self.radio.stats(),
            "signing": self.cfg.signing_key is not None,
            "vehicles_dead": sum(v.dead for v in self.vehicles),
            "fields_clamped": sum(sum(v.enc.clamped.values()) for v in self.vehicles),
            "lockstep": self.lockstep.stats() if self.lockstep is not None else None,
        }

    def write_stats(self, path: Path) -> None:
        """Write :meth:`stats` to ``path`` atomically (temp file + rename)."""
        tmp = path.with_name(path.name + f".tmp{os.getpid()}")
        tmp.write_text(json.dumps(self.stats(), indent=1))
        os.replace(tmp, path)


def batch_scheduling() -> bool:
    """Lockstep: run this process under Linux's SCHED_BATCH (a normal, unprivileged policy;
    ``nice`` still applies), so that its wake-ups do not preempt the sender. Each answer from a
    participant wakes the simulator; preempting the participant's process at every one of them
    turned each step into one hand-off per answer (measured: about 13,000 context switches of
    the nodes' process per 100 simulated s of 10 vehicles, 7,500 with this). False where the
    policy does not exist."""
    try:
        os.sched_setscheduler(0, os.SCHED_BATCH, os.sched_param(0))
    except (AttributeError, OSError):
        return False
    return True


async def serve(cfg: SimConfig, ready_line: bool = True) -> dict:
    """Run the simulator until SIGINT/SIGTERM or the configured duration; return the stats."""
    world = World(cfg)
    try:
        await world.start()
    except OSError as exc:
        from mfbase.errors import MfswarmError

        world.close()
        raise MfswarmError(
            f"cannot bind the simulator's UDP ports {cfg.bind}:{cfg.port_base}.."
            f"{cfg.port_base + cfg.vehicles} ({exc.strerror or exc}); is another simulator "
            "running? choose another --port-base") from exc
    stop = stop_event_on_signals()
    loop = asyncio.get_running_loop()
    if cfg.lockstep:
        batch_scheduling()
    if cfg.stats_path is not None:
        try:
            loop.add_signal_handler(signal.SIGUSR1, world.write_stats, cfg.stats_path)
        except (NotImplementedError, RuntimeError, AttributeError):
            pass
    if ready_line:
        speed = f"{cfg.speed:g}" if math.isfinite(cfg.speed) else "max"
        print(f"mfswarm sim: ready: {cfg.vehicles} vehicles, autopilot ports "
              f"{autopilot_port(1, cfg.port_base)}..{autopilot_port(cfg.vehicles, cfg.port_base)}"
              f", swarm radio {swarm_port(cfg.port_base)}, gcs "
              f"{', '.join(f'{h}:{p}' for h, p in cfg.gcs) or 'none'}, speed {speed}"
              f"{', lockstep' if cfg.lockstep else ''}"
              f"{'' if cfg.autopilot == 'px4' else ', autopilot ' + cfg.autopilot}", flush=True)
    try:
        await world.run(stop)
    finally:
        stats = world.stats()
        if cfg.stats_path is not None:
            world.write_stats(cfg.stats_path)
        world.close()
    return stats
