"""Issue 15 point 1: the onboard node flies primitives on ArduPilot Copter vehicles.

Real processes (``mfswarm sim --autopilot ardupilot`` + ``mfswarm onboard --sim N``): the node
tells the autopilot from its HEARTBEAT and flies GUIDED (not OFFBOARD) with the same primitive and
safety rules: a mixed PX4 + ArduPilot fleet flies one primitive, a pilot taking over (LOITER)
disengages the node, and a lockstep autostart flies GUIDED. The closed-loop flight of a mixed
fleet of both autopilots (descriptors inside the batch simulator's spread, 10/10
acknowledgements) is
tests/test_closed_loop.py::test_primitive_flies_as_the_batch_simulator_predicts. The flights run
in lockstep (sim.flighttest's default) so that they do not depend on the machine's load.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from mfbase.autopilots import ARDUPILOT, PX4
from onboard.repfile import read_flight_repertoire
from sim.flighttest import (
    HHH_CELL,
    ONBOARD,
    SELECT,
    autopilot_of,
    engage_all,
    in_companion_mode,
    mfswarm,
    stop,
    swarm,
    sweep,
    takeoff_all,
)

REP_PATH = str(Path(__file__).resolve().parents[1] / "repertoires/frontiers2020-published.npz")
REP = read_flight_repertoire(REP_PATH)
PROBLEMS = ("LOST", "vehicle left", "Failsafe", "refuses")

pytestmark = pytest.mark.timeout(400)


def test_mixed_fleet_flies_and_a_pilot_takes_over_an_arducopter() -> None:
    """Four vehicles, PX4 and ArduPilot alternating: the same sweeps arm, take off, select and
    engage all four (4/4 acknowledgements), PX4 flies OFFBOARD and ArduPilot GUIDED; a pilot
    switching ArduPilot vehicle 2 to LOITER disengages its node ('vehicle left GUIDED') and
    the vehicle holds, while the others fly on."""
    n = 4
    with swarm(n, 8.0, "--repertoire", REP_PATH,
               sim_args=("--autopilot", "px4,ardupilot", "--seed", "1")) as (gcs, _):
        takeoff_all(gcs, n)
        assert [autopilot_of(gcs, s) for s in range(1, n + 1)] == [PX4, ARDUPILOT] * 2
        sweep(gcs, n, SELECT, REP.resolve(HHH_CELL), REP.repertoire_id, since=len(gcs.log))
        engage_all(gcs, n)
        gcs.wait(lambda: all(in_companion_mode(gcs, s) for s in range(1, n + 1)), 30,
                 "every vehicle in its companion mode")
        assert [mavutil.mode_string_v10(gcs.latest[(s, 1, "HEARTBEAT")])
                for s in range(1, n + 1)] == ["OFFBOARD", "GUIDED"] * 2
        gcs.poll(2.0)
        since = len(gcs.log)
        for _ in range(5):  # the pilot's mode switch, through the node's routing
            gcs.command_vehicle(2, M.MAV_CMD_DO_SET_MODE, *ARDUPILOT.set_mode_params("LOITER"))
            gcs.poll(0.3)
            if mavutil.mode_string_v10(gcs.latest[(2, 1, "HEARTBEAT")]) == "LOITER":
                break
        gcs.wait(lambda: any(m.get_type() == "STATUSTEXT" and m.get_srcSystem() == 2
                             and m.get_srcComponent() == ONBOARD
                             and m.text == "vehicle left GUIDED: disengaged"
                             for _, _, m in gcs.log[since:]), 30, "node 2 disengaged")
        gcs.poll(3.0)
        assert mavutil.mode_string_v10(gcs.latest[(2, 1, "HEARTBEAT")]) == "LOITER"
        assert all(in_companion_mode(gcs, s) for s in (1, 3, 4))
        others = [m.text for _, _, m in gcs.log[since:] if m.get_type() == "STATUSTEXT"
                  and m.get_srcSystem() != 2 and any(w in m.text for w in PROBLEMS)]
        assert not others, others


@pytest.mark.timeout(240)
def test_lockstep_ardupilot_autostart_and_engage() -> None:
    """``sim --lockstep --autostart 20 --autopilot ardupilot`` + ``onboard --lockstep
    --primitive X --engage``: the autostart puts each vehicle in GUIDED before arming, the nodes
    engage on their own clock and the vehicles fly GUIDED on simulated time."""
    from sim.flighttest import Gcs, free_port
    from sim.simprocess import SimProcess

    n = 3
    gport = free_port()
    sim = SimProcess("--lockstep", "--autostart", "20", "--autopilot", "ardupilot",
                     "--duration", "200", "--speed", "max", vehicles=n, gcs_port=gport).start()
    base = sim.base
    gcs = nodes = None
    try:
        gcs = Gcs(gport, base)
        nodes = mfswarm("onboard", "--sim", str(n), "--port-base", str(base), "--lockstep",
                        "--repertoire", REP_PATH, "--primitive", HHH_CELL, "--engage")
        end = time.time() + 150
        while time.time() < end and sim.returncode is None:
            gcs.poll(0.2)
        assert sim.returncode is not None, "the 200 s lockstep flight did not end in 150 wall s"
        hb = {s: gcs.latest.get((s, 1, "HEARTBEAT")) for s in range(1, n + 1)}
        assert all(mavutil.mode_string_v10(h) == "GUIDED" for h in hb.values()), hb
        gpi = [m for _, _, m in gcs.log if m.get_type() == "GLOBAL_POSITION_INT"]
        assert gpi and gpi[-1].time_boot_ms >= 199_000  # simulated time ran to the end
        moved = {m.get_srcSystem() for m in gpi if m.time_boot_ms > 100_000
                 and abs(m.relative_alt - 20_000) < 2_000 and (m.vx ** 2 + m.vy ** 2) > 50 ** 2}
        assert moved == set(range(1, n + 1))  # flying the primitive at its altitude
    finally:
        if nodes is not None:
            stop(nodes)
        sim.stop()
        if gcs is not None:
            gcs.close()
