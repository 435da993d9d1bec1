"""How a :class:`sim.mavsim.world.World` paces its physics steps: free-running on the wall
clock x ``speed`` (catching up with back-to-back steps, or one long step beyond
:data:`CATCHUP_TICKS` behind), or in lockstep with its participants (:mod:`sim.mavsim.lockstep`).

A mixin of :class:`~sim.mavsim.world.World`, split from it (issue 14: files stay near 500 lines);
each loop calls the world's ``step``, ``send_due``, ``autostart`` and ``write_stats``. Times are
simulated seconds unless named wall.
"""

from __future__ import annotations

import asyncio
import time

CATCHUP_TICKS = 20
MAX_STEP_S = 1.0


class RunLoopsMixin:
    """``run`` and its two loops (module docstring)."""

    async def run(self, stop: asyncio.Event | None = None) -> None:
        """Run until ``stop`` is set or ``duration_s`` of simulated time has passed."""
        stop = stop or asyncio.Event()
        if self.lockstep is not None:
            await self._run_lockstep(stop)
        else:
            await self._run_free(stop)

    async def _run_free(self, stop: asyncio.Event) -> None:
        cfg = self.cfg
        dt = self.dt
        clock = self.clock
        k = 0
        next_stats = time.monotonic() + 1.0
        self.autostart(0.0)
        while not stop.is_set():
            k += 1
            t_k = k * dt
            delay = clock.wall_until(t_k)
            if delay > 0:
                try:
                    await asyncio.wait_for(stop.wait(), delay)
                    break
                except TimeoutError:
                    pass
            else:
                await asyncio.sleep(0)
            lag = clock.now() - t_k
            self.lag_max = max(self.lag_max, lag)
            self.lag_sum += max(lag, 0.0)
            self.ticks += 1
            behind = int(lag / dt)
            if behind > CATCHUP_TICKS:
                # far behind: one long step over the gap (the dynamics work at any dt)
                self.overruns += 1
                k += behind
                self.step(k * dt, min(dt * (behind + 1), MAX_STEP_S))
            else:
                # a little behind: fixed-dt steps back to back, telemetry once at the end
                for _ in range(behind):
                    self.step(t_k, dt)
                    k += 1
                    t_k = k * dt
                    self.catchup_steps += 1
                self.step(t_k, dt)
            t_k = k * dt
            self.send_due(t_k)
            if time.monotonic() >= next_stats:
                next_stats += 1.0
                self.radio.expire()
                if cfg.stats_path is not None:
                    self.write_stats(cfg.stats_path)
            if cfg.duration_s is not None and t_k >= cfg.duration_s:
                break

    async def _run_lockstep(self, stop: asyncio.Event) -> None:
        """Step k+1 when every participant has answered tick k; at most ``speed`` x real time.

        One step: wait for the answers; read what the radio holds (on one host everything a
        participant sent before its answer is queued by now); handle the participants' messages
        and the radio's in a fixed order; integrate; send the telemetry, the radio deliveries
        and then the ticks, coalesced per destination (``DatagramSocket.hold``): the radio's
        datagrams first, then each vehicle's (its replies, telemetry and tick, in that order),
        vehicle by vehicle as soon as each is complete (:meth:`World.collect_due`)."""
        cfg = self.cfg
        ls = self.lockstep
        assert ls is not None
        dt = self.dt
        hz = cfg.physics_hz
        pace = 0.0 if cfg.speed == float("inf") else dt / cfg.speed
        await ls.join_phase(stop)  # every participant has answered tick 0
        self.autostart(0.0)
        wall = time.monotonic()
        next_stats = wall + 1.0
        k = 0
        radio = self.radio.transport
        vehicles = [v.transport for v in self.vehicles]
        while await ls.wait(stop):
            t_k = self.sim_t
            if pace > 0:
                wall = max(wall + pace, time.monotonic() - 0.1)
                delay = wall - time.monotonic()
                if delay > 0:
                    await asyncio.sleep(delay)
            # everything sent from here to the ticks goes out coalesced, one datagram per
            # destination and socket: the radio's first (a node reads its radio on a tick)
            radio.hold()
            for tr in vehicles:
                tr.hold()
            radio.drain()
            ls.process_queues(t_k)
            self.radio.flush_inbox(t_k)
            k += 1
            t_us = round(k * 1e6 / hz)
            t = t_us / 1e6
            self.ticks += 1
            self.step(t, dt)
            self.radio.send_due(t)
            due = self.collect_due(t)
            ls.begin_step(t_us)
            # a participant asleep until a later step (it answered ahead) gets this step's
            # datagrams with its next tick: it is woken once, not every step
            keep: dict[int, list] = {}
            for p in ls.active:
                if p.asleep:
                    keep.setdefault(p.vehicle, []).append(p.addr)
            if keep:
                awake = {ls_p.vehicle for ls_p in ls.active if not ls_p.asleep}
                sleeping = {i + 1 for i in keep} - {i + 1 for i in awake}
                radio.flush([a for a, m in self.radio.members.items() if m[0] in sleeping])
            else:
                radio.flush()
            # then vehicle by vehicle: its telemetry and its ticks, out at once, so that its
            # participants start on the step while the next vehicle's are encoded
            now = time.monotonic()
            for i, tr in enumerate(vehicles):
                items = due.get(i)
                if items:
                    self.send_items(self.vehicles[i], items, t)
                ls.tick_vehicle(i, now)
                tr.flush(keep.get(i, ()))
            now = time.monotonic()
            if now >= next_stats:
                next_stats = now + 1.0
                self.radio.expire()
                if cfg.stats_path is not None:
                    self.write_stats(cfg.stats_path)
            if cfg.duration_s is not None and t >= cfg.duration_s - 1e-9:
                break
            if ls.pending == 0:
                await asyncio.sleep(0)  # no one to wait for: still serve the sockets
