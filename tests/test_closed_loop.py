"""Closed loop: `mfswarm sim` + `mfswarm onboard --sim 10` (real processes, loopback UDP, in
lockstep at --speed max: as fast as the host allows, and no slower host can trip a timeout, so
PX4's offboard-loss failsafe keeps its default 1 s) fly published primitives as the batch
simulator predicts, switch primitives in flight, and survive a lossy, slow swarm radio and a
vehicle that dies. The ground station (the test) is not a lockstep participant: its commands,
retries and timeouts are in wall time while simulated time runs many times faster."""

from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from onboard.repfile import read_flight_repertoire
from sim import evaluate
from sim.flightlog import flight_descriptors
from sim.flighttest import (
    BROKEN_MAX,
    FLIES_OFF_MPS,
    HHH_CELL,
    KEEPS_FLYING_MPS,
    SWITCH_AT_S,
    SWITCH_END_S,
    SWITCH_FROM,
    SWITCH_TO,
    WEB_MIN,
    autopilot_of,
    engage_all,
    fly,
    mean_speed_mps,
    network_series,
    swarm,
    sweep,
    takeoff_all,
)

REP_PATH = str(Path(__file__).resolve().parents[1] / "repertoires/frontiers2020-published.npz")
REP = read_flight_repertoire(REP_PATH)

pytestmark = pytest.mark.timeout(400)


def speed(log, t0: float, t1: float) -> float:
    """Swarm mean speed [m/s] over [t0, t1) s of a flight."""
    return mean_speed_mps(log.sampled_positions(np.arange(t0, t1, 1.0), interpolate=True))


def network(log, scn, t0: float, t1: float) -> np.ndarray:
    """Network coverage every 5 s over [t0, t1) s of a flight."""
    return network_series(log.sampled_positions(np.arange(t0, t1, 5.0)), scn)


def test_primitive_flies_as_the_batch_simulator_predicts():
    """HHH (exploring, high network, high localization spread) flown for the scenario's 800 s
    of evaluation by a mixed fleet, PX4 and ArduPilot Copter vehicles in turn (``sim
    --autopilot px4,ardupilot``): every node acknowledges the selection (10/10) and every
    vehicle flies its autopilot's companion mode (PX4 OFFBOARD, ArduPilot GUIDED); the
    flight's descriptors lie within the batch simulator's run-to-run spread of the same genome,
    and the swarm flies off (hovering vehicles would pass the band on exploration, whose lower
    edge is below 0).

    One mixed flight rather than one per autopilot (as until 83cbc39, the suite's two longest
    tests): the autopilot changes mode names, take-off and failsafes, not the horizontal motion
    model (docs/closed_loop.md), so both autopilots' vehicles in one swarm are judged against
    the same band, and the swarm's descriptors need all ten to follow their node.

    A flight is one random draw, so the thresholds come from the batch simulator's single runs
    (bench/flight_test_calibration.py; figures in docs/closed_loop.md). An earlier check,
    exploration >= 0.1, failed 1 % of correct runs: HHH genuinely stalls that often."""
    r = fly(10, "max", REP_PATH, HHH_CELL, seed=3, emitter=3,
            sim_args=("--autopilot", "px4,ardupilot"))
    gcs = r["gcs"]
    assert r["select_acks"] == set(range(1, 11))
    expected = {s: ("px4", "OFFBOARD") if s % 2 else ("ardupilot", "GUIDED")
                for s in range(1, 11)}
    flown = {s: (autopilot_of(gcs, s).key,
                 mavutil.mode_string_v10(gcs.latest[(s, 1, "HEARTBEAT")]))
             for s in range(1, 11)}
    assert flown == expected
    d = flight_descriptors(r["log"], r["scenario"])
    ev = evaluate(REP.genome_of(r["flat"]), r["scenario"], evals=60, seed=1)
    mean, std = ev.descriptors[0], ev.descriptor_std[0]
    assert np.all(np.abs(d - mean) <= 3.0 * std + 0.03), (d, mean, std)
    v = speed(r["log"], 0, 200)
    assert v > FLIES_OFF_MPS, f"the swarm did not fly off: mean speed {v:.2f} m/s in 0-200 s"
    problems = [m.text for _, _, m in r["gcs"].log if m.get_type() == "STATUSTEXT"
                and any(w in m.text for w in ("LOST", "vehicle left", "Failsafe"))]
    assert not problems, problems


