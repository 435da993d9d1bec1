"""Lockstep: simulated time advances only when every participant has handled the last step.

The protocol (docs/mavsim.md, "Lockstep", has the message sequence) runs on each vehicle's
autopilot link with one standard message, ``SYSTEM_TIME``:

* **tick** (vehicle -> participant): after physics step k the vehicle sends ``SYSTEM_TIME``
  (``time_unix_usec`` = UTC at boot + t_k, ``time_boot_ms`` = t_k) to each of its participants,
  after the telemetry of step k. "The sender's master clock is now t_k."
* **done** (participant -> vehicle): when the participant has handled everything up to t_k
  (its setpoints for step k are sent), it echoes the two fields back in its own
  ``SYSTEM_TIME``: "my clock has reached t_k". Step k+1 is integrated when every participant
  has answered.
* **ahead**: a done may carry a later time t_j > t_k ("done; nothing to do before t_j"): the
  participant gets no tick, and is not waited for, until the first step at or after t_j; what
  it sends meanwhile is handled at the next step boundary.
* **join**: any component that echoes a tick joins (ask for one with ``MAV_CMD_REQUEST_MESSAGE``
  param1 = 2). **leave**: ``SYSTEM_TIME`` with both fields 0.

A participant that does not answer for ``timeout_s`` wall seconds is dropped with a STATUSTEXT
from its vehicle and a log line; it keeps receiving a tick a second, and answering one brings it
back. Messages from a participant are handled at the step boundary in a fixed order (vehicle,
then join order; each participant's in the order sent), so that replies reach it before the
next tick: with the same seeds and a flight scripted in simulated time, two runs are identical.
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink

from mfbase.mavlink import Encoder

if TYPE_CHECKING:
    from .vehicle import Vehicle
    from .world import World

M = mavlink
Addr = tuple[str, int]
MAX_AHEAD_US = 60_000_000  # an answer may be ahead of the tick by up to 60 simulated s
RESEND_S = 0.25  # wall seconds before a tick is sent again to a participant that has not answered
INVITE_S = 1.0  # wall seconds between the ticks a dropped participant still gets


@dataclass
class Participant:
    """One lockstep participant: a component on a vehicle's autopilot link."""

    vehicle: int  # vehicle index (sysid - 1)
    addr: Addr
    sysid: int
    compid: int
    order: int  # join order, for a fixed processing order
    joined_s: float
    active: bool = True
    done: bool = True  # answered the current tick
    sent_wall: float = 0.0  # when the current tick was last sent to it
    first_wall: float = 0.0  # when the current tick was first sent to it
    queue: list[tuple[Any, bytes]] = field(default_factory=list)  # (msg, frame) of this step
    cut: int = 0  # queue[:cut] was sent before its done of the current step
    wake_us: int = 0  # its next tick comes at the first step at or after this [sim us]
    asleep: bool = False  # not ticked at the current step (it answered with a later time)

    @property
    def name(self) -> str:
        return f"{self.sysid}/{self.compid} at {self.addr[0]}:{self.addr[1]}"


