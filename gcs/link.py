"""The ground station's MAVLink link: a thin user of :mod:`mfbase.mavlink` (its UDP or serial
link with per-vehicle addressing, its frame decoder and encoder, its telemetry log writer).

The GCS speaks MAVLink 2 as sysid 255, compid 190 (DESIGN "MAVLink contract"). Everything runs on
the asyncio event loop; nothing blocks it (file writes are buffered and flushed by the caller's
periodic timer).

Connection URLs, pymavlink style:

* ``udpin:HOST:PORT`` (listen on HOST:PORT; default ``udpin:0.0.0.0:14550``) and ``udp:HOST:PORT``
  (the same, as in pymavlink). Replies go to the address each vehicle was heard from, so a
  simulator whose vehicles each send from their own port is addressed vehicle by vehicle.
* ``udpout:HOST:PORT``: send to HOST:PORT from an ephemeral port (and listen there).
* ``/dev/ttyUSB0:57600`` or ``serial:/dev/ttyUSB0:57600``: a serial port at that baud rate.

(:func:`parse_url` delegates to :func:`mfbase.mavlink.parse_url`, the parser the onboard node
uses too.)
"""

from __future__ import annotations

import asyncio
import os
import time
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from mfbase.errors import MfswarmError
from mfbase.mavlink import Encoder, Endpoint, LinkStats, TlogWriter, frame_ids, make_link
from mfbase.mavlink import parse_url as _parse_url

__all__ = ["DEFAULT_URL", "GCS_COMPID", "GCS_SYSID", "USED_MSGIDS", "Endpoint", "LinkStats",
           "MavLink", "TlogWriter", "parse_url", "preflight"]

GCS_SYSID = 255
GCS_COMPID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
DEFAULT_URL = "udpin:0.0.0.0:14550"

Addr = tuple[str, int]
#: Callback for each received message: (message, raw frame bytes, source address or None).
MessageHandler = Callable[[mavlink.MAVLink_message, bytes, Any], None]
#: Callback for every frame, decoded or not: (sysid, compid, seq, msgid).
FrameHandler = Callable[[int, int, int, int], None]
#: The messages the GCS uses; others are recorded to the tlog but not decoded (saves CPU with
#: hundreds of vehicles).
USED_MSGIDS = frozenset({
    mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_SYS_STATUS,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    mavlink.MAVLINK_MSG_ID_COMMAND_ACK, mavlink.MAVLINK_MSG_ID_DEBUG_VECT,
    mavlink.MAVLINK_MSG_ID_STATUSTEXT, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE})


def parse_url(url: str, flag: str = "--connect") -> Endpoint:
    """Parse the ground station's ``--connect`` / ``--swarm`` URL (or ``demo --gcs``) with the
    one mfswarm parser (:func:`mfbase.mavlink.parse_url`); multicast is not a ground-station link.

    Args:
        flag: the flag the URL came from, named in error messages.
    Raises:
        MfswarmError: the URL is malformed, naming the flag, the problem and the accepted forms.
    """
    ep = _parse_url(url, flag)
    if ep.kind == "udpmcast":
        raise MfswarmError(f"{flag} {url!r}: the ground station does not join multicast "
                           "groups; use udpin:HOST:PORT, udpout:HOST:PORT or a serial device")
    return ep


def preflight(endpoint: Endpoint, name: str = "primary") -> None:
    """Check that ``endpoint`` can be opened before the terminal UI takes the screen, so that a
    bad address is a one-line error on a normal terminal, not a message after the UI's escape
    codes. UDP: open and close it once (the same code and messages as :meth:`MavLink.open`);
    serial: the device must exist (it is not opened twice: that could reset the radio).

    Raises:
        MfswarmError: as :meth:`MavLink.open`.
    """
    if endpoint.kind == "serial":
        if not os.path.exists(endpoint.host):
            flag = "--swarm" if name == "swarm" else "--connect"
            raise MfswarmError(f"{flag} {endpoint.url!r}: cannot open {endpoint.host} (no such "
                               "device); check the device name and that the radio is plugged "
                               "in")
        return

    async def probe() -> None:
        link = MavLink(endpoint, lambda m, f, a: None, name=name)
        try:
            await link.open()
        finally:
            link.close()

    asyncio.run(probe())


class MavLink:
    """One MAVLink connection of the ground station.

    Args:
        endpoint: from :func:`parse_url`.
        on_message: called for every valid received message (on the event loop).
        tlog: packets in both directions are recorded there if given.
        on_frame: called for every received frame (decoded or not), for link-quality tracking.
        decode_ids: message ids to decode (None: all); the others are only recorded.
        name: ``primary`` or ``swarm`` (for messages).
    """

    def __init__(self, endpoint: Endpoint, on_message: MessageHandler,
                 tlog: TlogWriter | None = None, on_frame: FrameHandler | None = None,
                 decode_ids: frozenset[int] | None = USED_MSGIDS, name: str = "primary") -> None:
        self.endpoint = endpoint
        self.on_message = on_message
        self.on_frame = on_frame
        self.name = name
        self.flag = "--swarm" if name == "swarm" else "--connect"  # named in error messages
        self.tlog = tlog
        self.encoder = Encoder(GCS_SYSID, GCS_COMPID)
        self.link = make_link(endpoint, self._frame, name, flag=self.flag,
                              decode_ids=decode_ids, keep_skipped=True, busy="ground station",
                              per_source=True)
        self.stats: LinkStats = self.link.stats

    @property
    def addr_of(self) -> dict[int, Addr]:
        """sysid -> the address that vehicle's packets come from (udpin)."""
        return getattr(self.link, "addr_of", {})

    async def open(self) -> None:
        """Bind the socket (or open the serial port).

        Raises:
            MfswarmError: the address cannot be bound or resolved, or the device cannot be opened.
        """
        await self.link.open()

    def close(self) -> None:
        """Close the transport (idempotent)."""
        self.link.close()

    @property
    def local_address(self) -> Addr | None:
        """(host, port) the UDP socket is bound to."""
        return self.link.local_address

    def _frame(self, msg: mavlink.MAVLink_message | None, frame: bytes) -> None:
        """Every received frame: recorded, tracked, and handed on when decoded."""
        if self.tlog is not None:
            self.tlog.write(frame, time.time())
        if self.on_frame is not None:
            self.on_frame(*frame_ids(frame))
        if msg is not None:
            self.on_message(msg, frame, getattr(self.link, "source", None))

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        """MAVLink 2 bytes of ``msg`` from the GCS (advances the sequence number)."""
        return self.encoder.pack(msg)

    def destinations(self, sysid: int | None) -> list[Addr]:
        """Where a packet for ``sysid`` (None or 0: every vehicle) goes (UDP links)."""
        dest = getattr(self.link, "destinations", None)
        return dest(sysid) if dest is not None else []

    def send(self, msg: mavlink.MAVLink_message, sysid: int | None = None) -> int:
        """Send ``msg`` to vehicle ``sysid`` (None/0: to every known vehicle address).

        Returns:
            the number of datagrams sent (0 if nobody is known yet).
        """
        frame = self.pack(msg)
        if self.tlog is not None:
            self.tlog.write(frame)
        return self.link.send(frame, sysid)

    def heartbeat(self) -> int:
        """Send the GCS HEARTBEAT (1 Hz is customary) to every known vehicle."""
        return self.send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE,
            3))
