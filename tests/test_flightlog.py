"""Descriptors from recorded telemetry use the simulator's rules: a batch-simulated run turned
into a telemetry log gives exactly the run's descriptors."""

import numpy as np
import pytest

from sim import Scenario
from sim.flightlog import FlightLog, flight_descriptors
from sim.trace import simulate_trace


@pytest.mark.parametrize("name", ["default", "frontiers2020"])
def test_log_of_a_trace_gives_the_trace_descriptors(name):
    scn = Scenario.load(name)
    lo, hi = scn.bounds_arrays()
    for seed in range(4):
        g = np.random.default_rng(seed).uniform(lo, hi)
        tr = simulate_trace(g, scn, seed=seed)
        if tr.snapshots < scn.time.n_snapshots:
            continue  # halted runs have no telemetry equivalent
        log = FlightLog()
        for t in range(len(tr.positions)):
            for a in range(scn.agents):
                # telemetry at 4 Hz: the same position repeated within a step
                for dt in (0.0, 0.25, 0.5, 0.75):
                    log.add_position(a + 1, t + dt, *tr.positions[t, a])
                if t % scn.localization.prediction_period_steps == 0:
                    log.add_prediction(a + 1, t + 0.01, *tr.predictions[t, a])
        np.testing.assert_allclose(flight_descriptors(log, scn), tr.descriptors, rtol=1e-12)


def test_sampling_last_heard_or_interpolated():
    """Last heard: what a node knew then (a missing report reads as a stop). Interpolated:
    where the vehicle was (straight flight at 5 m/s reads as 5 m/s across a gap)."""
    log = FlightLog()
    for t in (0.0, 0.5, 1.0, 2.5, 3.0):  # reports at 1.5 and 2.0 s lost
        log.add_position(1, t, 5.0 * t, 0.0)
    log.add_position(2, 1.0, 7.0, 8.0)  # one report only
    times = np.arange(0.0, 4.0, 1.0)
    held = log.sampled_positions(times)
    np.testing.assert_array_equal(held[:, 0, 0], [0.0, 5.0, 5.0, 15.0])
    lin = log.sampled_positions(times, interpolate=True)
    np.testing.assert_allclose(lin[:, 0, 0], [0.0, 5.0, 10.0, 15.0])
    np.testing.assert_array_equal(lin[:, 1], [[7.0, 8.0]] * 4)
    np.testing.assert_array_equal(held[:, 1], [[7.0, 8.0]] * 4)
