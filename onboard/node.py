"""The onboard node: flies the selected behaviour primitive on one drone over MAVLink.

It runs on the drone's companion computer between the autopilot (PX4 or ArduPilot Copter, told
apart by its HEARTBEAT: :mod:`mfbase.autopilots`) and the swarm network:

* **knows** its own state from the autopilot (HEARTBEAT, GLOBAL_POSITION_INT, GPS_RAW_INT,
  EXTENDED_SYS_STATE, DEBUG_VECT ``RSS``), every other vehicle's position from swarm
  GLOBAL_POSITION_INT (neighbours unheard for ``neighbour_timeout_s`` are dropped), the shared
  coverage map rebuilt from all observed positions, and the swarm's RSS readings (DEBUG_VECT
  ``RSS``) from which it makes PDOA predictions on the scenario's schedule;
* **does** the controller at the scenario's controller rate with the same ``onboard.controller``
  code the batch simulator evaluates, streams ``SET_POSITION_TARGET_LOCAL_NED`` velocity
  setpoints (type mask 3527, altitude held at ``altitude_m``) at ``setpoint_hz`` while engaged,
  in the autopilot's companion mode (PX4 OFFBOARD, ArduPilot GUIDED; leaving it is the operator
  taking over: the node disengages),
  answers the DESIGN.md commands (MAV_CMD_USER_1 select, MAV_CMD_USER_2 engage/disengage) with
  COMMAND_ACK, and sends a HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER, custom_mode = the active flat
  cell index or 0xFFFFFFFF);
* **routes** like a companion computer: its autopilot's traffic to the swarm network, swarm
  traffic addressed to its vehicle (or to all) back to the autopilot. A swarm radio is a shared,
  narrow channel, so telemetry goes out under per-message rate caps (:data:`FORWARD_HZ`, like a
  router's filters); replies and events (acks, parameters, missions, status text) always pass;
  what a GCS needs at full rate it gets on the autopilot's own telemetry link;
* **guards**: geofence, speed limit and NaN guard on every setpoint; on loss of the autopilot
  link or of its own position it stops commanding (PX4 then holds after COM_OF_LOSS_T, ArduPilot
  stops after GUID_TIMEOUT) and says so; on loss of the
  ground station it keeps flying (the swarm is autonomous) unless told to hold; switching
  primitives in flight swaps the controller parameters without a stop.

Time: the node's clock is the event loop's monotonic clock times ``speed`` (seconds of simulated
time per wall second; 1 on a real drone), so it keeps pace with ``mfswarm sim --speed X``. In
lockstep (``NodeConfig.lockstep``, with ``mfswarm sim --lockstep``) the clock is the simulator's:
each ``SYSTEM_TIME`` tick from the autopilot sets it, the node runs every job due by then (in a
fixed order, after reading what the swarm radio delivered for that step) and echoes the tick
("done"); see docs/mavsim.md, "Lockstep". Its timers (setpoint stream, controller, predictions,
link health) then run on simulated time alone, except the ground station's silence, which is
judged on both clocks because a ground station lives in wall time.
Emitter predictions are shared on the swarm as DEBUG_VECT ``EMIT`` (x = north, y = east [m]);
the number of other vehicles the node hears as NAMED_VALUE_INT ``NBRS`` (1 Hz), and the
repertoire it carries as NAMED_VALUE_INT ``REP_ID`` (its id, every 5th heartbeat).

Layout: this module holds :class:`OnboardNode`'s state, clock, lifecycle, lockstep and sending,
and :func:`run_nodes`; the node is assembled from mixins in private modules of at most 250 lines
(issue 14): ``_node_routing`` (what it hears and routes), ``_node_control`` (commands and the
periodic jobs); ``_node_defs`` holds the constants, :class:`NodeConfig`, :class:`Track` and
:class:`NodeStatus`, re-exported here.
"""

from __future__ import annotations

import asyncio
import sys
import time
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mfbase.autopilots import Autopilot
from mfbase.errors import MfswarmError
from mfbase.mavlink import Encoder, Link, make_link
from mfbase.scenario import Scenario
from onboard._node_control import ControlMixin
from onboard._node_defs import AUTOPILOT_READS as AUTOPILOT_READS
from onboard._node_defs import CMD_ENGAGE as CMD_ENGAGE
from onboard._node_defs import CMD_SELECT as CMD_SELECT
from onboard._node_defs import FORWARD_HZ as FORWARD_HZ
from onboard._node_defs import GCS_SYSID as GCS_SYSID
from onboard._node_defs import ONBOARD_COMPID as ONBOARD_COMPID
from onboard._node_defs import REPERTOIRE_ID_EVERY as REPERTOIRE_ID_EVERY
from onboard._node_defs import REPERTOIRE_ID_NAME as REPERTOIRE_ID_NAME
from onboard._node_defs import SWARM_IGNORED as SWARM_IGNORED
from onboard._node_defs import TYPE_MASK_VELOCITY as TYPE_MASK_VELOCITY
from onboard._node_defs import M as M
from onboard._node_defs import NodeConfig as NodeConfig
from onboard._node_defs import NodeStatus as NodeStatus
from onboard._node_defs import Track as Track
from onboard._node_routing import RoutingMixin
from onboard.controller import (
    decode_genome,
    enabled_mask,
    scenario_constants,
    velocity_setpoint,
)
from onboard.coverage import enter_cell, least_visited_direction
from onboard.pdoa import pdoa_predict
from onboard.repfile import NO_PRIMITIVE, FlightRepertoire
from onboard.rng import rng_from_seed


