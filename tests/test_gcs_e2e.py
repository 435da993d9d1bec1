"""End to end: ``mfswarm demo`` in tmux, driven with keys, read off the screen.

Takes off, picks a primitive with the intent query, engages, and reads every vehicle's
acknowledgement and OFFBOARD mode in the fleet table; quitting stops every process the demo
started. The demo runs in lockstep (``--lockstep --speed 4``: a cap, so that the terminal UI
keeps up on a loaded host); the one flight test left free-running is the README tour
(tests/test_readme_tour.py).
"""

from __future__ import annotations

import re
import shutil
import socket
import subprocess
import time
from pathlib import Path

import pytest
from support import (  # tests/ is on sys.path (rootdir)
    children_alive,
    demo_in_tmux,
    end_demo_session,
    headless_demo,
    rows,
    screen,
    status_lines,
    tmux,
    wait_children_gone,
    wait_screen,
)

pytestmark = [pytest.mark.timeout(150),
              pytest.mark.skipif(shutil.which("tmux") is None, reason="needs tmux")]


def _hovering(row: str) -> bool:
    """A fleet-table row of a vehicle that has finished its 10 m take-off and holds."""
    m = re.search(r" HOLD\s+ARM\s+\d+%\s+(-?\d+\.\d)", row)
    return m is not None and float(m.group(1)) >= 9.5


def engage_until_acked(session: str, n: int) -> str:
    """Press E until all ``n`` vehicles acknowledge, as an operator would: the node learns that
    the take-off is over from EXTENDED_SYS_STATE (1 Hz of simulated time, sent in the same step
    as the HEARTBEAT that shows HOLD), so a refusal ("not airborne") is rare; one that persists
    over 4 presses fails the test."""
    def acked(t: str) -> bool:
        return sum("ENG ok" in r for r in rows(t)) == n

    def denied(t: str) -> bool:  # a sweep that is over with a refusal (nothing pending)
        rs = rows(t)
        return any("ENG DENY" in r for r in rs) and not any("ENG .." in r for r in rs)

    text = ""
    for _attempt in range(4):
        tmux("send-keys", "-t", session, "E")
        # the new sweep replaces the previous one's DENY cells (pending, then ok or DENY)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and denied(text := screen(session)) \
                and not acked(text):
            time.sleep(0.2)
        deadline = time.monotonic() + 15
        while time.monotonic() < deadline:
            text = screen(session)
            if acked(text):
                return text
            if denied(text):
                break
            time.sleep(0.3)
        time.sleep(1.0)
    raise AssertionError(f"timed out waiting for engage acks; screen:\n{text}")


def test_demo_in_tmux_take_off_pick_engage(tmp_path: Path) -> None:
    n = 4
    session, base = demo_in_tmux("gcs-e2e", tmp_path, "--vehicles", str(n), "--lockstep",
                                 "--speed", "4")
    try:
        wait_screen(session, lambda t: len(rows(t)) == n and "OK 4" in t, 40, "4 vehicles")
        # the onboard nodes are up (prim 'none', not '-'): in lockstep simulated time starts
        # only once they have joined, and a take-off before that waits for them
        wait_screen(session, lambda t: sum(" none " in r for r in rows(t)) == n, 60,
                    "every onboard node")
        tmux("send-keys", "-t", session, "T")
        text = wait_screen(session, lambda t: sum("TKO ok" in r for r in rows(t)) == n, 30,
                           "take-off acks")
        # pick a primitive with the intent query, then fly it
        # each key waits for the screen it is meant for (a key sent while the previous one's
        # screen is still being built goes to the old screen and is lost on a busy host)
        tmux("send-keys", "-t", session, "3")
        wait_screen(session, lambda t: re.search(r"cell \d+,\d+,\d+", t) is not None, 15,
                    "the repertoire view")
        tmux("send-keys", "-t", session, "/")
        wait_screen(session, lambda t: "Query, e.g." in t, 15, "the query screen")
        tmux("send-keys", "-t", session, "-l", "network >= 0.7, most exploration")
        tmux("send-keys", "-t", session, "Enter")
        text = wait_screen(session, lambda t: re.search(r" 1\. \d+,\d+,\d+", t) is not None,
                           10, "query results")
        best = re.search(r" 1\. (\d+,\d+,\d+)", text).group(1)
        tmux("send-keys", "-t", session, "Enter")  # choose the best match
        # the cursor's details once they show that cell (a capture between the query screen
        # closing and the cursor moving still shows the previous cell's)
        text = wait_screen(session, lambda t: "best match" not in t and f"cell {best}" in t
                           and re.search(r"flat (\d+)", t) is not None, 10, "the chosen cell")
        m = re.search(r"flat (\d+)", text)
        assert m, text
        flat = m.group(1)
        lab = re.search(r"label (\S+)", text)
        shown = lab.group(1) if lab and lab.group(1) != "-" else flat  # the table's prim column
        tmux("send-keys", "-t", session, "Enter")  # fly it
        wait_screen(session, lambda t: "select primitive" in t, 15, "the select sweep")
        tmux("send-keys", "-t", session, "1")
        text = wait_screen(session, lambda t: sum("SEL ok" in r for r in rows(t)) == n, 30,
                           "select acks")
        wait_screen(session, lambda t: sum(f" {shown[:6]} " in r for r in rows(t)) == n, 15,
                    "onboard heartbeats with the primitive")
        # engage once every take-off has finished: a node refuses to engage a vehicle that is
        # still climbing ("engage refused: not airborne", ENG DENY), as it should
        wait_screen(session, lambda t: sum(_hovering(r) for r in rows(t)) == n, 60,
                    "every take-off finished (HOLD at 10 m)")
        text = engage_until_acked(session, n)
        text = wait_screen(session, lambda t: sum(" OFFBRD " in r for r in rows(t)) == n, 20,
                           "every vehicle flying OFFBOARD")
        assert children_alive(base), "the demo's children should be running"
        tmux("send-keys", "-t", session, "q")  # vehicles are armed: it asks first
        wait_screen(session, lambda t: "ARMED: quit" in t, 10, "quit confirmation")
        tmux("send-keys", "-t", session, "y")
        text = wait_screen(session, lambda t: "DEMO-EXITED" in t, 20, "demo exit")
        assert "DEMO-EXITED 0" in text, text
        assert not wait_children_gone(base), children_alive(base)
        assert list(tmp_path.glob("demo-*.tlog")) and list(tmp_path.glob("demo-*.audit.jsonl"))
    finally:
        end_demo_session(session, base)


