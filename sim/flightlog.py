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


def flight_descriptors(log: FlightLog, scn: Scenario) -> np.ndarray:
    """(3,) exploration, network, localization of a recorded flight under ``scn``'s rules."""
    t = scn.time
    snaps = [k * t.snapshot_period_s for k in range(t.n_snapshots)]
    end_t = snaps[-1]
    times = np.arange(0.0, end_t + 1e-9, t.physics_dt_s)
    pos = log.sampled_positions(times)
    nx, ny = scn.grid_shape
    counts = np.zeros((nx, ny), dtype=np.int64)
    prev = [(-1, -1)] * pos.shape[1]
    for k in range(len(times)):
        if times[k] >= end_t:
            break  # the end snapshot is the state after the step before it
        for a in range(pos.shape[1]):
            c = coverage_cell(pos[k, a, 0], pos[k, a, 1], scn.cell_size_m, nx, ny)
            if c != prev[a]:
                counts[c] += 1
                prev[a] = c
    d = scn.descriptors
    expl = exploration_value(counts, d.exploration_normaliser)
    snap_idx = [int(round(s / t.physics_dt_s)) - (1 if s > 0 else 0) for s in snaps]
    mid, end = snap_idx[(len(snaps) - 1) // 2], snap_idx[-1]
    grouping = d.network_grouping == "ffi2020"
    poly = d.network_disc == "polygon64"
    net = min(1.0, 0.5 * sum(network_percent(np.ascontiguousarray(pos[i]), scn.comm_radius_m,
                                             grouping, poly, d.network_pi) for i in (mid, end)))
    H = scn.localization.history
    ids = sorted(log.predictions)
    hist = np.zeros((max(1, len(ids)), H, 2))
    count = np.zeros(max(1, len(ids)), dtype=np.int64)
    for k, s in enumerate(ids):
        pr = [p for p in sorted(log.predictions[s]) if p[0] < end_t][-H:]
        for j, (_, x, y) in enumerate(pr):
            hist[k, j] = (x, y)
        count[k] = len(pr)
    loc = localization_value(hist, count, d.localization_normaliser_m)
    return np.array([expl, net, loc])
