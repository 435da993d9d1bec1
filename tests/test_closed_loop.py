"""Closed loop: `mfswarm sim` + `mfswarm onboard --sim 10` (real processes, loopback UDP,
accelerated time) fly published primitives as the batch simulator predicts, switch primitives in
flight, and survive a lossy, slow swarm radio and a vehicle that dies."""

from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from onboard.repfile import read_flight_repertoire
from sim import evaluate
from sim.descriptors import network_percent
from sim.flightlog import flight_descriptors
from sim.flighttest import engage_all, fly, swarm, sweep, takeoff_all

REP_PATH = str(Path(__file__).resolve().parents[1] / "repertoires/frontiers2020-published.npz")
REP = read_flight_repertoire(REP_PATH)

pytestmark = pytest.mark.timeout(400)


def mean_speed(log, t0, t1):
    p = log.sampled_positions(np.arange(t0, t1, 1.0))
    return float(np.linalg.norm(np.diff(p, axis=0), axis=2).mean())


def test_primitive_flies_as_the_batch_simulator_predicts():
    """HHH (exploring, high network, high localization spread) flown for the scenario's 800 s
    of evaluation: the flight's descriptors lie within the batch simulator's run-to-run spread
    of the same genome, and it explores as predicted (a swarm that stalls scores 0)."""
    r = fly(10, 12.0, REP_PATH, "HHH", seed=3, emitter=3)
    d = flight_descriptors(r["log"], r["scenario"])
    ev = evaluate(REP.genome_of(r["flat"]), r["scenario"], evals=60, seed=1)
    mean, std = ev.descriptors[0], ev.descriptor_std[0]
    assert np.all(np.abs(d - mean) <= 3.0 * std + 0.03), (d, mean, std)
    assert d[0] >= 0.1, d
    problems = [m.text for _, _, m in r["gcs"].log if m.get_type() == "STATUSTEXT"
                and any(w in m.text for w in ("LOST", "left OFFBOARD", "Failsafe"))]
    assert not problems, problems


def test_switching_primitive_in_flight_reorganises_the_swarm():
    """LHL (a still, spread-out network) switched to HLH (roaming) in flight, as in the
    paper's transition study (there at 900 s; here at 200 s to keep the test short): the swarm
    starts moving without a stop in the setpoint stream."""
    r = fly(10, 12.0, REP_PATH, "LHL", seed=5, emitter=1, duration_s=400.0,
            switch_to="HLH", switch_at_s=200.0)
    log = r["log"]
    scn = r["scenario"]

    def network(t0, t1):  # mean network coverage over [t0, t1) s, the scenario's rules
        pos = log.sampled_positions(np.arange(t0, t1, 5.0))
        return float(np.mean([network_percent(np.ascontiguousarray(p), scn.comm_radius_m,
                                              True, True, scn.descriptors.network_pi)
                              for p in pos]))

    # LHL holds a wide connected web (network ~0.96 in the repertoire), HLH roams apart (~0.22)
    net_before, net_after = network(150, 200), network(350, 400)
    assert net_before > net_after + 0.3, (net_before, net_after)
    assert mean_speed(log, 350, 400) > mean_speed(log, 150, 200), "the swarm starts roaming"
    acks = [m for _, _, m in r["gcs"].log if m.get_type() == "COMMAND_ACK"
            and m.command == 31010 and m.get_srcComponent() == 191 and m.result == 0]
    assert {m.get_srcSystem() for m in acks} == set(range(1, 11))
    problems = [m.text for _, _, m in r["gcs"].log if m.get_type() == "STATUSTEXT"
                and ("left OFFBOARD" in m.text or "Failsafe" in m.text)]
    assert not problems, problems


def test_lossy_slow_radio_and_a_dead_vehicle():
    """20 % loss and 200 ms latency on the swarm radio: every node still acknowledges the
    selection, the swarm flies, no node crashes; a vehicle killed in flight is dropped from the
    others' neighbour inputs. (The dead vehicle's radio dies with it, so its node goes quiet on
    the swarm; the nodes' process keeps running.)"""
    n = 10
    with swarm(n, 8.0, "--repertoire", REP_PATH,
               sim_args=("--radio-loss", "0.2", "--radio-latency", "0.2", "--seed", "2")
               ) as (gcs, _):
        takeoff_all(gcs, n, timeout=90)
        sweep(gcs, n, 31010, REP.resolve("HHH"), REP.repertoire_id, timeout=90,
              since=len(gcs.log))
        engage_all(gcs, n, timeout=90)
        gcs.wait(lambda: sum((getattr(gcs.latest.get((s, 1, "HEARTBEAT")), "custom_mode", 0)
                              >> 16) & 0xFF == 6 for s in range(1, n + 1)) == n, 60,
                 "all vehicles in OFFBOARD")
        gcs.wait(lambda: all(getattr(gcs.latest.get((s, 191, "NAMED_VALUE_INT")), "value", 0)
                             == n - 1 for s in range(1, n + 1)), 30, "every node hears all")
        p0 = {s: gcs.latest[(s, 1, "GLOBAL_POSITION_INT")] for s in range(1, n + 1)}
        for _ in range(10):  # the kill may be lost on the radio: repeat it
            gcs.command_vehicle(3, M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR,
                                M.FAILURE_TYPE_OFF, 0)
            gcs.poll(0.2)
        mark = len(gcs.log)

        def dropped() -> bool:
            latest = {}
            for _, _, m in gcs.log[mark:]:
                if m.get_type() == "NAMED_VALUE_INT" and m.get_srcComponent() == 191:
                    latest[m.get_srcSystem()] = m.value
            return all(latest.get(s) == n - 2 for s in range(1, n + 1) if s != 3)

        gcs.wait(dropped, 60, "the dead vehicle dropped by every other node")
        gcs.poll(3.0)
        moved = [s for s in range(1, n + 1) if s != 3 and
                 abs(gcs.latest[(s, 1, "GLOBAL_POSITION_INT")].lat - p0[s].lat) > 50]
        assert len(moved) >= n - 3  # the swarm flies on
        alive = {m.get_srcSystem() for _, _, m in gcs.log[-2000:]
                 if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191}
        assert alive == set(range(1, n + 1)) - {3}
        assert gcs.processes["onboard"].poll() is None  # no node crashed the process
        assert gcs.processes["sim"].poll() is None
