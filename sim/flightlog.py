"""Behaviour descriptors of a real (or MAVLink-simulated) flight, from telemetry.

The same descriptor functions as the batch simulator (``sim.descriptors``), applied to what a
ground station hears: every vehicle's positions (GLOBAL_POSITION_INT) and every node's emitter
predictions (DEBUG_VECT ``EMIT``). Positions are sampled once per physics step (the value last
heard at or before each step), cell entries are counted on those samples
(:func:`onboard.coverage.enter_cells`), snapshots are taken at the scenario's snapshot times and
the localization spread uses each node's last ``history`` predictions before the end snapshot —
as MODEL 6 defines them for the simulator, with the scenario's grouping, disc, pi and
normalisers.

:class:`FlightDescriptors` is the one implementation, incremental: it takes reports in time
order, so the ground station's live panel (``gcs.live``) runs it as telemetry arrives, and
:func:`flight_descriptors` / :func:`descriptor_series` replay a recorded :class:`FlightLog`
through it. Live and recorded are therefore one definition.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from mfbase.scenario import Scenario
from onboard.coverage import enter_cells
from sim.descriptors import exploration_value, localization_value, network_percent


@dataclass
class FlightLog:
    """Telemetry of one flight; times in simulated seconds from the start of the behaviour.

    ``positions[sysid]`` and ``predictions[sysid]`` are lists of (t_s, x_m, y_m), area frame.
    """

    positions: dict[int, list[tuple[float, float, float]]] = field(default_factory=dict)
    predictions: dict[int, list[tuple[float, float, float]]] = field(default_factory=dict)

    def add_position(self, sysid: int, t: float, x: float, y: float) -> None:
        self.positions.setdefault(sysid, []).append((t, x, y))

    def add_prediction(self, sysid: int, t: float, x: float, y: float) -> None:
        self.predictions.setdefault(sysid, []).append((t, x, y))

    def sampled_positions(self, times: np.ndarray, interpolate: bool = False) -> np.ndarray:
        """(T, n, 2) positions [m] at ``times`` [s], vehicles in sysid order.

        By default the last value heard at or before each time (the first value before the
        first report), which is what a node acting at that time knew. ``interpolate=True``
        joins the reports linearly instead (held constant outside them): the better estimate
        of where a vehicle *was*, e.g. for speeds from telemetry, where a late or missing 2 Hz
        report would otherwise read as a stop followed by a jump."""
        ids = sorted(self.positions)
        times = np.asarray(times, dtype=np.float64)
        out = np.zeros((len(times), len(ids), 2))
        for k, s in enumerate(ids):
            a = np.array(sorted(self.positions[s]))
            if interpolate:
                out[:, k, 0] = np.interp(times, a[:, 0], a[:, 1])
                out[:, k, 1] = np.interp(times, a[:, 0], a[:, 2])
            else:
                idx = np.clip(np.searchsorted(a[:, 0], times, side="right") - 1, 0, len(a) - 1)
                out[:, k, :] = a[idx, 1:3]
        return out


#: Tolerance [s] of the step and snapshot times (a report at 3 s belongs to step 3; a query at
#: 10 s sees the samples strictly before it).
EPS_S = 1e-9


class FlightDescriptors:
    """The descriptors of one flight, updated as its telemetry arrives (in time order).

    Feed :meth:`position` and :meth:`prediction` reports, times in seconds from the start of
    the behaviour (t = 0 is the scenario's t = 0). A physics-step sample k (at t = k dt) is
    taken, with each vehicle's last position at or before k dt, as soon as a report or query
    later than k dt arrives; snapshot s (at t = s, the state after the step before it) as soon
    as one at or after s arrives. :meth:`now` gives the descriptors as they stand (the rows of
    :func:`descriptor_series`), :attr:`final` the flight's descriptors once the last snapshot is
    taken (:func:`flight_descriptors`).

    Vehicles are kept in sysid order (the list order of the ``ffi2020`` grouping); a vehicle
    is part of the swarm from its first report on and stays, at its last position, after its
    last. Cost per physics step: one pass over the vehicles; per :meth:`now`: one network
    coverage (about 12 ms for 250 vehicles).

    Args:
        scenario: the rules (cell size, step, snapshots, link radius, grouping, disc, pi,
            normalisers, prediction history).
    """

    def __init__(self, scenario: Scenario) -> None:
        self.scn = scenario
        t = scenario.time
        self._dt = t.physics_dt_s
        self._snap_t = [k * t.snapshot_period_s for k in range(t.n_snapshots)]
        # a snapshot at s > 0 is the state after step s / dt - 1: s / dt samples; at 0, one
        self._snap_need = [max(1, int(round(s / self._dt))) for s in self._snap_t]
        self._mid = (t.n_snapshots - 1) // 2
        self._hist = scenario.localization.history
        d = scenario.descriptors
        self._net_args = (scenario.comm_radius_m, d.network_grouping == "ffi2020",
                          d.network_disc == "polygon64", d.network_pi)
        self.counts = np.zeros(scenario.grid_shape, dtype=np.int64)
        self._ids: list[int] = []  # sysids heard, ascending
        self._row: dict[int, int] = {}  # sysid -> its row in the arrays below
        self._last = np.zeros((0, 2))  # last reported position per id
        self._sample = np.zeros((0, 2))  # positions at the latest sample
        self._sampled = np.zeros(0, dtype=np.bool_)  # id is in that sample
        self._prev = np.zeros((0, 2), dtype=np.int64)  # current cell per id
        self._entered = np.zeros(0, dtype=np.bool_)
        self._preds: dict[int, deque[tuple[float, float]]] = {}
        self.samples = 0  # physics-step samples taken (steps 0 .. samples - 1)
        self._snaps = 0  # snapshots taken
        self._net_mid = math.nan
        self.final: np.ndarray | None = None

    # ---------------------------------------------------------------------------- input
    def position(self, sysid: int, t: float, x: float, y: float) -> None:
        """Vehicle ``sysid`` reported (x, y) [m, area frame] at ``t`` [s]."""
        self.advance(t)
        k = self._row.get(sysid)
        if k is None:
            k = self._add_vehicle(sysid)
        self._last[k, 0] = x
        self._last[k, 1] = y

    def prediction(self, sysid: int, t: float, x: float, y: float) -> None:
        """Node ``sysid`` shared its emitter prediction (x, y) [m, area frame] at ``t`` [s]."""
        self.advance(t)
        self._preds.setdefault(sysid, deque(maxlen=self._hist)).append((x, y))

    def advance(self, t: float) -> None:
        """Take every sample and snapshot due before or at ``t`` [s] (reports up to ``t`` must
        have been given)."""
        while True:
            j = self._snaps
            if (j < len(self._snap_t) and self.samples == self._snap_need[j]
                    and t >= self._snap_t[j] - EPS_S):
                self._snapshot()
                continue
            if self.samples * self._dt < t - EPS_S and not (
                    j < len(self._snap_t) and self.samples == self._snap_need[j]):
                self._take_sample()
                continue
            break

    # ---------------------------------------------------------------------------- output
    def now(self, t: float) -> tuple[float, float, float | None]:
        """(exploration, network, localization or None before any prediction) at ``t`` [s]:
        the entry counts so far over the scenario's normaliser (it reaches the flight's value
        at the end snapshot), one snapshot's network coverage capped at 1, and the spread of
        each node's last ``history`` predictions."""
        self.advance(t)
        d = self.scn.descriptors
        expl = float(exploration_value(self.counts, d.exploration_normaliser))
        pos = self._sample[self._sampled] if self.samples else self._last
        net = min(1.0, self._network(pos))
        loc = self._localization() if self._preds else None
        return expl, net, loc

    @property
    def vehicles(self) -> list[int]:
        """The sysids heard, ascending."""
        return list(self._ids)

    # ---------------------------------------------------------------------------- internals
    def _add_vehicle(self, sysid: int) -> int:
        k = bisect.bisect(self._ids, sysid)
        self._ids.insert(k, sysid)
        self._row = {s: r for r, s in enumerate(self._ids)}
        self._last = np.insert(self._last, k, 0.0, axis=0)
        self._sample = np.insert(self._sample, k, 0.0, axis=0)
        self._sampled = np.insert(self._sampled, k, False)
        self._prev = np.insert(self._prev, k, -1, axis=0)
        self._entered = np.insert(self._entered, k, False)
        return k

    def _take_sample(self) -> None:
        self._sample[:] = self._last
        self._sampled[:] = True
        if len(self._ids):
            enter_cells(self._last, self.scn.cell_size_m, self.counts, self._prev,
                        self._entered)
        self.samples += 1

    def _network(self, pos: np.ndarray) -> float:
        if len(pos) == 0:
            return 0.0
        return float(network_percent(np.ascontiguousarray(pos), *self._net_args))

    def _localization(self) -> float:
        ids = sorted(self._preds)
        hist = np.zeros((max(1, len(ids)), self._hist, 2))
        count = np.zeros(max(1, len(ids)), dtype=np.int64)
        for k, s in enumerate(ids):
            q = self._preds[s]
            if q:
                hist[k, :len(q)] = np.asarray(q)
            count[k] = len(q)
        return float(localization_value(hist, count,
                                        self.scn.descriptors.localization_normaliser_m))

    def _snapshot(self) -> None:
        j = self._snaps
        self._snaps += 1
        last = len(self._snap_t) - 1
        if j not in (self._mid, last):
            return
        net = self._network(self._sample[self._sampled])
        if j == self._mid:
            self._net_mid = net
        if j == last:
            expl = float(exploration_value(self.counts,
                                           self.scn.descriptors.exploration_normaliser))
            self.final = np.array([expl, min(1.0, 0.5 * (self._net_mid + net)),
                                   self._localization()])


