"""The swarm radio: one UDP port that stands in for the swarm's shared radio network.

A member joins by sending any valid MAVLink packet to the radio port; the radio remembers its
address and associates it with the packet's source sysid (an onboard node uses its vehicle's sysid;
a GCS uses 255). Every valid packet a member sends is delivered to every other member, and the
simulator puts each live vehicle's HEARTBEAT and GLOBAL_POSITION_INT on the radio as well.

Impairments (all draws from the radio's own seeded generator):

* range (``range_m`` > 0): a packet from sysid s reaches a member associated with vehicle r only if
  the horizontal distance between vehicles s and r is <= ``range_m``. Members that are not vehicles
  (e.g. a GCS, sysid 255) are infrastructure: always in range.
* ``loss``: each (packet, receiver) pair is dropped with this probability.
* ``latency_s`` + U(0, ``jitter_s``): delay of each delivery, in simulated seconds.
* per-vehicle link failure: nothing from or to members associated with a failed or dead vehicle.

In lockstep the radio is part of the step: what members send while the participants handle step
k is held and put on the air at the step boundary, sorted by source sysid (each source's packets
in the order sent), to the members in sysid order, so that every draw comes in the same order in
every run; latency and jitter are then in simulated time. Before simulated time starts (while
the simulator waits for its participants) packets go out at once and without impairments.
"""

from __future__ import annotations

import asyncio
import heapq
import math
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from mfbase.mavlink import FrameDecoder, LinkStats

if TYPE_CHECKING:
    from .world import World

Addr = tuple[str, int]
MAX_MEMBERS = 1024
MEMBER_TIMEOUT_S = 30.0  # wall seconds of silence after which a member is forgotten


