"""The ground station's MAVLink link: URL parsing, an asyncio UDP (or serial) transport, the
telemetry log (``.tlog``) and per-vehicle addressing.

The GCS speaks MAVLink 2 as sysid 255, compid 190 (DESIGN "MAVLink contract"). Everything runs on
the asyncio event loop; nothing blocks it (file writes are buffered and flushed by the caller's
periodic timer).

Connection URLs, pymavlink style:

* ``udpin:HOST:PORT`` (listen on HOST:PORT; default ``udpin:0.0.0.0:14550``) and ``udp:HOST:PORT``
  (the same, as in pymavlink). Replies go to the address each vehicle was heard from, so a
  simulator whose vehicles each send from their own port is addressed vehicle by vehicle.
* ``udpout:HOST:PORT``: send to HOST:PORT from an ephemeral port (and listen there).
* ``/dev/ttyUSB0:57600`` or ``serial:/dev/ttyUSB0:57600``: a serial port at that baud rate.

(:func:`parse_url` delegates to :func:`onboard.links.parse_url`, the parser the onboard node
uses too.)
"""

from __future__ import annotations

import asyncio
import os
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from mfbase.errors import MfswarmError
from onboard.links import Endpoint
from onboard.links import parse_url as _parse_url

GCS_SYSID = 255
GCS_COMPID = 190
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
    mavlink.MAVLINK_MSG_ID_STATUSTEXT})