def demo_pids(base: int) -> list[int]:
    """The TUI demo process itself (not its children) started with ``--port-base base``."""
    out = subprocess.run(["ps", "-eww", "-o", "pid,args"], capture_output=True, text=True).stdout
    return [int(line.split()[0]) for line in out.splitlines()
            if f"--port-base {base}" in line and "-m mfswarm_cli demo " in line
            and "python" in line.split()[1]]


def test_demo_in_tmux_ends_with_its_terminal(tmp_path: Path) -> None:
    """The terminal goes away under a running TUI demo (tmux kill-session: SIGHUP): the demo
    stops its simulator and nodes and exits; nothing is left behind."""
    session, base = demo_in_tmux("gcs-hup", tmp_path, "--vehicles", "2", "--speed", "2",
                                 exec_demo=True)
    try:
        wait_screen(session, lambda t: len(rows(t)) == 2 and "OK 2" in t, 60, "2 vehicles")
        assert children_alive(base) and demo_pids(base)
    finally:
        tmux("kill-session", "-t", session)
    deadline = time.monotonic() + 20
    while (children_alive(base) or demo_pids(base)) and time.monotonic() < deadline:
        time.sleep(0.2)
    left = children_alive(base) + [str(p) for p in demo_pids(base)]
    for line in left:
        subprocess.run(["kill", "-9", line.split()[0]], check=False)
    assert not left, f"left behind after the terminal closed: {left}"
    assert list(tmp_path.glob("demo-*.tlog")), "the telemetry log is written"


def _answers_another_gcs(sock: socket.socket) -> set[int]:
    """Vehicles that send ``sock`` a HEARTBEAT and answer its PARAM_REQUEST_READ there."""
    from pymavlink.dialects.v20 import common as M

    mav = M.MAVLink(None, srcSystem=254, srcComponent=190)
    answered: set[int] = set()
    deadline = time.monotonic() + 20
    while len(answered) < 2 and time.monotonic() < deadline:
        try:
            data, addr = sock.recvfrom(65535)
        except TimeoutError:
            continue
        for m in mav.parse_buffer(data) or []:
            if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1:
                sock.sendto(M.MAVLink_param_request_read_message(
                    m.get_srcSystem(), 1, b"MPC_XY_VEL_MAX", -1).pack(mav), addr)
            elif m.get_type() == "PARAM_VALUE" and m.param_id == "MPC_XY_VEL_MAX":
                answered.add(m.get_srcSystem())
    return answered


def test_demo_headless_without_onboard_stops_its_children_on_ctrl_c(tmp_path: Path) -> None:
    """``--headless --no-onboard``: says that only the simulator runs, prints status lines,
    sends the vehicles' telemetry to a second ground station (``--also-gcs``) that can talk to
    them too, and SIGINT stops the simulator it started."""
    other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    other.bind(("127.0.0.1", 0))
    other.settimeout(0.5)
    with headless_demo(tmp_path, "--no-onboard", "--vehicles", "2", "--speed", "4",
                       "--also-gcs", f"udp:127.0.0.1:{other.getsockname()[1]}") as (proc, base):
        try:
            lines = status_lines(proc, lambda line: "vehicles 2 " in line, 40)
            assert any("onboard nodes: NO" in x for x in lines), lines
            assert any("simulator only (--no-onboard)" in x for x in lines), lines
            assert any("vehicles 2 " in x for x in lines), lines
            assert children_alive(base)
            assert _answers_another_gcs(other) == {1, 2}
        finally:
            other.close()


def test_demo_headless_lockstep_nodes_are_the_participants(tmp_path: Path) -> None:
    """``--headless --lockstep --speed max``: the simulator runs in lockstep with the onboard
    nodes as its participants (one per vehicle; the ground station is not one), the status
    lines see every vehicle and its node, and the simulator's exit summary after Ctrl-C shows
    no participant dropped for silence."""
    import json

    n = 3
    with headless_demo(tmp_path, "--lockstep", "--speed", "max", "--vehicles", str(n)) as (
            proc, base):
        lines = status_lines(proc, lambda line: f"vehicles {n} " in line
                             and f"onboard {n} " in line, 60)
        assert any("speed max, lockstep); onboard nodes: yes" in x for x in lines), lines
        assert any(f"vehicles {n} " in x and f"onboard {n} " in x for x in lines), lines
        assert children_alive(base)
    sim_log = next(tmp_path.glob("demo-*.sim.log")).read_text()
    assert f"lockstep: started with {n} participants" in sim_log, sim_log
    summary = json.loads(sim_log.split("mfswarm sim: stopped: ")[1].splitlines()[0])
    # the demo stops both at once: a node's leave may or may not reach the simulator before
    # it exits, but none was dropped for silence
    left = summary["lockstep"]["left"]
    assert all(x["reason"] == "left" for x in left) and summary["sim_time_s"] > 0, summary