class SwarmRadio:
    """The radio medium, served on the swarm port's socket (``transport``, set by the world)."""

    def __init__(self, world: World, rng: np.random.Generator) -> None:
        cfg = world.cfg
        self.w = world
        self.rng = rng
        self.range_m = cfg.radio_range_m
        self.loss = cfg.radio_loss
        self.latency = cfg.radio_latency_s
        self.jitter = cfg.radio_jitter_s
        self.members: dict[Addr, list] = {}  # addr -> [sysid, last_seen_wall]
        self.rx = LinkStats()
        self.decoder = FrameDecoder(None, self.rx)
        self.transport: Any = None
        self.counters = {"delivered": 0, "dropped_loss": 0, "dropped_range": 0,
                         "dropped_link": 0, "members_joined": 0}
        self.lockstep = cfg.lockstep
        self._inbox: list[tuple[int, int, bytes, Addr]] = []  # (sysid, n, frame, from)
        self._queue: list[tuple[float, int, bytes, Addr]] = []  # (due sim s, n, frame, to)
        self._n = 0
        self._order: list[tuple[Addr, list]] | None = None  # members in sysid order

    def datagram_received(self, data: bytes, addr: Addr) -> None:
        now = time.monotonic()
        for msg, frame in self.decoder.decode(data):
            sysid = msg.get_srcSystem()
            m = self.members.get(addr)
            if m is None:
                if len(self.members) >= MAX_MEMBERS:
                    self._expire(now, force=True)
                m = [sysid, now, len(self.members)]
                self.members[addr] = m
                self.counters["members_joined"] += 1
                self._order = None
            if m[0] != sysid:
                m[0] = sysid
                self._order = None
            m[1] = now
            if self.lockstep:
                self._n += 1
                self._inbox.append((sysid, self._n, frame, addr))
            else:
                self.deliver(frame, sysid, addr)

    def flush_inbox(self, t: float, ideal: bool = False) -> None:
        """Lockstep: put what members sent during the last step on the air at ``t`` [sim s],
        in a fixed order (module docstring); ``ideal``: without impairments."""
        if not self._inbox:
            return
        inbox = sorted(self._inbox, key=lambda e: (e[0], e[1]))
        self._inbox = []
        if self.range_m > 0 or not (ideal or (self.loss == 0 and self.latency == 0
                                              and self.jitter == 0)):
            for sysid, _n, frame, addr in inbox:
                self.deliver(frame, sysid, addr, t, ideal)
            return
        # an ideal radio (no range, loss or delay): every member gets every frame but its own,
        # member by member (the same datagrams as deliver() frame by frame, at a fraction of
        # the Python work: with N nodes this is N x N frames a step)
        if not self.members or self.transport is None:
            return
        c = self.counters
        members = self._members()
        good = [addr for addr, (sysid, *_r) in members if self._vehicle_ok(sysid)]
        bad = {addr for addr, _m in members} - set(good)
        frames = []
        for sysid, _n, frame, addr in inbox:
            if not self._vehicle_ok(sysid):
                c["dropped_link"] += len(self.members) - (addr in self.members)
                continue
            frames.append((frame, addr))
            c["dropped_link"] += len(bad) - (addr in bad)
        send = self.transport.sendto
        for to in good:
            parts = [f for f, a in frames if a != to]
            c["delivered"] += len(parts)
            for f in parts:
                send(f, to)

    def send_due(self, t: float) -> None:
        """Lockstep: send the delayed deliveries due at ``t`` [sim s]."""
        q = self._queue
        while q and q[0][0] <= t:
            _due, _n, frame, addr = heapq.heappop(q)
            self._send(frame, addr)

    def _expire(self, now: float, force: bool = False) -> None:
        old = [a for a, m in self.members.items() if now - m[1] > MEMBER_TIMEOUT_S]
        if force and not old and self.members:
            old = [min(self.members, key=lambda a: self.members[a][1])]
        for a in old:
            del self.members[a]
        if old:
            self._order = None

    def _members(self) -> list[tuple[Addr, list]]:
        """Members in (sysid, join order), so that draws come in a fixed order."""
        if self._order is None:
            self._order = sorted(self.members.items(), key=lambda e: (e[1][0], e[1][2:3]))
        return self._order

    def expire(self) -> None:
        """Forget members silent for more than MEMBER_TIMEOUT_S (called about once a second)."""
        self._expire(time.monotonic())

    def _vehicle_ok(self, sysid: int) -> bool:
        n = self.w.n
        if not 1 <= sysid <= n:
            return True
        v = self.w.vehicles[sysid - 1]
        return not v.dead and self.w.sim_t >= v.radio_down_until

    def deliver(self, frame: bytes, src_sysid: int, exclude: Addr | None,
                t: float | None = None, ideal: bool = False) -> None:
        """Put ``frame`` (sent by ``src_sysid``) on the air for every other member."""
        if not self.members or self.transport is None:
            return
        c = self.counters
        if not self._vehicle_ok(src_sysid):
            c["dropped_link"] += len(self.members) - (exclude in self.members)
            return
        n = self.w.n
        pos = self.w.pos
        src_vehicle = 1 <= src_sysid <= n
        members = self._members() if self.lockstep else self.members.items()
        for addr, (sysid, *_rest) in members:
            if addr == exclude:
                continue
            if not self._vehicle_ok(sysid):
                c["dropped_link"] += 1
                continue
            if self.range_m > 0 and src_vehicle and 1 <= sysid <= n and sysid != src_sysid:
                d = math.hypot(pos[src_sysid - 1, 0] - pos[sysid - 1, 0],
                               pos[src_sysid - 1, 1] - pos[sysid - 1, 1])
                if d > self.range_m:
                    c["dropped_range"] += 1
                    continue
            delay = 0.0
            if not ideal:
                if self.loss > 0 and self.rng.random() < self.loss:
                    c["dropped_loss"] += 1
                    continue
                delay = self.latency
                if self.jitter > 0:
                    delay += self.rng.uniform(0.0, self.jitter)
            c["delivered"] += 1
            if delay <= 0:
                self.transport.sendto(frame, addr)
            elif self.lockstep:
                self._n += 1
                heapq.heappush(self._queue, ((t or self.w.sim_t) + delay, self._n, frame, addr))
            else:
                asyncio.get_running_loop().call_later(self.w.clock.wall_delay(delay),
                                                      self._send, frame, addr)

    def _send(self, frame: bytes, addr: Addr) -> None:
        if self.transport is not None and not self.transport.is_closing():
            self.transport.sendto(frame, addr)

    def stats(self) -> dict:
        return {"members": len(self.members), **self.counters, "rx": self.rx.as_dict()}