def _events(log: FlightLog) -> list[tuple[float, int, int, float, float]]:
    """The log's reports as (t, kind 0 position / 1 prediction, sysid, x, y), in time order;
    each vehicle's first position is also given at t = 0 (a vehicle heard late stands where
    it was first heard, as :meth:`FlightLog.sampled_positions` holds it)."""
    ev = []
    for s, reports in log.positions.items():
        r = sorted(reports)
        if r and r[0][0] > 0.0:
            ev.append((0.0, 0, s, r[0][1], r[0][2]))
        ev += [(t, 0, s, x, y) for t, x, y in r]
    for s, reports in log.predictions.items():
        ev += [(t, 1, s, x, y) for t, x, y in sorted(reports)]
    ev.sort(key=lambda e: e[0])  # stable: each vehicle's own order is kept
    return ev


def _feed(fd: FlightDescriptors, e: tuple[float, int, int, float, float]) -> None:
    (fd.position if e[1] == 0 else fd.prediction)(e[2], e[0], e[3], e[4])


def flight_descriptors(log: FlightLog, scn: Scenario) -> np.ndarray:
    """(3,) exploration, network, localization of a recorded flight under ``scn``'s rules
    (:class:`FlightDescriptors` over the whole log; a log that ends early holds every
    vehicle's last position to the end snapshot)."""
    fd = FlightDescriptors(scn)
    for e in _events(log):
        _feed(fd, e)
    fd.advance(scn.time.end_snapshot_s)
    assert fd.final is not None
    return fd.final


