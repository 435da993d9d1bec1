"""Live behaviour descriptors of the flying swarm: the repertoire's own definitions (MODEL 6).

Computed on the ground from what the GCS hears (positions from ``GLOBAL_POSITION_INT``, emitter
predictions from the onboard nodes' ``DEBUG_VECT`` ``EMIT``) by
:class:`sim.flightlog.FlightDescriptors`, the code that gives a recorded flight its
descriptors, under the repertoire's scenario (its cell size, step, snapshots, grouping, disc,
pi and normalisers; ``default`` without a repertoire). So "live" and "predicted" are one
definition in every preset, and the live values of a flight equal what ``mfswarm report``
computes from its log:

* **exploration** (MODEL 4.1, 6.2): cell entries counted on one sample per physics step, the
  upper median over the scenario's normaliser. The normaliser is set for a whole evaluation, so
  the value grows during a flight and reaches the flight's descriptor at the end snapshot.
* **network** (MODEL 6.3): the network coverage of the swarm as it stands (one snapshot),
  capped at 1.
* **localization** (MODEL 6.4): the spread of each node's last ``history`` predictions.

Times are the vehicles' own clock (``time_boot_ms``: simulated seconds under the simulator),
from the first report after :meth:`LiveDescriptors.reset`; a vehicle stays in the swarm, at its
last position, once heard.

The live panel sets them beside what the repertoire says one flight of the active primitive
gives (:class:`Band`, :func:`bands_of`): the single-flight band q10-q90 and mean where the file
has predictions (``mfswarm repertoire predict``), else the stored evolution mean, marked as such.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mfbase.scenario import Scenario
from sim.flightlog import FlightDescriptors

if TYPE_CHECKING:
    from repertoires.repertoire import Elite

HISTORY = 120  # samples kept for the sparklines
AXES = ("exploration", "network", "localization")


@dataclass(frozen=True)
class Band:
    """What the repertoire says one flight of a primitive gives on one descriptor: the
    single-flight prediction (mean and q10-q90) if the file has one, else the stored evolution
    mean and its std (which is the spread of a mean of few simulations, not of one flight).

    Attributes:
        mean: predicted (or stored) mean. lo, hi: q10 and q90, None without a prediction.
        std: the stored std (NaN if unknown). wide: the band spans > 1/3 of the axis.
        predicted: True if from a prediction block.
    """

    mean: float
    lo: float | None = None
    hi: float | None = None
    std: float = math.nan
    wide: bool = False
    predicted: bool = False

    def where(self, x: float | None, *, pending: bool = False, growing: bool = False) -> str:
        """``"lo"`` / ``"in"`` / ``"hi"``: a flight's descriptor against the band; ``""``
        without a band or a value.

        ``pending``: ``x`` is a live value before the flight's end snapshot, when its
        descriptor does not exist yet (the band is for the whole flight: a swarm that has not
        spread out yet has a low network coverage, an exploration count has not had the time
        to grow), so there is no verdict, ``".."``; except that a ``growing`` value (the
        exploration count, which only grows) above the band is ``"hi"`` for good."""
        if x is None or self.lo is None or self.hi is None:
            return ""
        if pending:
            return "hi" if growing and x > self.hi else ".."
        return "lo" if x < self.lo else "hi" if x > self.hi else "in"

    def text(self) -> str:
        """``.25-.47 mean .36 !`` (the single-flight band q10-q90 and mean; ``!``: a wide
        band), or ``filed 0.53±0.01`` (no prediction: the stored mean and the std of its few
        simulations)."""
        if self.predicted and self.lo is not None and self.hi is not None:
            return (f"{compact(self.lo)}-{compact(self.hi)} mean {compact(self.mean)}"
                    + (" !" if self.wide else ""))
        sd = f"±{self.std:.2f}" if math.isfinite(self.std) else ""
        return f"filed {self.mean:.2f}{sd}"


def compact(x: float) -> str:
    """A descriptor in three characters: 0.364 -> '.36', 0.999 -> '1.0', 1.234 -> '1.2'."""
    v = round(float(x), 2)
    if 0 <= v < 1:
        return f"{v:.2f}"[1:]
    return f"{v:.1f}" if abs(v) < 10 else f"{v:.0f}"


def bands_of(el: Elite) -> dict[str, Band]:
    """Per descriptor name, the :class:`Band` of an elite."""
    p = el.prediction
    if p is None:
        return {n: Band(float(el.descriptor[k]), std=float(el.descriptor_std[k]))
                for k, n in enumerate(AXES)}
    return {n: Band(float(p.mean[k]), float(p.q10[k]), float(p.q90[k]),
                    float(el.descriptor_std[k]), bool(p.wide[k]), True)
            for k, n in enumerate(AXES)}


class LiveDescriptors:
    """Rolling live descriptors under a scenario's rules (:class:`FlightDescriptors`) and their
    recent history for the sparklines.

    Args:
        scenario: the rules; the ``default`` preset if None.
    """

    def __init__(self, scenario: Scenario | None = None) -> None:
        self.scenario = scenario if scenario is not None else Scenario.load("default")
        self.exploration: deque[float] = deque(maxlen=HISTORY)
        self.network: deque[float] = deque(maxlen=HISTORY)
        self.localization: deque[float] = deque(maxlen=HISTORY)
        self.reset()

    def reset(self, t0: float | None = None) -> None:
        """Start a new flight (e.g. when a primitive is engaged): counts, snapshots and
        histories restart; ``t0`` [s, vehicle clock] is its t = 0 (the next report's time if
        None)."""
        self.flight = FlightDescriptors(self.scenario)
        self.t0 = t0
        self.elapsed_s = 0.0  # vehicle seconds of the flight at the latest sample
        self.exploration.clear()
        self.network.clear()
        self.localization.clear()

    @property
    def counts(self) -> np.ndarray:
        """(nx, ny) int64 cell-entry counts of the flight so far (the map shades them)."""
        return self.flight.counts

    def _t(self, t: float) -> float:
        if self.t0 is None:
            self.t0 = t
        return t - self.t0

    def observe(self, sysid: int, t: float, x: float, y: float) -> None:
        """A position report of vehicle ``sysid`` at ``t`` [s, vehicle clock], (x, y) [m] in
        the area frame."""
        self.flight.position(sysid, self._t(t), x, y)

    def predict(self, sysid: int, t: float, x: float, y: float) -> None:
        """An emitter prediction (x, y) [m, area frame] shared by node ``sysid`` at ``t``."""
        self.flight.prediction(sysid, self._t(t), x, y)

    def sample(self, t: float) -> tuple[float, float, float | None]:
        """The three descriptors at ``t`` [s, vehicle clock], appended to the histories.

        Returns:
            (exploration, network, localization or None before any prediction).
        """
        self.elapsed_s = self._t(t)
        e, n, loc = self.flight.now(self.elapsed_s)
        self.exploration.append(e)
        self.network.append(n)
        if loc is not None:
            self.localization.append(loc)
        return e, n, loc

    @property
    def end_s(self) -> float:
        """When the flight's descriptors are final: the scenario's end snapshot [s] (800 s in
        the shipped presets). Before it exploration is still growing; after it the live values
        go on (the swarm flies on) but the flight's descriptors are :attr:`final`."""
        return self.scenario.time.end_snapshot_s

    @property
    def final(self) -> np.ndarray | None:
        """(3,) the flight's descriptors once its last snapshot is taken (as the repertoire
        files them), else None."""
        return self.flight.final
