"""The ground station's live descriptors are the scenario's own descriptor definitions: on the
same positions and predictions they equal what a recorded flight gives
(``sim.flightlog``), which equals the batch simulator's descriptors, in both presets."""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from gcs.app import GcsApp
from gcs.live import LiveDescriptors
from mfbase.geo import area_to_latlon
from repertoires.repertoire import Repertoire
from sim import Scenario
from sim.flightlog import FlightLog, descriptor_series, flight_descriptors
from sim.trace import simulate_trace

PUBLISHED = "repertoires/frontiers2020-published.npz"
T0 = 37.5  # the vehicles' clock at the start of the behaviour [s]


def _trace(scn: Scenario):  # noqa: ANN202
    """A batch-simulated run that did not halt."""
    lo, hi = scn.bounds_arrays()
    for seed in range(20):
        tr = simulate_trace(np.random.default_rng(seed).uniform(lo, hi), scn, seed=seed)
        if tr.snapshots == scn.time.n_snapshots:
            return tr
    raise AssertionError("every run halted")


def _reports(tr, scn: Scenario) -> list[tuple[float, int, int, float, float]]:  # noqa: ANN001
    """(t, kind 0 position / 1 prediction, sysid, x, y): telemetry at 4 Hz, predictions just
    after their step, in time order."""
    out = []
    for t in range(len(tr.positions)):
        for a in range(scn.agents):
            for dt in (0.0, 0.25, 0.5, 0.75):
                out.append((t + dt, 0, a + 1, *tr.positions[t, a]))
            if t % scn.localization.prediction_period_steps == 0:
                out.append((t + 0.125, 1, a + 1, *tr.predictions[t, a]))
    out.sort(key=lambda r: r[0])
    return out


@pytest.mark.parametrize("name", ["default", "frontiers2020"])
def test_live_equals_the_flight_descriptors(name: str) -> None:
    scn = Scenario.load(name)
    tr = _trace(scn)
    live = LiveDescriptors(scn)
    live.reset(T0)
    log = FlightLog()
    times = np.arange(10.0, 890.0 + 1e-9, 10.0)
    series = []
    q = 0
    for t, kind, s, x, y in _reports(tr, scn):
        while q < len(times) and times[q] <= t:  # the panel samples between reports
            series.append(live.sample(T0 + times[q]))
            q += 1
        (log.add_position if kind == 0 else log.add_prediction)(s, t, x, y)
        (live.observe if kind == 0 else live.predict)(s, T0 + t, x, y)
    want = descriptor_series(log, scn, times)
    got = np.array([(e, n, np.nan if loc is None else loc) for e, n, loc in series])
    np.testing.assert_array_equal(got, want)
    assert live.final is not None
    np.testing.assert_array_equal(live.final, flight_descriptors(log, scn))
    np.testing.assert_allclose(live.final, tr.descriptors, rtol=1e-12)
    # the exploration the panel shows reaches the flight's value at the end snapshot
    end = list(times).index((scn.time.n_snapshots - 1) * scn.time.snapshot_period_s)
    assert got[end, 0] == live.final[0]


def test_live_network_follows_the_preset() -> None:
    """Ten vehicles far apart: the largest group is one vehicle; its disc over
    10 pi R^2 / 2 is 0.2 exactly under ``default``, a 64-gon over 3.14 under
    ``frontiers2020`` (0.19978, MODEL 6.3)."""
    got = {}
    for name in ("default", "frontiers2020"):
        live = LiveDescriptors(Scenario.load(name))
        live.reset(0.0)
        for s in range(10):
            live.observe(s + 1, 0.0, 50.0 + 100 * s, 50.0 + 100 * (s % 2) * 4.5)
        got[name] = live.sample(2.0)[1]
    assert got["default"] == pytest.approx(0.2, abs=1e-12)
    assert got["frontiers2020"] == pytest.approx(0.1997801586, abs=1e-9)
    one = LiveDescriptors(Scenario.load("default"))
    one.observe(1, 5.0, 500.0, 500.0)
    assert one.sample(7.0)[1] == 1.0  # one disc over 1 * pi R^2 / 2: capped at 1


def test_live_exploration_counts_one_sample_per_physics_step() -> None:
    """Cells are entered on the state at each physics step, as the simulator counts them: a
    vehicle crossing four cells between two steps enters one, and the count is normalised
    by the scenario's whole-evaluation normaliser (9 in the model)."""
    scn = Scenario.load("default")
    live = LiveDescriptors(scn)
    live.reset(100.0)
    live.observe(1, 100.0, 50.0, 50.0)
    for k, x in enumerate((150.0, 250.0, 350.0, 450.0)):
        live.observe(1, 100.2 + 0.2 * k, x, 50.0)
    live.sample(102.0)  # steps 0 (cell 0, 0) and 1 (the last report: cell 4, 0)
    assert live.counts.sum() == 2 and live.counts[0, 0] == 1 and live.counts[4, 0] == 1
    assert live.flight.samples == 2
    # 100 vehicles, one per cell: the upper median is 1 entry, over the normaliser
    live.reset(0.0)
    for s in range(100):
        live.observe(s + 1, 0.0, 50.0 + 100 * (s % 10), 50.0 + 100 * (s // 10))
    e, _, loc = live.sample(0.5)
    assert e == pytest.approx(1 / scn.descriptors.exploration_normaliser) and loc is None


def _decode(msg: M.MAVLink_message, sysid: int, compid: int) -> M.MAVLink_message:
    return M.MAVLink(None, 0, 0).decode(bytearray(msg.pack(M.MAVLink(None, sysid, compid))))


def test_app_live_panel_runs_the_repertoire_scenario() -> None:
    """The GCS feeds GLOBAL_POSITION_INT and the nodes' EMIT predictions, timed by the
    vehicles' clock, to the repertoire's scenario rules (the published file: frontiers2020)."""
    rep = Repertoire.load(PUBLISHED)
    app = GcsApp(repertoire=rep, clock=lambda: 0.0, live_timers=False)
    scn = app.live.scenario
    assert scn.name == "frontiers2020"
    tr = _trace(scn)
    lat0, lon0 = scn.area.origin_lat_deg, scn.area.origin_lon_deg
    log = FlightLog()
    for t, kind, s, x, y in _reports(tr, scn):
        if t > 801.0:
            break
        if kind == 0:
            lat, lon = area_to_latlon(x, y, lat0, lon0)
            msg = M.MAVLink_global_position_int_message(int(round((T0 + t) * 1000)),
                                                        int(round(lat * 1e7)),
                                                        int(round(lon * 1e7)), 20000, 20000,
                                                        0, 0, 0, 0)
            app.ingest(_decode(msg, s, 1), 0.0)
            v = app.fleet.get(s)
            log.add_position(s, v.time_boot_s - T0, v.x_m, v.y_m)
        else:  # DEBUG_VECT EMIT: x north, y east
            msg = M.MAVLink_debug_vect_message(b"EMIT", 0, y, x, 0.0)
            app.ingest(_decode(msg, s, 191), 0.0)
            log.add_prediction(s, app.fleet.get(s).time_boot_s - T0, x, y)
    app.sample_descriptors()
    assert app.live.final is not None
    np.testing.assert_array_equal(app.live.final, flight_descriptors(log, scn))
    # telemetry rounds positions to 1e-7 degrees (about a centimetre): the same flight
    np.testing.assert_allclose(app.live.final, tr.descriptors, atol=0.02)