class OnboardNode(RoutingMixin, ControlMixin):
    """One drone's onboard node. ``await node.start()``, then it runs until ``node.stop()``.

    Args:
        scenario: the world's constants (controller, coverage grid, localisation, area).
        repertoire: the primitives this node may fly (None: it refuses every selection).
        autopilot_url, swarm_url: connection strings (see :mod:`mfbase.mavlink`).
        config: :class:`NodeConfig`. primitive: flat cell index to start with (not engaged).

    Raises:
        ScenarioError: an elite of ``repertoire`` lies outside ``scenario``'s genome bounds
            (:meth:`FlightRepertoire.check_genomes`).
    """

    def __init__(self, scenario: Scenario, repertoire: FlightRepertoire | None,
                 autopilot_url: str, swarm_url: str, config: NodeConfig | None = None,
                 primitive: int | None = None) -> None:
        if repertoire is not None:
            repertoire.check_genomes(scenario)  # every genome it may fly, before any link opens
        self.scn = scenario
        self.rep = repertoire
        self.cfg = config or NodeConfig()
        self.ctrl = scenario_constants(scenario)
        self.mask = enabled_mask(())
        self.autopilot: Link = make_link(autopilot_url, self._on_autopilot, "autopilot")
        self.swarm: Link = make_link(swarm_url, self._on_swarm, "swarm")
        # the autopilot's messages the node reads or forwards; the rest of its telemetry
        # (ATTITUDE, LOCAL_POSITION_NED, ...) is not even decoded
        ids = (getattr(M, f"MAVLINK_MSG_ID_{name}", None) for name in
               {*AUTOPILOT_READS, *(k for k, hz in self.cfg.forward_hz.items() if hz > 0)})
        self.autopilot.decoder.decode_ids = frozenset(i for i in ids if i is not None)
        # the swarm's telemetry the node neither reads nor relays (no target) is not decoded
        # either: with N nodes on the radio each frame reaches N - 1 of them
        self.swarm.decoder.decode_ids = frozenset(M.mavlink_map) - frozenset(
            getattr(M, f"MAVLINK_MSG_ID_{name}") for name in SWARM_IGNORED)
        if self.cfg.lockstep:
            # what one autopilot datagram (a step's telemetry and tick) makes the node send
            # goes out coalesced: the swarm's first, then the autopilot's ending with the echo
            self.autopilot.batch = (self.swarm, self.autopilot)
        self.sysid: int | None = self.cfg.sysid
        self._beats = 0  # heartbeats sent (the repertoire id goes with every 5th)
        self.enc: Encoder | None = Encoder(self.sysid, ONBOARD_COMPID) if self.sysid else None
        self.status = NodeStatus()
        nx, ny = scenario.grid_shape
        self.counts = np.zeros((nx, ny), dtype=np.int64)
        self.tracks: dict[int, Track] = {}
        self.own: Track | None = None
        self.samples: dict[int, tuple[float, float, float, float]] = {}  # sysid -> x, y, dBm, t
        self.lv = np.zeros(2)
        self.lv_ok = False
        self.new_cell = True
        self.prediction: tuple[float, float] | None = None
        self.emit_sum = np.zeros(2)
        self.emit_n = 0
        self.active = NO_PRIMITIVE
        self.params: np.ndarray | None = None
        self.engaged = False
        self.vsp = (0.0, 0.0)
        self.rng = rng_from_seed(self.cfg.seed, self.sysid or 0, ONBOARD_COMPID)
        self.ap: Autopilot | None = None  # from the autopilot's HEARTBEAT
        self._tasks: list[asyncio.Task] = []
        self._stopped = asyncio.Event()
        self._t0 = 0.0
        self._heard_autopilot = -1e9
        self._heard_position = -1e9
        self._heard_gcs = -1e9
        self._gps_fix = 3
        self._mode_request_at = -1e9
        self._mode_requests = 0
        self._engaged_setpoints = 0
        self._offboard_seen = False
        self._forwarded: dict[str, float] = {}
        self._heard_gcs_wall = -1e9
        self._auto_engaged = False
        # lockstep: the last tick [ms of simulated time], the jobs' next due times [ms]
        self._tick_ms = 0
        self._ticks = 0
        self._last_tick_wall = 0.0
        self._jobs: list[tuple[int, Callable[[], None]]] = []
        self._due_ms: list[int] = []
        self._answer_ms = 0  # the time the last tick was answered with [ms]
        self._forward_held: list[bytes] = []  # autopilot -> swarm, sent on the next tick
        if primitive is not None:
            self._select(primitive, None)

    # ----------------------------------------------------------------------------- clock
    def now(self) -> float:
        """Simulated seconds: since the node started, or in lockstep the last tick's time since
        the simulator booted."""
        if self.cfg.lockstep:
            return self._tick_ms / 1000.0
        return (asyncio.get_running_loop().time() - self._t0) * self.cfg.speed

    @property
    def ticks(self) -> int:
        """Lockstep ticks handled (0 before the first, and when not in lockstep)."""
        return self._ticks

    # ----------------------------------------------------------------------------- lifecycle
    def _job_table(self) -> list[tuple[float, Callable[[], None]]]:
        """The periodic jobs (period [simulated s], job); on one tick they run in this order."""
        return [(1.0 / self.cfg.heartbeat_hz, self._heartbeat),
                (self.scn.time.controller_period_s, self._controller_tick),
                (self.scn.localization.prediction_period_steps * self.scn.time.physics_dt_s,
                 self._predict),
                (1.0 / self.cfg.setpoint_hz, self._stream),
                (0.5, self._health)]

    async def start(self) -> None:
        """Open both links and start the node's periodic jobs."""
        self._t0 = asyncio.get_running_loop().time()
        await self.autopilot.open()
        await self.swarm.open()
        if self.cfg.lockstep:
            self._jobs = [(max(1, round(period * 1000)), job)
                          for period, job in self._job_table()]
            self._tasks = [asyncio.create_task(self._lockstep_join())]
        else:
            self._tasks = [asyncio.create_task(self._periodic(period, job))
                           for period, job in self._job_table()]
        self._heartbeat()

    async def stop(self) -> None:
        """Stop the jobs and close the links (in lockstep: leave it first)."""
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        if self.cfg.lockstep and self._ticks:
            self._send(self.autopilot, M.MAVLink_system_time_message(0, 0))  # leave
        self.autopilot.close()
        self.swarm.close()
        self._stopped.set()

    def _run_job(self, job: Callable[[], None]) -> None:
        try:
            job()
        except Exception as exc:  # noqa: BLE001 - a node must keep running
            self._say(f"internal error in {job.__name__}: {exc!r}", M.MAV_SEVERITY_ERROR)

    # ----------------------------------------------------------------------------- lockstep
    async def _lockstep_join(self) -> None:
        """Ask the autopilot for its clock (MAV_CMD_REQUEST_MESSAGE SYSTEM_TIME) every wall
        second until the first tick comes; echoing it joins. Warn if ticks stop for long."""
        warned_at = 0.0
        t0 = time.monotonic()
        while True:
            now = time.monotonic()
            if self._ticks == 0:
                cmd = M.MAVLink_command_long_message(
                    self.sysid or 0, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                    M.MAVLINK_MSG_ID_SYSTEM_TIME, 0, 0, 0, 0, 0, 0)
                if self.enc is None:  # no sysid yet: ask as an anonymous onboard computer
                    self.autopilot.send(Encoder(0, ONBOARD_COMPID).pack(cmd))
                else:
                    self._send(self.autopilot, cmd)
            last = self._last_tick_wall if self._ticks else t0
            if now - last > 10.0 and now - warned_at > 60.0:
                warned_at = now
                what = "the first" if self._ticks == 0 else "a"
                print(f"mfswarm onboard: vehicle {self.sysid or '?'}: --lockstep: no tick for "
                      f"{now - last:.0f} s waiting for {what} tick (SYSTEM_TIME) from the "
                      "autopilot; is 'mfswarm sim --lockstep' running?", file=sys.stderr,
                      flush=True)
            await asyncio.sleep(1.0)

    def _on_tick(self, msg) -> None:  # noqa: ANN001
        """A SYSTEM_TIME from our autopilot in lockstep: run what is due, then answer with the
        time of the next job due ("done; nothing to do before then": the simulator ticks this
        node again at that step, not at every step in between)."""
        ms = msg.time_boot_ms
        if self._ticks == 0 or ms > self._tick_ms:
            # the radio's deliveries for this step were sent before the tick: read them first
            self.swarm.drain()
            fwd, self._forward_held = self._forward_held, []
            for raw in fwd:  # the autopilot traffic routed to the swarm since the last tick
                self.swarm.send(raw)
            first = self._ticks == 0
            self._tick_ms = ms
            self._ticks += 1
            if first:  # the first tick (t = 0 at a lockstep start) sets the jobs' phase
                self._due_ms = [ms + period for period, _job in self._jobs]
            due = self._due_ms
            for i, (period, job) in enumerate(self._jobs):
                if due[i] <= ms:
                    due[i] += period
                    if due[i] <= ms:  # a jump in time (joined late): no burst
                        due[i] = ms + period
                    self._run_job(job)
            self._answer_ms = max(ms, min(self._due_ms))
        elif ms < self._tick_ms:
            return  # an old tick sent again: already answered
        self._last_tick_wall = time.monotonic()
        ahead = self._answer_ms - ms  # the tick's own time, or that of the next job due
        self._send(self.autopilot, M.MAVLink_system_time_message(
            msg.time_unix_usec + 1000 * ahead, (msg.time_boot_ms + ahead) & 0xFFFFFFFF))

    async def _periodic(self, period_s: float, job) -> None:  # noqa: ANN001
        loop = asyncio.get_running_loop()
        wall = period_s / self.cfg.speed
        nxt = loop.time() + wall
        while True:
            await asyncio.sleep(max(0.0, nxt - loop.time()))
            nxt += wall
            if nxt < loop.time():  # fell behind: skip, do not burst
                nxt = loop.time() + wall
            self._run_job(job)

    # ----------------------------------------------------------------------------- sending
    def _send(self, link: Link, msg: mavlink.MAVLink_message) -> None:
        if self.enc is not None:
            link.send(self.enc.pack(msg))

    def _say(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        self.status.messages.append(text)
        del self.status.messages[:-50]
        msg = M.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0)
        self._send(self.swarm, msg)

    def _heartbeat(self) -> None:
        st = self.status
        if self.engaged and not (st.autopilot_ok and st.position_ok):
            state = M.MAV_STATE_CRITICAL
        elif self.engaged:
            state = M.MAV_STATE_ACTIVE
        else:
            state = M.MAV_STATE_STANDBY
        hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID,
                                         M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                         int(self.active), state, 3)
        self._send(self.swarm, hb)
        self._send(self.autopilot, hb)
        # how many other vehicles this node hears (its neighbour inputs come from these)
        nbrs = sum(1 for s in self.tracks if s != self.sysid)
        t_ms = int(self.now() * 1000) & 0xFFFFFFFF
        self._send(self.swarm, M.MAVLink_named_value_int_message(t_ms, b"NBRS", nbrs))
        if self.rep is not None and self._beats % REPERTOIRE_ID_EVERY == 0:
            self._send(self.swarm, M.MAVLink_named_value_int_message(
                t_ms, REPERTOIRE_ID_NAME.encode(), int(self.rep.repertoire_id)))
        self._beats += 1


