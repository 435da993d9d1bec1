"""Behaviour descriptors of a real (or MAVLink-simulated) flight, from recorded telemetry.

The same descriptor functions as the batch simulator (``sim.descriptors``), applied to what a
ground station records: every vehicle's positions (GLOBAL_POSITION_INT) and every node's emitter
predictions (DEBUG_VECT ``EMIT``). Positions are sampled once per physics step (the value last
heard at or before each step), cell entries are counted on those samples, snapshots are taken at
the scenario's snapshot times and the localization spread uses each node's last ``history``
predictions before the end snapshot — as MODEL 6 defines them for the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from onboard.coverage import coverage_cell
from onboard.scenario import Scenario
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


def _entry_counts(pos: np.ndarray, scn: Scenario, upto: list[int]) -> list[np.ndarray]:
    """Cell-entry counts (MODEL 4.1) over the samples ``pos[:k]`` for each ``k`` in ``upto``
    (ascending); ``pos``: (T, n, 2) positions [m] at the physics steps."""
    nx, ny = scn.grid_shape
    counts = np.zeros((nx, ny), dtype=np.int64)
    prev = [(-1, -1)] * pos.shape[1]
    out = []
    k = 0
    for stop in upto:
        while k < min(stop, len(pos)):
            for a in range(pos.shape[1]):
                c = coverage_cell(pos[k, a, 0], pos[k, a, 1], scn.cell_size_m, nx, ny)
                if c != prev[a]:
                    counts[c] += 1
                    prev[a] = c
            k += 1
        out.append(counts.copy())
    return out


def _network(pos: np.ndarray, scn: Scenario) -> float:
    """network_percent of one snapshot (n, 2) under ``scn``'s grouping and disc rules."""
    d = scn.descriptors
    return network_percent(np.ascontiguousarray(pos), scn.comm_radius_m,
                           d.network_grouping == "ffi2020", d.network_disc == "polygon64",
                           d.network_pi)


def _localization(log: FlightLog, scn: Scenario, before_t: float) -> float:
    """localization_value of each node's last ``history`` predictions before ``before_t``."""
    H = scn.localization.history
    ids = sorted(log.predictions)
    hist = np.zeros((max(1, len(ids)), H, 2))
    count = np.zeros(max(1, len(ids)), dtype=np.int64)
    for k, s in enumerate(ids):
        pr = [p for p in sorted(log.predictions[s]) if p[0] < before_t][-H:]
        for j, (_, x, y) in enumerate(pr):
            hist[k, j] = (x, y)
        count[k] = len(pr)
    return localization_value(hist, count, scn.descriptors.localization_normaliser_m)


def flight_descriptors(log: FlightLog, scn: Scenario) -> np.ndarray:
    """(3,) exploration, network, localization of a recorded flight under ``scn``'s rules."""
    t = scn.time
    snaps = [k * t.snapshot_period_s for k in range(t.n_snapshots)]
    end_t = snaps[-1]
    times = np.arange(0.0, end_t + 1e-9, t.physics_dt_s)
    pos = log.sampled_positions(times)
    # the end snapshot is the state after the step before it: count the samples before end_t
    n_before = int(np.searchsorted(times, end_t - 1e-9, side="right"))
    (counts,) = _entry_counts(pos, scn, [n_before])
    d = scn.descriptors
    expl = exploration_value(counts, d.exploration_normaliser)
    snap_idx = [int(round(s / t.physics_dt_s)) - (1 if s > 0 else 0) for s in snaps]
    mid, end = snap_idx[(len(snaps) - 1) // 2], snap_idx[-1]
    net = min(1.0, 0.5 * sum(_network(pos[i], scn) for i in (mid, end)))
    loc = _localization(log, scn, end_t)
    return np.array([expl, net, loc])


def descriptor_series(log: FlightLog, scn: Scenario, times: np.ndarray) -> np.ndarray:
    """(T, 3) the descriptors as they stand at each of ``times`` [s] (ascending, from the start
    of the behaviour), by the rules of :func:`flight_descriptors`:

    * exploration: the cell-entry counts so far over the scenario's normaliser (which is set for
      the whole evaluation, so it grows towards the final value and equals it at the end
      snapshot);
    * network: one snapshot's network coverage at that time (the final value is the mean of the
      middle and end snapshots, capped at 1);
    * localization: the spread of each node's last ``history`` predictions before that time.
    """
    times = np.asarray(times, dtype=np.float64)
    out = np.full((len(times), 3), np.nan)
    if not log.positions or len(times) == 0:
        return out
    dt = scn.time.physics_dt_s
    steps = np.arange(0.0, float(times.max()) + 1e-9, dt)
    pos = log.sampled_positions(steps)
    upto = [int(np.searchsorted(steps, x - 1e-9, side="right")) for x in times]
    counts = _entry_counts(pos, scn, upto)
    d = scn.descriptors
    for i, x in enumerate(times):
        k = max(0, min(len(steps) - 1, upto[i] - 1))
        out[i, 0] = exploration_value(counts[i], d.exploration_normaliser)
        out[i, 1] = min(1.0, _network(pos[k], scn))
        out[i, 2] = _localization(log, scn, x) if log.predictions else np.nan
    return out
