"""Helpers for the ground-station tests: a fake onboard responder (the simulator subprocess is
:class:`support.SimProcess`).

:class:`FakeOnboard` honours exactly the docs/design.md onboard contract (compid 191, HEARTBEAT
MAV_TYPE_ONBOARD_CONTROLLER with custom_mode = active flat cell or 0xFFFFFFFF, MAV_CMD_USER_1
select -> ACCEPTED / DENIED for an unknown cell or another repertoire id, MAV_CMD_USER_2 engage ->
ACCEPTED / DENIED without a primitive, DEBUG_VECT "EMIT" predictions), plus knobs to misbehave:
drop the first commands (to exercise retries) or stay silent. It lets the tests check the GCS's
ack sweep without depending on the real onboard node's flight logic. The module's own test checks
the fake against the contract.
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

from pymavlink.dialects.v20 import common as M

from mfbase.mavlink import Encoder

NO_PRIMITIVE = 0xFFFFFFFF
SELECT, ENGAGE = M.MAV_CMD_USER_1, M.MAV_CMD_USER_2  # DESIGN "MAVLink contract"
ONBOARD = M.MAV_COMP_ID_ONBOARD_COMPUTER  # 191


class _NodeProto(asyncio.DatagramProtocol):
    def __init__(self, node: _FakeNode) -> None:
        self.node = node

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.node.received(data, addr)


class _FakeNode:
    def __init__(self, owner: FakeOnboard, sysid: int) -> None:
        self.owner = owner
        self.sysid = sysid
        self.enc = Encoder(sysid, ONBOARD)
        self.mav = M.MAVLink(None, sysid, ONBOARD)  # the parser
        self.mav.robust_parsing = True
        self.transport: Any = None
        self.active = NO_PRIMITIVE
        self.engaged = False
        self.seen = 0

    def send(self, msg: Any, addr: Any) -> None:
        self.transport.sendto(self.enc.pack(msg), addr)

    def received(self, data: bytes, addr: Any) -> None:
        try:
            msgs = self.mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001
            return
        for m in msgs:
            if m.get_type() != "COMMAND_LONG" or m.command not in (SELECT, ENGAGE):
                continue
            if m.target_system not in (0, self.sysid) or m.target_component not in (0, ONBOARD):
                continue
            self.seen += 1
            o = self.owner
            o.log.append((self.sysid, m.command, m.param1, m.param2, m.confirmation))
            if self.sysid in o.silent or self.seen <= o.drop_first:
                continue
            if m.command == SELECT:
                ok = int(m.param2) == o.repertoire_id and int(m.param1) in o.cells
                if ok:
                    self.active = int(m.param1)
                result = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED
            else:
                on = m.param1 >= 0.5
                ok = not on or self.active != NO_PRIMITIVE
                if ok:
                    self.engaged = on
                result = M.MAV_RESULT_ACCEPTED if ok else M.MAV_RESULT_DENIED
            self.send(M.MAVLink_command_ack_message(m.command, result, 0, 0,
                                                    m.get_srcSystem(), m.get_srcComponent()),
                      addr)

    def tick(self) -> None:
        o = self.owner
        hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID,
                                         M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.active,
                                         M.MAV_STATE_ACTIVE if self.engaged
                                         else M.MAV_STATE_STANDBY, 3)
        self.send(hb, o.swarm)
        self.send(hb, ("127.0.0.1", o.base + self.sysid))
        if o.emit is not None:
            east, north = o.emit
            self.send(M.MAVLink_debug_vect_message(b"EMIT", int(time.time() * 1e6), north,
                                                   east, 0.0), o.swarm)


class FakeOnboard:
    """Fake onboard nodes for sysids 1..n of a simulator at port ``base``.

    Args:
        repertoire_id: the id it accepts.
        cells: flat cell indices it knows.
        drop_first: ignore this many commands per node before answering (retries test).
        silent: sysids that never answer.
        emit: (east, north) [m] emitter prediction every node reports, or None.
    """

    def __init__(self, n: int, base: int, repertoire_id: int, cells: set[int],
                 drop_first: int = 0, silent: set[int] | None = None,
                 emit: tuple[float, float] | None = (500.0, 500.0)) -> None:
        self.base = base
        self.swarm = ("127.0.0.1", base)
        self.repertoire_id = repertoire_id
        self.cells = cells
        self.drop_first = drop_first
        self.silent = silent or set()
        self.emit = emit
        self.nodes = [_FakeNode(self, s) for s in range(1, n + 1)]
        self.log: list[tuple] = []
        self._task: asyncio.Task | None = None

    async def start(self) -> FakeOnboard:
        loop = asyncio.get_running_loop()
        for node in self.nodes:
            tr, _ = await loop.create_datagram_endpoint(lambda node=node: _NodeProto(node),
                                                        local_addr=("127.0.0.1", 0))
            node.transport = tr
            node.tick()
        self._task = asyncio.create_task(self._run())
        return self

    async def _run(self) -> None:
        while True:
            await asyncio.sleep(0.5)
            for node in self.nodes:
                node.tick()

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            try:
                await self._task
            except asyncio.CancelledError:
                pass
        for node in self.nodes:
            if node.transport is not None:
                node.transport.close()


async def test_fake_onboard_honours_the_contract() -> None:
    """Select with the right id/cell -> ACCEPTED, else DENIED; engage needs a primitive;
    heartbeats carry the active cell (via the swarm port, where a GCS would listen)."""
    loop = asyncio.get_running_loop()
    got: list[Any] = []
    parser = M.MAVLink(None, 255, 190)

    class Radio(asyncio.DatagramProtocol):
        def datagram_received(self, data: bytes, addr: Any) -> None:
            got.extend(parser.parse_buffer(data) or [])

    radio, _ = await loop.create_datagram_endpoint(Radio, local_addr=("127.0.0.1", 0))
    base = radio.get_extra_info("sockname")[1]
    fake = await FakeOnboard(1, base, 0x123456, {42}).start()
    node = fake.nodes[0]
    gcs = M.MAVLink(None, 255, 190)

    def cmd(command: int, p1: float, p2: float = 0.0) -> None:
        node.received(M.MAVLink_command_long_message(1, ONBOARD, command, 0, p1, p2, 0, 0, 0, 0, 0)
                      .pack(gcs), ("127.0.0.1", base))

    cmd(ENGAGE, 1)  # engage before select: denied
    cmd(SELECT, 42, 0x654321)  # wrong repertoire
    cmd(SELECT, 43, 0x123456)  # unknown cell
    cmd(SELECT, 42, 0x123456)  # ok
    cmd(ENGAGE, 1)
    await asyncio.sleep(0.2)
    await fake.stop()
    radio.close()
    acks = [(m.command, m.result) for m in got if m.get_type() == "COMMAND_ACK"]
    assert acks == [(ENGAGE, M.MAV_RESULT_DENIED), (SELECT, M.MAV_RESULT_DENIED),
                    (SELECT, M.MAV_RESULT_DENIED), (SELECT, M.MAV_RESULT_ACCEPTED),
                    (ENGAGE, M.MAV_RESULT_ACCEPTED)]
    assert node.active == 42 and node.engaged
    hb = [m for m in got if m.get_type() == "HEARTBEAT"]
    assert hb and hb[0].type == M.MAV_TYPE_ONBOARD_CONTROLLER and hb[0].custom_mode == NO_PRIMITIVE