def test_switching_primitive_in_flight_reorganises_the_swarm():
    """LHL (spreads into a wide connected web) switched to HLH (roams apart) in flight at
    400 s, the scenario's middle snapshot (the paper's transition study switches at 900 s):
    the web forms, every node takes the new primitive, the web breaks up, and the swarm keeps
    flying through the switch.

    Thresholds from the batch simulator's single runs of the same switch
    (bench/flight_test_calibration.py, docs/closed_loop.md). The first version compared
    150-200 s with 350-400 s after a switch at 200 s; LHL's web has not always formed by then,
    and it failed 8 % of correct runs. Without the switch, LHL would stay under BROKEN_MAX in
    about 1 % of runs: the test sees a switch that did not happen."""
    r = fly(10, "max", REP_PATH, SWITCH_FROM, seed=5, emitter=1, duration_s=SWITCH_END_S,
            switch_to=SWITCH_TO, switch_at_s=SWITCH_AT_S)
    # sent when the ground station heard 400 s: well before the window judged after it
    assert SWITCH_AT_S <= r["switched_at_s"] < SWITCH_AT_S + 50, r["switched_at_s"]
    log, scn, gcs = r["log"], r["scenario"], r["gcs"]
    web = network(log, scn, SWITCH_AT_S - 200, SWITCH_AT_S).max()
    after = network(log, scn, SWITCH_AT_S + 100, SWITCH_AT_S + 200).mean()
    assert web >= WEB_MIN, f"LHL never spread into a web: best network {web:.2f} in 200-400 s"
    new = f"primitive {REP.resolve(SWITCH_TO)} active"
    took = {m.get_srcSystem() for _, _, m in gcs.log if m.get_type() == "STATUSTEXT"
            and m.get_srcComponent() == 191 and m.text == new}
    assert took == set(range(1, 11)), f"nodes that took {SWITCH_TO}: {sorted(took)}"
    assert after <= BROKEN_MAX, f"the web did not break up after the switch: network {after:.2f}"
    v = speed(log, SWITCH_AT_S + 100, SWITCH_AT_S + 200)
    assert v > KEEPS_FLYING_MPS, f"the swarm stopped: mean speed {v:.2f} m/s"
    problems = [m.text for _, _, m in gcs.log if m.get_type() == "STATUSTEXT"
                and ("left OFFBOARD" in m.text or "Failsafe" in m.text)]
    assert not problems, problems


def test_lossy_slow_radio_and_a_dead_vehicle():
    """20 % loss and 200 ms latency on the swarm radio: every node still acknowledges the
    selection, the swarm flies, no node crashes; a vehicle killed in flight is dropped from the
    others' neighbour inputs. (The dead vehicle's radio dies with it, so its node goes quiet on
    the swarm; the nodes' process keeps running.) Free-running at 8x this test tripped the
    offboard-loss failsafe on a loaded host; in lockstep no vehicle may leave OFFBOARD."""
    n = 10
    with swarm(n, "max", "--repertoire", REP_PATH,
               sim_args=("--radio-loss", "0.2", "--radio-latency", "0.2", "--seed", "2")
               ) as (gcs, _):
        takeoff_all(gcs, n, timeout=90)
        sweep(gcs, n, 31010, REP.resolve(HHH_CELL), REP.repertoire_id, timeout=90,
              since=len(gcs.log))
        engage_all(gcs, n, timeout=90)
        gcs.wait(lambda: sum((getattr(gcs.latest.get((s, 1, "HEARTBEAT")), "custom_mode", 0)
                              >> 16) & 0xFF == 6 for s in range(1, n + 1)) == n, 60,
                 "all vehicles in OFFBOARD")

        def heard(since: int) -> dict[int, int]:
            """Each node's latest NBRS (how many others it hears) in the log from ``since``."""
            latest = {}
            for _, _, m in gcs.log[since:]:
                if m.get_type() == "NAMED_VALUE_INT" and m.get_srcComponent() == 191 \
                        and m.name.split("\x00", 1)[0] == "NBRS":
                    latest[m.get_srcSystem()] = m.value
            return latest

        since = len(gcs.log)
        gcs.wait(lambda: all(heard(since).get(s) == n - 1 for s in range(1, n + 1)), 30,
                 "every node hears all")
        p0 = {s: gcs.latest[(s, 1, "GLOBAL_POSITION_INT")] for s in range(1, n + 1)}
        for _ in range(10):  # the kill may be lost on the radio: repeat it
            gcs.command_vehicle(3, M.MAV_CMD_INJECT_FAILURE, M.FAILURE_UNIT_SYSTEM_MOTOR,
                                M.FAILURE_TYPE_OFF, 0)
            gcs.poll(0.2)
        mark = len(gcs.log)

        def dropped() -> bool:
            latest = heard(mark)
            return all(latest.get(s) == n - 2 for s in range(1, n + 1) if s != 3)

        gcs.wait(dropped, 60, "the dead vehicle dropped by every other node")
        # who is alive is judged on what comes after the drop, over 10 s of simulated time
        # (10 node heartbeats at 1 Hz each, a 1e-7 chance to lose all ten at 20 % loss). The
        # last 2000 messages, as judged before, reached back before the kill whenever the
        # drop was seen in under ~2000 messages (on a loaded host: 639 in one failed run), and
        # then held vehicle 3's node's last heartbeats.
        after, others = len(gcs.log), [s for s in range(1, n + 1) if s != 3]

        def sim_ms() -> int:
            return min(gcs.latest[(s, 1, "GLOBAL_POSITION_INT")].time_boot_ms for s in others)

        t_drop = sim_ms()
        gcs.poll(3.0)
        moved = [s for s in others
                 if abs(gcs.latest[(s, 1, "GLOBAL_POSITION_INT")].lat - p0[s].lat) > 50]
        assert len(moved) >= n - 3  # the swarm flies on
        gcs.wait(lambda: sim_ms() >= t_drop + 10_000, 60, "10 s of simulated time after the drop")
        alive = {m.get_srcSystem() for _, _, m in gcs.log[after:]
                 if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191}
        assert alive == set(others)
        assert gcs.processes["onboard"].poll() is None  # no node crashed the process
        assert gcs.processes["sim"].poll() is None
        problems = [m.text for _, _, m in gcs.log if m.get_type() == "STATUSTEXT"
                    and ("left OFFBOARD" in m.text or "Failsafe" in m.text)]
        assert not problems, problems
