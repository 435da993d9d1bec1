"""The simulated clock: one object that every timestamp in the simulator comes from."""

from __future__ import annotations

import time


class SimClock:
    """Simulated time that runs ``speed`` times faster than the wall clock.

    ``now()`` is simulated seconds since boot; MAVLink ``time_boot_ms`` is ``now() * 1000`` and
    ``time_usec`` (UTC) is the wall-clock epoch at boot plus simulated time.
    """

    def __init__(self, speed: float = 1.0) -> None:
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        self.speed = float(speed)
        self._mono0 = time.monotonic()
        self._epoch0 = time.time()

    def now(self) -> float:
        """Simulated seconds since boot."""
        return (time.monotonic() - self._mono0) * self.speed

    def wall_delay(self, sim_seconds: float) -> float:
        """Wall-clock seconds that ``sim_seconds`` of simulated time take."""
        return sim_seconds / self.speed

    def wall_until(self, sim_t: float) -> float:
        """Wall seconds from now until simulated time ``sim_t`` (negative if past)."""
        return (sim_t - self.now()) / self.speed

    def time_boot_ms(self, sim_t: float | None = None) -> int:
        """MAVLink ``time_boot_ms`` [ms] at ``sim_t`` (default now), wrapped to uint32."""
        t = self.now() if sim_t is None else sim_t
        return int(t * 1000.0) & 0xFFFFFFFF

    def time_usec(self, sim_t: float | None = None) -> int:
        """UTC microseconds since the Unix epoch on the simulated clock."""
        t = self.now() if sim_t is None else sim_t
        return int((self._epoch0 + t) * 1e6)