def warm_up(scenario: Scenario) -> None:
    """Compile (or load from numba's cache) every numba function the node calls, before any
    link opens: a first call inside the event loop would stall it for seconds, long enough for
    the node's own link timeouts and the autopilot's setpoint failsafe to trip."""
    ctrl = scenario_constants(scenario)
    params = decode_genome(np.zeros(32))
    pos = np.array([[1.0, 2.0], [3.0, 4.0]])
    velocity_setpoint(pos, 0, np.zeros(2), True, np.zeros(2), True, params, enabled_mask(()),
                      ctrl)
    rng = rng_from_seed(0)
    least_visited_direction(1.0, 1.0, np.zeros(scenario.grid_shape, dtype=np.int64),
                            scenario.cell_size_m, rng)
    enter_cell(1.0, 1.0, scenario.cell_size_m, np.zeros(scenario.grid_shape, dtype=np.int64),
               np.full((1, 2), -1, dtype=np.int64), 0)
    z = np.zeros(3)
    pdoa_predict(np.array([1.0, 2.0, 3.0]), np.array([3.0, 1.0, 2.0]), z, 3, 2,
                 scenario.area.width_m, scenario.area.height_m, 2.0, rng)


async def run_nodes(nodes: list[OnboardNode], until: asyncio.Event | None = None) -> None:
    """Start ``nodes`` and run them until ``until`` is set (forever if None)."""
    for scn in {id(n.scn): n.scn for n in nodes}.values():
        warm_up(scn)
    try:
        for n in nodes:
            await n.start()
    except MfswarmError:
        for n in nodes:
            await n.stop()
        raise
    try:
        await (until.wait() if until is not None else asyncio.Event().wait())
    finally:
        for n in nodes:
            await n.stop()
