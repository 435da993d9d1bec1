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
the number of other vehicles the node hears as NAMED_VALUE_INT ``NBRS`` (1 Hz).
"""

from __future__ import annotations

import asyncio
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from mfbase.autopilots import Autopilot, of_heartbeat
from mfbase.errors import MfswarmError
from mfbase.geo import latlon_to_area
from mfbase.mavlink import Encoder, Link, make_link
from mfbase.scenario import Scenario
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
from onboard.safety import safe_velocity

M = mavlink
ONBOARD_COMPID = M.MAV_COMP_ID_ONBOARD_COMPUTER
GCS_SYSID = 255
CMD_SELECT = M.MAV_CMD_USER_1
CMD_ENGAGE = M.MAV_CMD_USER_2
#: ignore position, acceleration, yaw, yaw rate (3527): a velocity setpoint
TYPE_MASK_VELOCITY = (
    M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Z_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


#: Autopilot messages forwarded to the swarm, with their rate caps [Hz of simulated time]
#: (inf: every one). Messages not listed are not forwarded.
FORWARD_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0, "GLOBAL_POSITION_INT": 2.0, "SYS_STATUS": 0.5, "BATTERY_STATUS": 0.2,
    "GPS_RAW_INT": 0.5, "EXTENDED_SYS_STATE": 1.0, "HOME_POSITION": 0.2, "DEBUG_VECT": math.inf,
    "COMMAND_ACK": math.inf, "STATUSTEXT": math.inf, "PARAM_VALUE": math.inf,
    "AUTOPILOT_VERSION": math.inf, "MISSION_COUNT": math.inf, "MISSION_ITEM_INT": math.inf,
    "MISSION_REQUEST_INT": math.inf, "MISSION_ACK": math.inf, "MISSION_CURRENT": 0.2,
    "MESSAGE_INTERVAL": math.inf, "PROTOCOL_VERSION": math.inf,
}


#: Autopilot-link messages the node acts on (besides those it forwards): its own state, the
#: lockstep ticks, and commands a ground station sends through the autopilot's forwarding.
AUTOPILOT_READS = ("HEARTBEAT", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "EXTENDED_SYS_STATE",
                   "DEBUG_VECT", "SYSTEM_TIME", "COMMAND_LONG", "COMMAND_INT")
#: Swarm messages without a target that the node does not read: the other vehicles'
#: routed telemetry and the other nodes' reports (the node reads GLOBAL_POSITION_INT,
#: DEBUG_VECT, a ground station's HEARTBEAT and commands, and relays what targets its vehicle).
SWARM_IGNORED = ("SYS_STATUS", "BATTERY_STATUS", "GPS_RAW_INT", "EXTENDED_SYS_STATE",
                 "HOME_POSITION", "MISSION_CURRENT", "NAMED_VALUE_INT", "STATUSTEXT",
                 "ATTITUDE", "ALTITUDE", "LOCAL_POSITION_NED", "VFR_HUD", "PARAM_VALUE",
                 "AUTOPILOT_VERSION", "SYSTEM_TIME")


@dataclass
class NodeConfig:
    """Tunables of a node (units in the names; times are simulated seconds)."""

    sysid: int | None = None  # None: adopt the autopilot's
    altitude_m: float = 20.0
    altitude_gain: float = 0.8  # vz = gain * altitude error, clipped to max_climb_mps
    max_climb_mps: float = 2.0
    setpoint_hz: float = 10.0
    heartbeat_hz: float = 1.0
    neighbour_timeout_s: float = 3.0
    autopilot_timeout_s: float = 2.0
    position_timeout_s: float = 2.0
    gcs_timeout_s: float = 5.0
    hold_on_gcs_loss: bool = False
    fence_margin_m: float = 20.0
    fence_lookahead_s: float = 3.0
    rss_max_age_s: float = 3.0
    speed: float = 1.0
    seed: int = 0
    forward_hz: dict[str, float] = field(default_factory=lambda: dict(FORWARD_HZ))
    lockstep: bool = False  # the clock is the autopilot's SYSTEM_TIME ticks (module docstring)
    auto_engage: bool = False  # engage once, as soon as armed, airborne, with a position


@dataclass
class Track:
    """A vehicle as this node knows it: area position [m], altitude [m], when heard [s]."""

    x: float
    y: float
    alt: float
    heard: float
    #: (1, 2) int64 its current coverage cell, (-1, -1) before it is heard
    cell: np.ndarray = field(default_factory=lambda: np.full((1, 2), -1, dtype=np.int64))


@dataclass
class NodeStatus:
    """Health flags and counters, for the heartbeat, STATUSTEXT and tests."""

    autopilot_ok: bool = False
    position_ok: bool = False
    gcs_ok: bool = False
    armed: bool = False
    airborne: bool = False
    offboard: bool = False  # in the autopilot's companion mode (PX4 OFFBOARD, ArduPilot GUIDED)
    autopilot: str = ""  # the autopilot's label once heard (PX4, ArduPilot)
    setpoints_sent: int = 0
    predictions: int = 0
    acks: dict[str, int] = field(default_factory=dict)
    messages: list[str] = field(default_factory=list)


class OnboardNode:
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
        self._send(self.swarm, M.MAVLink_named_value_int_message(
            int(self.now() * 1000) & 0xFFFFFFFF, b"NBRS", nbrs))

    # ----------------------------------------------------------------------------- receiving
    def _adopt_sysid(self, sysid: int) -> None:
        if self.sysid is None and 1 <= sysid <= 250:
            self.sysid = sysid
            self.enc = Encoder(sysid, ONBOARD_COMPID)
            self.rng = rng_from_seed(self.cfg.seed, sysid, ONBOARD_COMPID)

    def _position(self, msg) -> tuple[float, float, float]:  # noqa: ANN001
        """Area-frame (x, y, altitude) [m] of a GLOBAL_POSITION_INT. The result is cached on the
        message: nodes of one process share decoded swarm messages (see mfbase.mavlink)."""
        a = self.scn.area
        key = (a.origin_lat_deg, a.origin_lon_deg)
        cached = getattr(msg, "_mf_area", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        x, y = latlon_to_area(msg.lat * 1e-7, msg.lon * 1e-7, a.origin_lat_deg, a.origin_lon_deg)
        out = (x, y, msg.relative_alt * 1e-3)
        msg._mf_area = (key, out)
        return out

    def _update_track(self, sysid: int, x: float, y: float, alt: float, t: float) -> Track:
        tr = self.tracks.get(sysid)
        if tr is None:
            tr = self.tracks[sysid] = Track(x, y, alt, t)
        tr.x, tr.y, tr.alt, tr.heard = x, y, alt, t
        # an entry into a cell (MODEL 4.1), for every vehicle seen
        if enter_cell(x, y, self.scn.cell_size_m, self.counts, tr.cell, 0) and \
                sysid == self.sysid:
            self.new_cell = True
        return tr

    def _on_autopilot(self, msg, raw: bytes) -> None:  # noqa: ANN001
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if comp == 1 and self.sysid is None and msg.get_type() in ("HEARTBEAT", "SYSTEM_TIME"):
            self._adopt_sysid(src)
        if self.cfg.lockstep and comp == 1 and src == self.sysid and msg.get_type() == \
                "SYSTEM_TIME":
            self._on_tick(msg)
            return
        if comp != 1 or src != self.sysid:
            # forwarded by the autopilot (PX4's MAVLink forwarding): a ground station on the
            # vehicle's own telemetry radio reaches the node this way
            if src == self.sysid and comp == ONBOARD_COMPID:
                return
            kind = msg.get_type()
            if src == GCS_SYSID and kind == "HEARTBEAT":
                self._heard_gcs = self.now()
                self._heard_gcs_wall = time.monotonic()
            elif kind in ("COMMAND_LONG", "COMMAND_INT"):
                self._on_command(msg, self.autopilot)
            return
        t = self.now()
        self._heard_autopilot = t
        kind = msg.get_type()
        cap = self.cfg.forward_hz.get(kind, 0.0)
        if kind == "COMMAND_ACK" and msg.target_system == self.sysid and \
                msg.target_component == ONBOARD_COMPID:
            cap = 0.0  # the answer to this node's own command: nothing for the swarm
        if cap > 0 and t - self._forwarded.get(kind, -1e9) >= 1.0 / cap - 1e-9:
            self._forwarded[kind] = t
            if self.cfg.lockstep:  # on the next tick: the radio then has it before that step
                self._forward_held.append(raw)
            else:
                self.swarm.send(raw)  # router: the autopilot's traffic goes to the swarm
        if kind == "HEARTBEAT":
            self.status.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            ap = of_heartbeat(msg)
            if ap is not None and ap is not self.ap:
                self.ap = ap
                self.status.autopilot = ap.label
                self._say(f"autopilot: {ap.label}, flies {ap.companion_mode}")
            self.status.offboard = ap is not None and ap.is_mode(msg.custom_mode,
                                                                  ap.companion_mode)
        elif kind == "GLOBAL_POSITION_INT":
            x, y, alt = self._position(msg)
            self.own = self._update_track(src, x, y, alt, t)
            self._heard_position = t
        elif kind == "GPS_RAW_INT":
            self._gps_fix = msg.fix_type
        elif kind == "EXTENDED_SYS_STATE":
            self.status.airborne = msg.landed_state == M.MAV_LANDED_STATE_IN_AIR
        elif kind == "DEBUG_VECT" and _name(msg) == "RSS":
            self.samples[src] = (msg.y, msg.x, msg.z, t)  # x = north, y = east

    def _on_swarm(self, msg, raw: bytes) -> None:  # noqa: ANN001
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if src == self.sysid and comp in (1, ONBOARD_COMPID):
            return  # our own traffic coming back
        t = self.now()
        kind = msg.get_type()
        if src == GCS_SYSID and kind == "HEARTBEAT":
            self._heard_gcs = t
            self._heard_gcs_wall = time.monotonic()
        if comp == 1 and 1 <= src <= 250:
            if kind == "GLOBAL_POSITION_INT":
                x, y, alt = self._position(msg)
                self._update_track(src, x, y, alt, t)
            elif kind == "DEBUG_VECT" and _name(msg) == "RSS":
                self.samples[src] = (msg.y, msg.x, msg.z, t)
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if self._on_command(msg, self.swarm):
                return
        target = getattr(msg, "target_system", None)
        if target is not None and target in (0, self.sysid):
            tcomp = getattr(msg, "target_component", 0)
            if tcomp in (0, 1):
                self.autopilot.send(raw)  # relay what is addressed to our vehicle (or all)

    # ----------------------------------------------------------------------------- commands
    def _on_command(self, msg, link: Link) -> bool:  # noqa: ANN001
        """Handle a command addressed to this node; True if it was ours."""
        if msg.command not in (CMD_SELECT, CMD_ENGAGE):
            return False
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (
                0, ONBOARD_COMPID):
            return False
        if self.sysid is None:
            return True  # cannot answer before knowing who we are
        if msg.command == CMD_SELECT:
            result = self._select(int(round(msg.param1)), int(round(msg.param2)))
        else:
            result = self._engage(msg.param1 >= 0.5)
        ack = M.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(),
                                            msg.get_srcComponent())
        self._send(link, ack)
        key = f"{msg.command}:{result}"
        self.status.acks[key] = self.status.acks.get(key, 0) + 1
        return True

    def _select(self, flat: int, rep_id: int | None) -> int:
        if self.rep is None:
            self._say("select refused: no repertoire loaded", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED
        if rep_id is not None and rep_id != self.rep.repertoire_id:
            self._say(f"select refused: repertoire {rep_id:#08x} is not ours "
                      f"({self.rep.repertoire_id:#08x})", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED
        genome = self.rep.genome_of(flat)
        if genome is None:
            self._say(f"select refused: cell {flat} is empty", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED
        # Seamless: only the parameters change; emitter history, coverage, least-visited state
        # and the setpoint stream carry on.
        self.params = decode_genome(np.ascontiguousarray(genome, dtype=np.float64))
        self.active = flat
        self._say(f"primitive {flat} active")
        return M.MAV_RESULT_ACCEPTED

    def _engage(self, on: bool) -> int:
        st = self.status
        if not on:
            was = self.engaged
            self.engaged = False
            self.vsp = (0.0, 0.0)
            if was or st.offboard:
                self._set_hold()
            self._say("disengaged: holding")
            return M.MAV_RESULT_ACCEPTED
        reason = None
        if self.params is None:
            reason = "no primitive selected"
        elif not st.autopilot_ok:
            reason = "no autopilot link"
        elif not st.position_ok:
            reason = "no position"
        elif not st.armed:
            reason = "not armed"
        elif not st.airborne:
            reason = "not airborne"
        if reason:
            self._say(f"engage refused: {reason}", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED
        self.engaged = True
        self._controller_tick()
        # the stream job asks for the companion mode once setpoints flow (PX4 refuses OFFBOARD
        # before; ArduPilot ignores setpoints outside GUIDED, so they take effect then)
        self._mode_request_at = -1e9
        self._mode_requests = 0
        self._engaged_setpoints = 0
        self._offboard_seen = st.offboard
        self._say("engaged")
        return M.MAV_RESULT_ACCEPTED

    def _set_mode(self, name: str) -> None:
        """Ask the autopilot for mode ``name`` (MAV_CMD_DO_SET_MODE in its personality's form)."""
        if self.sysid is None or self.ap is None:
            return
        cmd = M.MAVLink_command_long_message(self.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0,
                                             *self.ap.set_mode_params(name), 0, 0, 0, 0)
        self._send(self.autopilot, cmd)

    def _set_hold(self) -> None:
        if self.ap is not None:
            self._set_mode(self.ap.hold_mode)

    # ----------------------------------------------------------------------------- jobs
    def _timeout(self, sim_s: float) -> float:
        """A link timeout in simulated seconds, never shorter than 1 wall second: under time
        acceleration a busy host's scheduling jitter is magnified ``speed`` times. In lockstep
        the autopilot's messages come on the same clock as the ticks: no wall-clock floor."""
        if self.cfg.lockstep:
            return sim_s
        return max(sim_s, 1.0 * self.cfg.speed)

    def _health(self) -> None:
        t = self.now()
        st = self.status
        ap = t - self._heard_autopilot < self._timeout(self.cfg.autopilot_timeout_s)
        pos = (ap and t - self._heard_position < self._timeout(self.cfg.position_timeout_s)
               and self._gps_fix >= 3)
        gcs = t - self._heard_gcs < self._timeout(self.cfg.gcs_timeout_s)
        if self.cfg.lockstep:  # a ground station lives in wall time: silent on both clocks
            gcs = gcs or time.monotonic() - self._heard_gcs_wall < self.cfg.gcs_timeout_s
        if ap != st.autopilot_ok:
            self._say("autopilot link " + ("up" if ap else "LOST: not commanding"),
                      M.MAV_SEVERITY_INFO if ap else M.MAV_SEVERITY_CRITICAL)
        if pos != st.position_ok:
            self._say("own position " + ("ok" if pos else "LOST: not commanding"),
                      M.MAV_SEVERITY_INFO if pos else M.MAV_SEVERITY_CRITICAL)
        if gcs != st.gcs_ok and st.gcs_ok:
            if self.cfg.hold_on_gcs_loss and self.engaged:
                self._say("ground station lost: holding", M.MAV_SEVERITY_WARNING)
                self._engage(False)
            elif self.engaged:
                self._say("ground station lost: flying on", M.MAV_SEVERITY_WARNING)
        st.autopilot_ok, st.position_ok, st.gcs_ok = ap, pos, gcs
        for sysid in [s for s, tr in self.tracks.items() if t - tr.heard > self.cfg.
                      neighbour_timeout_s and s != self.sysid]:
            del self.tracks[sysid]  # dropped from the neighbour inputs (coverage stays)
        for sysid in [s for s, smp in self.samples.items() if t - smp[3] > self.cfg.rss_max_age_s]:
            del self.samples[sysid]
        if (self.cfg.auto_engage and not self._auto_engaged and not self.engaged
                and self.params is not None and st.armed and st.airborne and st.position_ok):
            self._auto_engaged = True
            self._engage(True)

    def _predict(self) -> None:
        loc = self.scn.localization
        if len(self.samples) < loc.samples_per_prediction:
            return
        smp = np.array(list(self.samples.values()))
        a = self.scn.area
        px, py = pdoa_predict(np.ascontiguousarray(smp[:, 0]), np.ascontiguousarray(smp[:, 1]),
                              np.ascontiguousarray(smp[:, 2]), loc.samples_per_prediction,
                              loc.candidates, a.width_m, a.height_m,
                              self.scn.rf.path_loss_exponent, self.rng)
        self.prediction = (px, py)
        self.status.predictions += 1
        self._send(self.swarm, M.MAVLink_debug_vect_message(
            b"EMIT", int(self.now() * 1e6), py, px, 0.0))

    def _controller_tick(self) -> None:
        if self.prediction is not None:  # the unbounded mean of own predictions (MODEL 5.2)
            self.emit_sum += self.prediction
            self.emit_n += 1
        own = self.own
        if own is None or self.params is None or self.sysid is None:
            return
        if self.new_cell:
            ux, uy, ok = least_visited_direction(own.x, own.y, self.counts,
                                                 self.scn.cell_size_m, self.rng)
            self.lv[:] = (ux, uy)
            self.lv_ok = ok
            self.new_cell = False
        others = [(tr.x, tr.y) for s, tr in self.tracks.items() if s != self.sysid]
        pos = np.array([(own.x, own.y), *others], dtype=np.float64).reshape(-1, 2)
        em = self.emit_sum / max(self.emit_n, 1)
        v = velocity_setpoint(pos, 0, self.lv, self.lv_ok, em, self.emit_n > 0, self.params,
                              self.mask, self.ctrl)
        a = self.scn.area
        self.vsp = safe_velocity(own.x, own.y, float(v[0]), float(v[1]), width=a.width_m,
                                 height=a.height_m, margin=self.cfg.fence_margin_m,
                                 lookahead_s=self.cfg.fence_lookahead_s,
                                 max_speed=self.scn.vehicle.max_speed_mps)

    def _stream(self) -> None:
        st = self.status
        if not self.engaged or not (st.autopilot_ok and st.position_ok) or self.own is None:
            return  # the autopilot stops by itself (COM_OF_LOSS_T, GUID_TIMEOUT)
        vx, vy = self.vsp
        err = self.own.alt - self.cfg.altitude_m
        vz = max(-self.cfg.max_climb_mps, min(self.cfg.max_climb_mps,
                                              self.cfg.altitude_gain * err))  # NED: + is down
        if not all(map(math.isfinite, (vx, vy, vz))):
            vx = vy = vz = 0.0
        msg = M.MAVLink_set_position_target_local_ned_message(
            int(self.now() * 1000) & 0xFFFFFFFF, self.sysid, 1, M.MAV_FRAME_LOCAL_NED,
            TYPE_MASK_VELOCITY, 0.0, 0.0, 0.0, vy, vx, vz, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._send(self.autopilot, msg)
        st.setpoints_sent += 1
        self._engaged_setpoints += 1
        t = self.now()
        if st.offboard:
            self._offboard_seen = True
        elif self.ap is None:
            return  # no HEARTBEAT yet: which mode to ask for is not known
        elif self._offboard_seen:
            # the vehicle left its companion mode after we had it: the pilot or a failsafe
            # took over
            self._say(f"vehicle left {self.ap.companion_mode}: disengaged",
                      M.MAV_SEVERITY_WARNING)
            self.engaged = False
        elif self._engaged_setpoints > 2 and t - self._mode_request_at > 1.0:
            if self._mode_requests >= 5:
                self._say(f"autopilot refuses {self.ap.companion_mode}: disengaged",
                          M.MAV_SEVERITY_ERROR)
                self.engaged = False
                return
            self._mode_request_at = t
            self._mode_requests += 1
            self._set_mode(self.ap.companion_mode)


def _name(msg) -> str:  # noqa: ANN001
    n = msg.name
    return (n.decode(errors="replace") if isinstance(n, bytes) else str(n)).rstrip("\x00")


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