def descriptor_series(log: FlightLog, scn: Scenario, times: np.ndarray) -> np.ndarray:
    """(T, 3) the descriptors as they stand at each of ``times`` [s] (ascending, from the start
    of the behaviour): :meth:`FlightDescriptors.now` after the reports strictly before each
    time, i.e.

    * exploration: the cell-entry counts so far over the scenario's normaliser (which is set for
      the whole evaluation, so it grows towards the final value and equals it at the end
      snapshot);
    * network: one snapshot's network coverage at that time (the final value is the mean of the
      middle and end snapshots, capped at 1);
    * localization: the spread of each node's last ``history`` predictions before that time
      (NaN if the log has none at all).
    """
    times = np.asarray(times, dtype=np.float64)
    out = np.full((len(times), 3), np.nan)
    if not log.positions or len(times) == 0:
        return out
    fd = FlightDescriptors(scn)
    for s in log.predictions:  # every node with predictions takes part from the start
        fd._preds.setdefault(s, deque(maxlen=scn.localization.history))
    ev = _events(log)
    k = 0
    for i, x in enumerate(times):
        while k < len(ev) and ev[k][0] < x - EPS_S:
            _feed(fd, ev[k])
            k += 1
        e, n, loc = fd.now(float(x))
        out[i] = (e, n, np.nan if loc is None else loc)
    return out
