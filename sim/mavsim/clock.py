"""The simulated clock: one object that every timestamp in the simulator comes from."""

from __future__ import annotations

import math
import time


class SimClock:
    """Simulated time, free-running or in lockstep.

    Free-running (the default), simulated time runs ``speed`` times faster than the wall clock
    since the clock was made. In lockstep (``lockstep=True``) simulated time is whatever the
    physics loop last reached (:meth:`advance`), and ``speed`` only caps how fast it may go;
    ``speed = inf`` is "as fast as possible".

    ``now()`` is simulated seconds since boot; MAVLink ``time_boot_ms`` is ``now() * 1000`` and
    ``time_usec`` (UTC) is the wall-clock epoch at boot plus simulated time, in integer
    microseconds so that a lockstep participant can echo a tick's timestamp exactly.
    """

    def __init__(self, speed: float = 1.0, lockstep: bool = False) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        if math.isinf(speed) and not lockstep:
            raise ValueError("an unlimited speed needs lockstep")
        self.speed = float(speed)
        self.lockstep = lockstep
        self._mono0 = time.monotonic()
        self.epoch0_us = int(time.time() * 1e6)
        self._t = 0.0

    def now(self) -> float:
        """Simulated seconds since boot."""
        if self.lockstep:
            return self._t
        return (time.monotonic() - self._mono0) * self.speed

    def advance(self, sim_t: float) -> None:
        """Lockstep: simulated time is now ``sim_t`` [s] (the physics loop reached it)."""
        self._t = sim_t

    def wall_delay(self, sim_seconds: float) -> float:
        """Wall-clock seconds that ``sim_seconds`` of simulated time take at ``speed`` (at
        least; in lockstep they can take longer)."""
        return sim_seconds / self.speed

    def wall_until(self, sim_t: float) -> float:
        """Free-running: wall seconds from now until simulated time ``sim_t`` (negative if
        past)."""
        return (sim_t - self.now()) / self.speed

    def time_boot_ms(self, sim_t: float | None = None) -> int:
        """MAVLink ``time_boot_ms`` [ms] at ``sim_t`` (default now), wrapped to uint32."""
        t = self.now() if sim_t is None else sim_t
        return int(round(t * 1e6)) // 1000 & 0xFFFFFFFF

    def time_usec(self, sim_t: float | None = None) -> int:
        """UTC microseconds since the Unix epoch on the simulated clock."""
        t = self.now() if sim_t is None else sim_t
        return self.epoch0_us + int(round(t * 1e6))

    def sim_us(self, time_usec: int) -> int:
        """Inverse of :meth:`time_usec`: simulated microseconds since boot."""
        return time_usec - self.epoch0_us
