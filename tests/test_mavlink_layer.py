"""mfbase.mavlink, the one MAVLink layer: what its users rely on beyond the simulator, node and
ground-station tests (stream framing, the decode filter, the frame cache, per-vehicle reply
addressing, error messages naming the flag, multicast membership)."""

from __future__ import annotations

import asyncio
import socket
import time

import pytest
from pymavlink.dialects.v20 import common as M

from mfbase.errors import MfswarmError
from mfbase.mavlink import (
    DatagramSocket,
    Encoder,
    FrameDecoder,
    LinkStats,
    frame_ids,
    make_link,
    multicast_socket,
)
from sim.flighttest import free_port


def heartbeat(sysid: int, compid: int = 1, seq: int = 0) -> bytes:
    enc = Encoder(sysid, compid)
    enc.mav.seq = seq
    return enc.pack(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0,
                                                M.MAV_STATE_STANDBY, 3))


def status_text(sysid: int) -> bytes:
    return Encoder(sysid, 1).pack(M.MAVLink_statustext_message(M.MAV_SEVERITY_INFO, b"hello"))


def test_stream_mode_completes_frames_split_anywhere() -> None:
    """A serial stream cut at every possible byte: each frame is decoded exactly once, nothing
    counted as garbage; a datagram decoder counts the cut frame's bytes as garbage instead."""
    data = heartbeat(3) + status_text(3) + heartbeat(4, seq=7)
    for cut in range(1, len(data)):
        dec = FrameDecoder(stream=True)
        got = dec.decode(data[:cut]) + dec.decode(data[cut:])
        assert [(m.get_type(), m.get_srcSystem()) for m, _ in got] == [
            ("HEARTBEAT", 3), ("STATUSTEXT", 3), ("HEARTBEAT", 4)], cut
        assert dec.stats.garbage_bytes == 0 and dec.stats.packets == 3
    dgram = FrameDecoder()
    assert dgram.decode(data[:-3]) and dgram.stats.garbage_bytes > 0


def test_decode_filter_keeps_or_drops_the_other_frames() -> None:
    data = heartbeat(2) + status_text(2)
    hb = frozenset({M.MAVLINK_MSG_ID_HEARTBEAT})
    kept = FrameDecoder(decode_ids=hb, keep_skipped=True).decode(data)
    assert [m.get_type() if m is not None else None for m, _ in kept] == ["HEARTBEAT", None]
    assert frame_ids(kept[1][1]) == (2, 1, 0, M.MAVLINK_MSG_ID_STATUSTEXT)
    drop = FrameDecoder(decode_ids=hb)
    assert [m.get_type() for m, _ in drop.decode(data)] == ["HEARTBEAT"]
    assert drop.stats.skipped == 1 and drop.stats.garbage_bytes == 0


def test_frame_ids_reads_mavlink_1_headers_too() -> None:
    from pymavlink.dialects.v10 import common as M1

    frame = M1.MAVLink_heartbeat_message(2, 12, 0, 0, 4, 3).pack(M1.MAVLink(None, 9, 42))
    assert frame_ids(frame) == (9, 42, 0, M.MAVLINK_MSG_ID_HEARTBEAT)
    [(msg, _)] = FrameDecoder().decode(frame)
    assert msg.get_srcSystem() == 9


def test_frame_cache_decodes_once_and_counts_every_reader() -> None:
    cache: dict = {}
    a, b = FrameDecoder(cache=cache), FrameDecoder(cache=cache)
    frame = heartbeat(5)
    (ma, _), = a.decode(frame)
    (mb, _), = b.decode(b"\x00junk" + frame)
    assert ma is mb and a.stats.packets == b.stats.packets == 1
    assert b.stats.garbage_bytes == 5
    signed = FrameDecoder(b"k" * 32, LinkStats(), cache=cache)
    assert signed.cache is None and signed.decode(frame) == []  # unsigned: refused, not cached
    assert signed.stats.unsigned_rejected == 1


async def test_udp_link_addresses_each_vehicle_where_it_was_heard() -> None:
    got: list = []
    link = make_link(f"udpin:127.0.0.1:{free_port()}", lambda m, raw: got.append(m),
                     "primary", per_source=True)
    await link.open()
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
            s.settimeout(2.0)
        port = link.local_address[1]
        socks[0].sendto(heartbeat(1), ("127.0.0.1", port))
        socks[1].sendto(heartbeat(2) + heartbeat(255, 190), ("127.0.0.1", port))
        for _ in range(200):
            if len(got) == 3:
                break
            await asyncio.sleep(0.01)
        assert sorted(m.get_srcSystem() for m in got) == [1, 2, 255]
        assert sorted(link.addr_of) == [1, 2]  # a ground station (255) is not a vehicle
        assert link.send(b"to-2", 2) == 1 and socks[1].recv(100) == b"to-2"
        assert link.send(b"to-all") == 2
        assert socks[0].recv(100) == b"to-all" and socks[1].recv(100) == b"to-all"
        assert link.send(b"nobody", 7) == 0
        assert link.stats.sent == 3 and link.stats.packets == 3
    finally:
        link.close()
        for s in socks:
            s.close()


async def test_open_errors_name_the_flag_and_the_address() -> None:
    link = make_link("udpin:192.0.2.1:14550", lambda m, raw: None, "autopilot")
    with pytest.raises(MfswarmError, match=r"^--autopilot 'udpin:192.0.2.1:14550': cannot "
                                           r"listen on 192\.0\.2\.1:14550 .*choose another "
                                           r"--autopilot"):
        await link.open()
    link = make_link("serial:/dev/no-such-tty:57600", lambda m, raw: None, "primary",
                     flag="--connect")
    with pytest.raises(MfswarmError, match=r"^--connect 'serial:/dev/no-such-tty:57600': "
                                           r"cannot open /dev/no-such-tty"):
        await link.open()


def test_multicast_members_each_receive_every_datagram() -> None:
    group = "239.255.14.62"
    port = free_port()
    got: dict[int, list[bytes]] = {0: [], 1: []}
    members = [DatagramSocket(multicast_socket(group, port, "127.0.0.1"),
                              lambda d, a, k=k: got[k].append(d), serve=False) for k in (0, 1)]
    try:
        assert members[0].sendto(b"x" * 10, (group, port))
        for _ in range(100):
            for m in members:
                m.drain()
            if got[0] and got[1]:
                break
            time.sleep(0.01)
        assert got == {0: [b"x" * 10], 1: [b"x" * 10]}  # the sender's own loops back too
    finally:
        for m in members:
            m.close()
