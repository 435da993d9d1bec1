"""Issue 16 item 14: serial links work on a fresh install (pyserial is a dependency), tested
through a pseudo-terminal pair: the onboard node's autopilot link and the ground station's link.

The test side of the pty plays the autopilot (or the vehicle behind a telemetry radio). A
serial stream has no packet boundaries, so frames are written split and glued.
"""

from __future__ import annotations

import asyncio
import os
import select
import time
from collections.abc import Callable

import pytest
from pymavlink.dialects.v20 import common as M

pytestmark = pytest.mark.skipif(not hasattr(os, "openpty"), reason="needs a POSIX pty")


class Pty:
    """A pty pair: ``path`` is the serial device the link opens, ``master`` the far end."""

    def __init__(self) -> None:
        self.master, self._slave = os.openpty()
        self.path = os.ttyname(self._slave)
        self.parser = M.MAVLink(None, 0, 0)
        self.parser.robust_parsing = True

    def write(self, data: bytes) -> None:
        os.write(self.master, data)

    def read_messages(self, seconds: float = 0.1) -> list[M.MAVLink_message]:
        out = []
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            r, _, _ = select.select([self.master], [], [], left)
            if not r:
                break
            out += [m for m in self.parser.parse_buffer(os.read(self.master, 4096)) or []
                    if m.get_type() != "BAD_DATA"]
        return out

    def close(self) -> None:
        os.close(self.master)
        os.close(self._slave)


async def until(cond: Callable[[], bool], what: str, timeout: float = 20.0) -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.02)


def heartbeat(sysid: int = 1, compid: int = 1) -> bytes:
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0,
                                       M.MAV_STATE_STANDBY, 3).pack(M.MAVLink(None, sysid, compid))


def test_pyserial_is_installed() -> None:
    import serial  # noqa: F401 - the dependency itself (pyproject.toml)


async def test_onboard_serial_link_through_a_pty() -> None:
    from mfbase.mavlink import make_link

    pty = Pty()
    got: list[M.MAVLink_message] = []
    link = make_link(f"serial:{pty.path}:921600", lambda m, raw: got.append(m), "autopilot")
    await link.open()
    try:
        hb = heartbeat()
        pty.write(hb[:7])  # split ...
        await asyncio.sleep(0.05)
        pty.write(hb[7:] + b"\x00junk" + hb)  # ... and glued to junk and a second frame
        await until(lambda: len(got) == 2, "two heartbeats over the pty")
        assert all(m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1 for m in got)
        cmd = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0,
                                             0, 0, 0, 0).pack(M.MAVLink(None, 1, 191))
        link.send(cmd)
        back = pty.read_messages(2.0)
        assert [m.get_type() for m in back] == ["COMMAND_LONG"] and back[0].param1 == 1
        assert link.stats.handler_errors == 0 and link.stats.send_errors == 0
    finally:
        link.close()
        pty.close()


async def test_onboard_node_talks_to_an_autopilot_over_serial() -> None:
    """``mfswarm onboard --autopilot serial:DEVICE:BAUD``: the node learns its sysid from the
    autopilot's heartbeat on the serial line and answers with its own (compid 191)."""
    from mfbase.scenario import Scenario
    from onboard.node import NodeConfig, OnboardNode
    from onboard.repfile import read_flight_repertoire
    from repertoires.published import SHIPPED_NPZ

    rep = read_flight_repertoire(SHIPPED_NPZ)
    scn = Scenario.from_yaml(rep.scenario_yaml)
    pty = Pty()
    from sim.flighttest import free_port

    node = OnboardNode(scn, rep, f"serial:{pty.path}:57600", f"udpout:127.0.0.1:{free_port()}",
                       NodeConfig(sysid=None, speed=1.0, seed=0))
    await node.start()
    try:
        seen: list[M.MAVLink_message] = []

        def poll() -> bool:
            pty.write(heartbeat(sysid=4))
            seen.extend(pty.read_messages(0.05))
            return any(m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 191 for m in seen)

        await until(poll, "the node's heartbeat on the serial line")
        assert node.sysid == 4 and node.status.autopilot_ok
        assert {m.get_srcSystem() for m in seen if m.get_srcComponent() == 191} == {4}
    finally:
        await node.stop()
        pty.close()


async def test_ground_station_link_through_a_pty() -> None:
    from gcs.link import MavLink, parse_url

    pty = Pty()
    got: list[M.MAVLink_message] = []
    link = MavLink(parse_url(f"serial:{pty.path}:57600"), lambda m, frame, addr: got.append(m))
    await link.open()
    try:
        hb = heartbeat(sysid=2)
        pty.write(hb[:3])
        await asyncio.sleep(0.05)
        pty.write(hb[3:])
        await until(lambda: len(got) == 1, "a heartbeat over the pty")
        assert got[0].get_srcSystem() == 2
        assert link.send(M.MAVLink_command_long_message(2, 1, M.MAV_CMD_NAV_LAND, 0,
                                                        *[0.0] * 7), 2) == 1
        back = pty.read_messages(2.0)
        assert [m.get_type() for m in back] == ["COMMAND_LONG"] and back[0].get_srcSystem() == 255
    finally:
        link.close()
        pty.close()