class Lockstep:
    """The simulator's side of the protocol (module docstring). Owned by :class:`World`."""

    def __init__(self, world: World) -> None:
        cfg = world.cfg
        self.w = world
        self.expected = world.n if cfg.lockstep_participants is None \
            else cfg.lockstep_participants
        self.join_timeout = cfg.lockstep_join_timeout_s
        self.timeout = cfg.lockstep_timeout_s
        self.participants: dict[tuple[int, Addr], Participant] = {}
        self.active: list[Participant] = []  # in processing order
        self.started = False
        self.tick_us = 0
        self.pending = 0
        self._fut: asyncio.Future | None = None
        self._order = 0
        self.left: list[dict] = []
        self.joined: list[dict] = []
        self.counters = {"ticks_sent": 0, "resends": 0, "answers": 0, "stale_answers": 0,
                         "ahead_answers": 0, "ignored_system_time": 0, "invitations": 0}
        self.wait_wall_s = 0.0
        self._enc: dict[int, Encoder] = {}  # per vehicle: the ticks' own sequence numbers
        self._due: dict[int, list[Participant]] = {}  # begin_step: the step's ticks, by vehicle
        self._invite: dict[int, list[Participant]] = {}  # and the dropped to invite back
        self.start_wall: float | None = None

    # ------------------------------------------------------------------ receiving
    def participant(self, v: Vehicle, addr: Addr) -> Participant | None:
        """The active participant at ``addr`` on vehicle ``v``, if any."""
        p = self.participants.get((v.idx, addr))
        return p if p is not None and p.active else None

    def on_system_time(self, v: Vehicle, addr: Addr, msg: Any) -> None:
        """A SYSTEM_TIME arrived on vehicle ``v``'s port from ``addr``: done, join or leave."""
        key = (v.idx, addr)
        p = self.participants.get(key)
        if msg.time_unix_usec == 0 and msg.time_boot_ms == 0:
            if p is not None and p.active:
                self._drop(p, "left")
            return
        us = self.w.clock.sim_us(msg.time_unix_usec)
        if not (0 <= us <= self.tick_us + MAX_AHEAD_US
                and msg.time_boot_ms == (us // 1000) & 0xFFFFFFFF):
            # not an echo of this vehicle's clock (e.g. a companion's own UTC time)
            self.counters["ignored_system_time"] += 1
            return
        self.counters["answers"] += 1
        if p is None or not p.active:
            p = self._join(v, addr, msg, p)
            if us < self.tick_us:
                self._send_tick(p, time.monotonic())
                return
        if us < self.tick_us:
            self.counters["stale_answers"] += 1
            return
        if us > self.tick_us:  # done, and nothing to do before us: no tick until then
            self.counters["ahead_answers"] += 1
            p.wake_us = us
        if not p.done:
            p.done = True
            p.cut = len(p.queue)
            self.pending -= 1
            if self.pending == 0:
                self._wake()

    def _join(self, v: Vehicle, addr: Addr, msg: Any, old: Participant | None) -> Participant:
        w = self.w
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if old is None:
            self._order += 1
            p = Participant(v.idx, addr, sysid, compid, self._order, w.sim_t)
            self.participants[(v.idx, addr)] = p
            what = "joined"
        else:
            p = old
            p.active = True
            what = "re-joined"
        p.done = True
        p.queue.clear()
        p.cut = 0
        p.wake_us = 0
        p.asleep = False
        self.active.append(p)
        self.active.sort(key=lambda q: (q.vehicle, q.order))
        self.joined.append({"vehicle": v.sysid, "participant": f"{sysid}/{compid}",
                            "addr": f"{addr[0]}:{addr[1]}", "at_s": round(w.sim_t, 3),
                            "event": what})
        w.log(f"lockstep: {p.name} {what} on vehicle {v.sysid} "
              f"({len(self.active)} participant{'s' * (len(self.active) != 1)})")
        if self.started:
            p.done = False
            self.pending += 1
        return p

    def _drop(self, p: Participant, why: str) -> None:
        """Stop waiting for ``p`` (``why``: "left" or the timeout); say so."""
        w = self.w
        if not p.active:
            return
        p.active = False
        self.active.remove(p)
        if not p.done:
            p.done = True
            self.pending -= 1
        p.cut = len(p.queue)  # its queued messages are still handled at the boundary
        v = w.vehicles[p.vehicle]
        self.left.append({"vehicle": v.sysid, "participant": f"{p.sysid}/{p.compid}",
                          "addr": f"{p.addr[0]}:{p.addr[1]}", "at_s": round(w.sim_t, 3),
                          "reason": why})
        text = "left" if why == "left" else f"dropped: {why}"
        w.log(f"lockstep: {p.name} {text} at t={w.sim_t:.2f} s")
        v.statustext(M.MAV_SEVERITY_WARNING if why == "left" else M.MAV_SEVERITY_CRITICAL,
                     f"Lockstep: {p.sysid}/{p.compid} {'left' if why == 'left' else 'dropped'}")
        if self.pending == 0:
            self._wake()

    def _wake(self) -> None:
        fut = self._fut
        if fut is not None and not fut.done():
            fut.set_result(None)

    # ------------------------------------------------------------------ stepping
    def _send_tick(self, p: Participant, now: float) -> None:
        v = self.w.vehicles[p.vehicle]
        enc = self._enc.get(v.idx)
        if enc is None:
            # the clock has its own sequence numbers: ticks go to the participants only, and
            # on the telemetry's sequence they would look like lost packets to a ground station
            enc = self._enc[v.idx] = Encoder(v.sysid, mavlink.MAV_COMP_ID_AUTOPILOT1,
                                             self.w.cfg.signing_key)
        v.send_raw(enc.pack(v.msg_system_time_us(self.tick_us)), p.addr)
        p.sent_wall = now
        self.counters["ticks_sent"] += 1

    def send_ticks(self, t_us: int) -> None:
        """Physics reached ``t_us`` [simulated us]: tick every participant that is due (after
        telemetry); one that answered with a later time sleeps until then."""
        self.begin_step(t_us)
        now = time.monotonic()
        for i in range(len(self.w.vehicles)):
            self.tick_vehicle(i, now)

    def begin_step(self, t_us: int) -> None:
        """The first half of :meth:`send_ticks`: the step's state (who is due, who sleeps, how
        many answers to wait for), no tick sent yet; :meth:`tick_vehicle` sends them."""
        self.tick_us = t_us
        now = time.monotonic()
        pending = 0
        due: dict[int, list[Participant]] = {}
        for p in self.active:
            if p.wake_us > t_us:
                p.asleep = True
                continue
            p.asleep = False
            p.done = False
            p.first_wall = now
            due.setdefault(p.vehicle, []).append(p)
            pending += 1
        self.pending = pending
        self._due = due
        # the dropped: a tick a second, to come back
        invite: dict[int, list[Participant]] = {}
        for p in self.participants.values():
            if not p.active and p.sent_wall + INVITE_S <= now:
                invite.setdefault(p.vehicle, []).append(p)
        self._invite = invite

    def tick_vehicle(self, i: int, now: float) -> None:
        """Send vehicle ``i``'s ticks of the step :meth:`begin_step` set up: to its due
        participants (join order), then its invitations."""
        for p in self._due.pop(i, ()):
            self._send_tick(p, now)
        for p in self._invite.pop(i, ()):
            self._send_tick(p, now)
            self.counters["invitations"] += 1

    async def wait(self, stop: asyncio.Event) -> bool:
        """Until every active participant has answered the current tick (dropping those silent
        for ``timeout_s``); False if ``stop`` was set meanwhile."""
        if self.pending == 0:
            return not stop.is_set()
        loop = asyncio.get_running_loop()
        t0 = time.monotonic()
        while self.pending > 0 and not stop.is_set():
            fut = self._fut = loop.create_future()
            h = loop.call_later(RESEND_S, fut.cancel)
            try:
                await fut
            except asyncio.CancelledError:
                if not fut.cancelled():
                    raise
            h.cancel()
            if self.pending > 0:
                now = time.monotonic()
                for p in list(self.active):
                    if p.done:
                        continue
                    if now - p.first_wall >= self.timeout:
                        self._drop(p, f"no answer for {self.timeout:g} s")
                    elif now - p.sent_wall >= RESEND_S:
                        self._send_tick(p, now)
                        self.counters["resends"] += 1
        self._fut = None
        self.wait_wall_s += time.monotonic() - t0
        return not stop.is_set()

    def process_queues(self, t: float) -> None:
        """Handle what each participant sent before its done, in the fixed order."""
        w = self.w
        for p in self.active:
            if p.asleep:  # promised nothing for this step: whatever it sent is before it
                p.cut = len(p.queue)
        for p in sorted((q for q in self.participants.values() if q.cut),
                        key=lambda q: (q.vehicle, q.order)):
            batch, p.queue, p.cut = p.queue[:p.cut], p.queue[p.cut:], 0
            if not p.active:  # dropped: nothing it sends is held back any more
                batch += p.queue
                p.queue = []
            v = w.vehicles[p.vehicle]
            for msg, frame in batch:
                w.handle(v, msg, frame, p.addr, t)

    async def join_phase(self, stop: asyncio.Event) -> None:
        """Hold simulated time at 0 until ``expected`` participants joined or ``join_timeout``
        wall seconds passed; the radio delivers meanwhile (without impairments)."""
        w = self.w
        t0 = time.monotonic()
        if self.expected > 0:
            w.log(f"lockstep: waiting for {self.expected} participant"
                  f"{'s' * (self.expected != 1)} (join timeout {self.join_timeout:g} s)")
        next_note = t0 + 10.0
        next_shown = t0
        while len(self.active) < self.expected and not stop.is_set():
            now = time.monotonic()
            if now >= next_shown:
                next_shown = now + 1.0
                self._show_waiting()
            if now - t0 >= self.join_timeout:
                missing = sorted({v.sysid for v in w.vehicles}
                                 - {w.vehicles[p.vehicle].sysid for p in self.active})
                w.log(f"lockstep: join timeout: starting with {len(self.active)} of "
                      f"{self.expected} participants (vehicles without one: "
                      f"{','.join(map(str, missing)) or '-'})")
                for s in missing[:20]:
                    w.vehicles[s - 1].statustext(M.MAV_SEVERITY_WARNING,
                                                 "Lockstep: started without a participant")
                break
            if now >= next_note:
                next_note += 10.0
                w.log(f"lockstep: {len(self.active)} of {self.expected} participants joined")
            w.radio.flush_inbox(0.0, ideal=True)
            try:
                await asyncio.wait_for(stop.wait(), 0.02)
            except TimeoutError:
                pass
        for p in self.active:
            p.queue.clear()
            p.cut = 0
        self.started = True
        self.start_wall = time.monotonic()
        if self.expected > 0:
            w.log(f"lockstep: started with {len(self.active)} participant"
                  f"{'s' * (len(self.active) != 1)} after {time.monotonic() - t0:.1f} s")

    def _show_waiting(self) -> None:
        """While time is held at 0: each vehicle's telemetry of t = 0 (every stream that is on)
        to the ground stations (the --gcs endpoints), once a wall second, so that they see the
        vehicles at once rather than after the last participant joins; not to the
        participants, whose inputs must not depend on how long the wait was."""
        from .vehicle import STREAMS

        w = self.w
        if not w.gcs:
            return
        for v in w.vehicles:
            if v.transport is None:
                continue
            for msgid, build in STREAMS.items():
                if v.intervals.get(msgid, w.default_interval(msgid)) <= 0:
                    continue
                msg = build(v, 0.0)
                if msg is None:
                    continue
                buf = v.enc.pack(msg)
                for addr in w.gcs:
                    v.send_raw(buf, addr)

    def stats(self) -> dict:
        run = time.monotonic() - self.start_wall if self.start_wall is not None else 0.0
        return {"participants": len(self.active), "expected": self.expected,
                "joined": self.joined, "left": self.left,
                "running_wall_s": round(run, 3), "waiting_wall_s": round(self.wait_wall_s, 3),
                "sim_s_per_wall_s": round(self.w.sim_t / run, 2) if run > 0 else 0.0,
                **self.counters}
