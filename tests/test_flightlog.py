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
