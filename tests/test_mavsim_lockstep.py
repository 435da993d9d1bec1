"""mfswarm sim --lockstep (docs/mavsim.md) with scripted participants
(:class:`support.Participant`): time is held until a participant joins, one physics step per
answer, dropped on silence and taken back, answers ahead of time; its flags are checked.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as M
from support import Link, Participant, SimProcess, sim_refuses  # tests/ on sys.path


@pytest.mark.timeout(90)
def test_lockstep_waits_for_its_participant_drops_it_and_takes_it_back(tmp_path: Path) -> None:
    """--lockstep with a scripted participant: time is held at 0 until it joins (the ground
    station meanwhile gets each vehicle's telemetry of t = 0 once a second); each step is
    one physics tick, taken only after its answer, and what it sends before answering is acted
    on (and answered) before the next tick; held answers hold the simulation; a participant
    silent for --lockstep-timeout is dropped with a STATUSTEXT and the simulation goes on;
    answering a tick brings it back; SYSTEM_TIME 0 leaves; the exit summary lists who left."""
    gcs = Link()
    # --speed 10 caps the rate once no one holds it back (the GCS socket must keep up)
    with SimProcess("--lockstep", "--lockstep-participants", "1", "--speed", "10",
                    "--lockstep-timeout", "2", "--rate", "ATTITUDE=0", vehicles=2,
                    gcs_port=gcs.port, stats=tmp_path / "s.json") as sim:
        # held at 0 until it joins: the ground station sees the vehicles (t = 0, once a second)
        waiting = [m for m in gcs.pump(1.2) if m.get_type() == "GLOBAL_POSITION_INT"]
        assert {m.get_srcSystem() for m in waiting} == {1, 2}, waiting
        assert {m.time_boot_ms for m in waiting} == {0}
        p = Participant(1, sim.port(1))
        tick = p.join()
        assert tick.time_boot_ms == 0 and tick.get_srcSystem() == 1
        for k in range(1, 21):
            tick = p.tick()
            assert tick.time_boot_ms == 50 * k  # one 20 Hz physics step per answer
            if k == 5:  # sent before the answer: handled, and answered, before the next tick
                p.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                      1, 0, 0, 0, 0, 0, 0), p.vehicle)
                p.done(tick)
                m = p.wait(lambda m: m.get_type() in ("COMMAND_ACK", "SYSTEM_TIME"))
                assert m.get_type() == "COMMAND_ACK" and m.result == M.MAV_RESULT_ACCEPTED
                continue
            p.done(tick)
        # held: the same tick again (resent), and no telemetry from beyond it
        tick = p.tick()
        held = p.pump(0.8) + gcs.pump(0.1)
        assert {m.time_boot_ms for m in held if m.get_type() == "SYSTEM_TIME"} <= {
            tick.time_boot_ms}
        assert all(m.time_boot_ms <= tick.time_boot_ms for m in held
                   if m.get_type() == "GLOBAL_POSITION_INT")
        p.done(tick)
        assert p.tick().time_boot_ms == tick.time_boot_ms + 50
        # silent for 2 s wall: dropped, said so, and the simulation goes on without it
        t_drop = p.log[-1].time_boot_ms
        gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and "Lockstep: 1/191 dropped" in m.text,
                 10)
        gcs.wait(lambda m: m.get_type() == "GLOBAL_POSITION_INT"
                 and m.time_boot_ms > t_drop + 5000, 10)
        # answering an (invitation) tick takes it back: the steps wait for it again
        p.pending.clear()
        p.pump(0.3)
        tick = p.tick(5)
        p.done(tick)
        first = p.tick()
        p.done(first)
        assert p.tick().time_boot_ms == first.time_boot_ms + 50
        p.send(M.MAVLink_system_time_message(0, 0), p.vehicle)  # leave
        gcs.wait(lambda m: m.get_type() == "STATUSTEXT" and "Lockstep: 1/191 left" in m.text, 10)
        err = sim.stop()
    st = json.loads((tmp_path / "s.json").read_text())
    left = st["lockstep"]["left"]
    assert [x["reason"] for x in left] == ["no answer for 2 s", "left"], left
    assert all(x["vehicle"] == 1 and x["participant"] == "1/191" for x in left)
    assert left[0]["at_s"] == pytest.approx(t_drop / 1000, abs=0.06)
    summary = json.loads(err.split("mfswarm sim: stopped: ")[1])  # the exit summary says it too
    assert summary["lockstep"]["left"] == left
    p.close()
    gcs.close()


def test_lockstep_flags_are_checked() -> None:
    for bad, word in ((["--speed", "max"], "--lockstep"),
                      (["--lockstep", "--lockstep-timeout", "0"], "--lockstep-timeout"),
                      (["--lockstep", "--autostart", "0.1"], "--autostart"),
                      (["--speed", "fast"], "--speed")):
        err = sim_refuses(*bad)
        assert word in err and "error" in err, err


@pytest.mark.timeout(60)
def test_lockstep_answer_ahead_skips_the_ticks_until_then() -> None:
    """A done may carry a later time than its tick ("nothing to do before then"): the
    simulator steps on without waiting for that participant and ticks it again at the first
    step at or after that time; a plain echo gets the very next step."""
    with SimProcess("--lockstep", "--lockstep-participants", "1", "--speed", "20",
                    "--rate", "ATTITUDE=0", vehicles=1) as sim:
        p = Participant(1, sim.port(1))
        tick = p.join()
        for _ in range(3):
            tick = p.tick()
            ahead = tick.time_boot_ms + 730  # not on a step: the next step at or after it
            p.send(M.MAVLink_system_time_message(tick.time_unix_usec + 730_000, ahead),
                   p.vehicle)
            nxt = p.tick()
            assert nxt.time_boot_ms == (ahead + 49) // 50 * 50, (tick.time_boot_ms, ahead, nxt)
            p.done(nxt)
            assert p.tick().time_boot_ms == nxt.time_boot_ms + 50
            steps = [m.time_boot_ms for m in p.log if m.get_type() == "LOCAL_POSITION_NED"]
            assert max(steps) > tick.time_boot_ms  # telemetry went on meanwhile
        sim.stop()
    p.close()