def parse_url(url: str, flag: str = "--connect") -> Endpoint:
    """Parse the ground station's ``--connect`` / ``--swarm`` URL (or ``demo --gcs``) with the
    one mfswarm parser (:func:`onboard.links.parse_url`); multicast is not a ground-station link.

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


class TlogWriter:
    """Append every MAVLink packet to a ``.tlog``: per packet an 8-byte big-endian timestamp [µs
    since the Unix epoch] followed by the raw packet bytes (the format pymavlink and MAVProxy
    read). Writes are buffered in memory; :meth:`flush` writes them out (call it from a timer)."""

    def __init__(self, path: str | os.PathLike[str], clock: Callable[[], float] = time.time,
                 ) -> None:
        self.path = Path(path)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "ab")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise MfswarmError(f"--tlog {self.path}: cannot open it for writing "
                               f"({exc.strerror}); choose a writable path") from None
        self._clock = clock
        self._buf: list[bytes] = []
        self.packets = 0

    def write(self, frame: bytes, t: float | None = None) -> None:
        """Record one packet; ``t`` = Unix time [s] (default: now)."""
        us = int((self._clock() if t is None else t) * 1e6)
        self._buf.append(struct.pack(">Q", us) + bytes(frame))
        self.packets += 1
        if len(self._buf) >= 4096:
            self.flush()

    def flush(self) -> None:
        """Write the buffered packets to the file."""
        if self._buf and not self._f.closed:
            self._f.write(b"".join(self._buf))
            self._buf.clear()
            self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self.flush()
            self._f.close()


@dataclass
class LinkStats:
    """Counters of the link (cumulative)."""

    rx_packets: int = 0
    tx_packets: int = 0
    rx_bytes: int = 0
    tx_bytes: int = 0
    send_errors: int = 0
    bad_frames: int = 0
    garbage_bytes: int = 0
    skipped: int = 0


class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, link: MavLink) -> None:
        self.link = link

    def datagram_received(self, data: bytes, addr: Addr) -> None:
        self.link._datagram(data, addr)

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable and the like
        self.link.stats.send_errors += 1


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
        self.decode_ids = decode_ids
        self.name = name
        self.flag = "--swarm" if name == "swarm" else "--connect"  # named in error messages
        self.tlog = tlog
        self.stats = LinkStats()
        self._mav = mavlink.MAVLink(None, GCS_SYSID, GCS_COMPID)
        self._mav.robust_parsing = True
        self._transport: Any = None
        self._serial_fd: int | None = None
        self._remote: Addr | None = None
        #: sysid -> the address that vehicle's packets come from (udpin).
        self.addr_of: dict[int, Addr] = {}

    # ------------------------------------------------------------------ open / close
    async def open(self) -> None:
        """Bind the socket (or open the serial port).

        Raises:
            MfswarmError: the address cannot be bound or resolved, or the device cannot be opened.
        """
        ep = self.endpoint
        loop = asyncio.get_running_loop()
        if ep.kind == "serial":
            self._open_serial(loop)
            return
        try:
            infos = await loop.getaddrinfo(ep.host, ep.port, family=socket.AF_INET,
                                           type=socket.SOCK_DGRAM)
        except (OSError, UnicodeError) as exc:
            raise MfswarmError(f"{self.flag} {ep.url!r}: cannot resolve host {ep.host!r} ({exc}); "
                               "check the address") from None
        addr = infos[0][4][:2]
        try:
            if ep.kind == "udpin":
                tr, _ = await loop.create_datagram_endpoint(lambda: _UdpProtocol(self),
                                                            local_addr=addr)
            else:
                self._remote = (addr[0], addr[1])
                tr, _ = await loop.create_datagram_endpoint(lambda: _UdpProtocol(self),
                                                            local_addr=("0.0.0.0", 0))
        except OSError as exc:
            what = "listen on" if ep.kind == "udpin" else "open a socket for"
            raise MfswarmError(f"{self.flag} {ep.url!r}: cannot {what} {addr[0]}:{addr[1]} "
                               f"({exc.strerror or exc}); is another ground station using the "
                               f"port? choose another {self.flag}") from None
        self._transport = tr

    def _open_serial(self, loop: asyncio.AbstractEventLoop) -> None:
        import termios
        import tty

        ep = self.endpoint
        try:
            fd = os.open(ep.host, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise MfswarmError(f"{self.flag} {ep.url!r}: cannot open {ep.host} ({exc.strerror}); "
                               "check the device and your permissions") from None
        try:
            tty.setraw(fd)
            attrs = termios.tcgetattr(fd)
            speed = getattr(termios, f"B{ep.baud}")
            attrs[4] = attrs[5] = speed
            termios.tcsetattr(fd, termios.TCSANOW, attrs)
        except (termios.error, AttributeError, OSError) as exc:
            os.close(fd)
            raise MfswarmError(f"{self.flag} {ep.url!r}: {ep.host} is not a usable serial port "
                               f"({exc})") from None
        self._serial_fd = fd
        loop.add_reader(fd, self._serial_readable)

    def _serial_readable(self) -> None:
        try:
            data = os.read(self._serial_fd, 4096)  # type: ignore[arg-type]
        except BlockingIOError:
            return
        except OSError:
            self.stats.send_errors += 1
            return
        now = time.time()
        try:
            msgs = self._mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - corrupt bytes on a serial line
            msgs = []
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                continue
            frame = bytes(msg.get_msgbuf())
            self._deliver(msg, frame, None, now)

    def close(self) -> None:
        """Close the transport (idempotent)."""
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        if self._serial_fd is not None:
            try:
                asyncio.get_running_loop().remove_reader(self._serial_fd)
            except RuntimeError:
                pass
            os.close(self._serial_fd)
            self._serial_fd = None

    @property
    def local_address(self) -> Addr | None:
        """(host, port) the UDP socket is bound to."""
        if self._transport is None:
            return None
        return self._transport.get_extra_info("sockname")[:2]

    # ------------------------------------------------------------------ receive
    def _datagram(self, data: bytes, addr: Addr) -> None:
        """Split a datagram into MAVLink frames (v2 and v1); decode the used ones."""
        now = time.time()
        st = self.stats
        st.rx_bytes += len(data)
        n = len(data)
        i = 0
        ids = self.decode_ids
        on_frame = self.on_frame
        tlog = self.tlog
        while i < n:
            b = data[i]
            if b == 0xFD and n - i >= 12:
                flen = 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
                seq, sysid, compid = data[i + 4], data[i + 5], data[i + 6]
                msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            elif b == 0xFE and n - i >= 8:
                flen = 8 + data[i + 1]
                seq, sysid, compid, msgid = data[i + 2], data[i + 3], data[i + 4], data[i + 5]
            else:
                st.garbage_bytes += 1
                i += 1
                continue
            if i + flen > n:
                st.garbage_bytes += 1
                i += 1
                continue
            frame = data[i:i + flen]
            if ids is None or msgid in ids:
                try:
                    msg = self._mav.decode(bytearray(frame))
                except Exception:  # noqa: BLE001 - corrupt or hostile bytes are not a crash
                    st.bad_frames += 1
                    i += 1
                    continue
            else:
                msg = None
                st.skipped += 1
            i += flen
            if 1 <= sysid <= 250:
                self.addr_of[sysid] = addr
            st.rx_packets += 1
            if tlog is not None:
                tlog.write(frame, now)
            if on_frame is not None:
                on_frame(sysid, compid, seq, msgid)
            if msg is not None:
                self.on_message(msg, frame, addr)

    def _deliver(self, msg: mavlink.MAVLink_message, frame: bytes, addr: Any, now: float) -> None:
        self.stats.rx_packets += 1
        if self.tlog is not None:
            self.tlog.write(frame, now)
        if self.on_frame is not None:
            self.on_frame(msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq(),
                          msg.get_msgId())
        self.on_message(msg, frame, addr)

    # ------------------------------------------------------------------ send
    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        """MAVLink 2 bytes of ``msg`` from the GCS (advances the sequence number)."""
        buf = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) & 0xFF
        return bytes(buf)

    def destinations(self, sysid: int | None) -> list[Addr]:
        """Where a packet for ``sysid`` (None or 0: every vehicle) goes."""
        if self._remote is not None:
            return [self._remote]
        if sysid:
            a = self.addr_of.get(sysid)
            return [a] if a is not None else []
        return list(dict.fromkeys(self.addr_of.values()))

    def send(self, msg: mavlink.MAVLink_message, sysid: int | None = None) -> int:
        """Send ``msg`` to vehicle ``sysid`` (None/0: to every known vehicle address).

        Returns:
            the number of datagrams sent (0 if nobody is known yet).
        """
        frame = self.pack(msg)
        if self.tlog is not None:
            self.tlog.write(frame)
        st = self.stats
        if self._serial_fd is not None:
            try:
                os.write(self._serial_fd, frame)
            except OSError:
                st.send_errors += 1
                return 0
            st.tx_packets += 1
            st.tx_bytes += len(frame)
            return 1
        if self._transport is None:
            return 0
        n = 0
        for a in self.destinations(sysid):
            self._transport.sendto(frame, a)
            n += 1
        st.tx_packets += n
        st.tx_bytes += n * len(frame)
        return n

    def heartbeat(self) -> int:
        """Send the GCS HEARTBEAT (1 Hz is customary) to every known vehicle."""
        return self.send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE,
            3))
