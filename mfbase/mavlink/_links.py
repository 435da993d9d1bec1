"""MAVLink links: UDP (out, in, per-vehicle reply addressing), multicast and serial, addressed by
connection strings (:func:`mfbase.mavlink.parse_url`), on the asyncio event loop.

* ``udpout``: send to HOST:PORT from an ephemeral port; replies come back to it.
* ``udpin``: listen on HOST:PORT; send to whoever spoke last, or, with ``per_source`` (the
  ground station), to the address each vehicle (sysid 1-250) was heard from: a simulator whose
  vehicles each send from their own port is addressed vehicle by vehicle, and a packet for all
  goes to every address heard.
* ``udpmcast``: a member of an IP multicast group, the shape of a mesh radio that presents the
  swarm as one broadcast segment: everything sent reaches every member, the kernel does the
  fan-out. Links of one process on the same group share one socket, so each datagram is received
  once however many nodes the process hosts.
* ``serial``: a serial port opened and configured by pyserial, read from the event loop (its file
  descriptor is watched: no thread, the loop never blocks; POSIX).

Every datagram or serial chunk is split by :class:`mfbase.mavlink.FrameDecoder`; garbage is
dropped and counted in ``link.stats`` (:class:`mfbase.mavlink.LinkStats`, sends included).
Opening errors are one line naming the flag the address came from (``--connect``,
``--autopilot``...), the address, what failed and what to do.
"""

from __future__ import annotations

import asyncio
import os
import socket
import sys
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any

from mfbase.errors import MfswarmError

from ._framing import Frame, FrameDecoder, LinkStats, frame_sysid
from ._udp import DatagramSocket, multicast_socket
from ._url import Endpoint, parse_url

#: ``handler(message, raw frame)`` for each accepted frame; the message is None only for ids
#: outside the link's ``decode_ids`` when it keeps them (``keep_skipped``).
Handler = Callable[[Any, bytes], None]
Addr = tuple[str, int]
#: Source sysids that are vehicles (DESIGN, "MAVLink contract"); a ground station is 255.
VEHICLE_SYSIDS = range(1, 251)

#: Decoded frames shared by every link of the process (:class:`FrameDecoder`'s cache). A swarm
#: radio delivers the same frame to every member; with many nodes in one process (``mfswarm
#: onboard --sim N``) each is decoded once instead of N times, whichever datagrams it came in.
#: Bounded; messages in it must not be mutated.
_SHARED: dict[bytes, object] = {}
_SHARED_MAX = 4096


class Link(ABC):
    """Base class: decode incoming bytes, hand each frame to ``handler(msg, raw)``.

    Args:
        endpoint: where (from :func:`parse_url`).
        handler: see :data:`Handler`.
        name: the link's role (``autopilot``, ``swarm``, ``primary``), named in messages.
        flag: the command-line flag the address came from, named in errors (default
            ``--NAME``).
        decode_ids: message ids to decode (None: all; settable later as ``decoder.decode_ids``);
            see :class:`FrameDecoder`.
        keep_skipped: hand the frames of other ids to the handler undecoded (message None)
            instead of dropping them.
        busy: who else may hold a port, named in a bind error (``is another BUSY using the
            port?``).
    """

    def __init__(self, endpoint: Endpoint, handler: Handler, name: str, *,
                 flag: str | None = None, decode_ids: frozenset[int] | None = None,
                 keep_skipped: bool = False, busy: str = "program",
                 stream: bool = False) -> None:
        self.endpoint = endpoint
        self.handler = handler
        self.name = name
        self.flag = flag or f"--{name}"
        self.busy = busy
        self.stats = LinkStats()
        self.decoder = FrameDecoder(None, self.stats, decode_ids=decode_ids,
                                    keep_skipped=keep_skipped, stream=stream, cache=_SHARED)
        self._handler_errors_seen: set[str] = set()
        #: links whose output is held (:meth:`hold`) while one datagram received here is
        #: handled, flushed in this order afterwards: what the handlers send goes out in as
        #: few datagrams as possible (the lockstep node: swarm, then autopilot with the echo)
        self.batch: tuple[Link, ...] = ()

    @property
    def url(self) -> str:
        """The address as the user gave it."""
        return self.endpoint.url or str(self.endpoint)

    def _decode(self, data: bytes) -> list[Frame]:
        if len(_SHARED) >= _SHARED_MAX:
            _SHARED.clear()
        return self.decoder.decode(data)

    def _feed(self, data: bytes) -> None:
        self._deliver(self._decode(data))

    def _deliver(self, frames: list[Frame]) -> None:
        handler = self.handler
        batch = self.batch
        for link in batch:
            link.hold()
        try:
            for msg, raw in frames:
                try:
                    handler(msg, raw)
                except Exception as exc:  # noqa: BLE001 - one bad message must not kill it
                    self._handler_failed(msg, exc)
        finally:
            for link in batch:
                link.flush()

    def hold(self) -> None:  # noqa: B027 - optional hook, as close()
        """Queue what :meth:`send` sends until :meth:`flush`, then send it coalesced
        (:meth:`DatagramSocket.hold`; a no-op on links without datagrams)."""

    def flush(self) -> None:  # noqa: B027 - optional hook, as close()
        """Send what :meth:`hold` queued."""

    def _handler_failed(self, msg: object, exc: Exception) -> None:
        """A valid message whose handler raised: a bug or absurd content, not a bad frame.
        Counted in ``stats.handler_errors``; the first one of each kind is printed."""
        self.stats.handler_errors += 1
        kind = f"{getattr(msg, 'get_type', lambda: '?')()}: {type(exc).__name__}"
        if kind not in self._handler_errors_seen:
            self._handler_errors_seen.add(kind)
            print(f"mfswarm: {self.name} link: handling {kind} failed: {exc!r} "
                  "(message dropped; more are counted in handler_errors)", file=sys.stderr,
                  flush=True)

    def _counted(self, ok: bool, nbytes: int) -> int:
        st = self.stats
        if ok:
            st.sent += 1
            st.sent_bytes += nbytes
            return 1
        st.send_errors += 1
        return 0

    @abstractmethod
    async def open(self) -> None:
        """Open the link (bind or connect); MfswarmError if impossible."""

    def drain(self) -> int:
        """Handle every datagram queued on the link now, synchronously (UDP links; others
        return 0). The lockstep node calls it on each tick (docs/mavsim.md, "Lockstep")."""
        return 0

    @abstractmethod
    def send(self, data: bytes, sysid: int | None = None) -> int:
        """Send one packet (to vehicle ``sysid`` where the link addresses vehicles; None or 0:
        to all); never blocks. Returns the number of datagrams sent; failures are counted in
        ``stats.send_errors``."""

    @property
    def local_address(self) -> Addr | None:
        """(host, port) the link's socket is bound to (None: not a socket, or not open)."""
        return None

    def close(self) -> None:  # noqa: B027 - optional hook, most links have nothing to free
        """Release the link (idempotent)."""


class UdpLink(Link):
    """A UDP endpoint, ``udpout`` or ``udpin`` (module docstring).

    Args:
        per_source: remember the address each vehicle sysid was heard from (``addr_of``) and
            address packets by sysid (:meth:`destinations`); otherwise ``udpin`` answers the
            last sender.
    """

    def __init__(self, endpoint: Endpoint, handler: Handler, name: str, *,
                 per_source: bool = False, **kw: Any) -> None:
        super().__init__(endpoint, handler, name, **kw)
        self.per_source = per_source
        self.transport: DatagramSocket | None = None
        self.peer: Addr | None = None
        #: the address of the datagram being handled (for the handler)
        self.source: Addr | None = None
        #: sysid -> the address that vehicle's packets come from (``per_source``)
        self.addr_of: dict[int, Addr] = {}

    async def open(self) -> None:
        ep = self.endpoint
        family = socket.AF_INET6 if ":" in ep.host else socket.AF_INET
        try:
            infos = await asyncio.get_running_loop().getaddrinfo(
                ep.host, ep.port, family=family, type=socket.SOCK_DGRAM)
        except (OSError, UnicodeError) as exc:
            raise MfswarmError(f"{self.flag} {self.url!r}: cannot resolve host {ep.host!r} "
                               f"({exc}); check the address") from None
        addr = infos[0][4][:2]
        if ep.kind == "udpout":
            self.peer = addr
            local: Addr = ("::" if family == socket.AF_INET6 else "0.0.0.0", 0)
        else:
            local = addr
        try:
            self.transport = DatagramSocket.bind(local[0], local[1], self._received, self._error)
        except OSError as exc:
            what = "listen on" if ep.kind == "udpin" else "open a socket for"
            raise MfswarmError(f"{self.flag} {self.url!r}: cannot {what} {addr[0]}:{addr[1]} "
                               f"({exc.strerror or exc}); is another {self.busy} using the "
                               f"port? choose another {self.flag}") from None

    def _received(self, data: bytes, addr: Addr) -> None:
        if self.endpoint.kind == "udpin":
            self.peer = addr
        self.source = addr
        frames = self._decode(data)
        if self.per_source:
            addr_of = self.addr_of
            for _msg, raw in frames:
                s = frame_sysid(raw)
                if s in VEHICLE_SYSIDS:
                    addr_of[s] = addr
        self._deliver(frames)

    def _error(self, exc: Exception) -> None:  # ICMP port unreachable and the like
        self.stats.send_errors += 1

    def drain(self) -> int:
        return self.transport.drain() if self.transport is not None else 0

    def hold(self) -> None:
        if self.transport is not None:
            self.transport.hold()

    def flush(self) -> None:
        if self.transport is not None:
            self.transport.flush()

    def destinations(self, sysid: int | None = None) -> list[Addr]:
        """Where a packet for ``sysid`` (None or 0: every vehicle) goes."""
        if self.per_source and self.endpoint.kind == "udpin":
            if sysid:
                a = self.addr_of.get(sysid)
                return [a] if a is not None else []
            return list(dict.fromkeys(self.addr_of.values()))
        return [self.peer] if self.peer is not None else []

    def send(self, data: bytes, sysid: int | None = None) -> int:
        tr = self.transport
        if tr is None:
            return 0
        return sum(self._counted(tr.sendto(data, a), len(data))
                   for a in self.destinations(sysid))

    @property
    def local_address(self) -> Addr | None:
        return self.transport.getsockname()[:2] if self.transport is not None else None

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None


class _McastHub:
    """One socket per (group, port, iface) in the process, shared by its multicast links."""

    hubs: dict[tuple[str, int, str], _McastHub] = {}

    def __init__(self) -> None:
        self.links: list[McastLink] = []
        self.transport: DatagramSocket | None = None
        self.decoder = FrameDecoder(cache=_SHARED)

    @classmethod
    def get(cls, ep: Endpoint) -> _McastHub:
        key = (ep.host, ep.port, ep.iface)
        hub = cls.hubs.get(key)
        if hub is not None and hub.transport is not None:
            return hub
        sock = multicast_socket(ep.host, ep.port, ep.iface)
        hub = cls.hubs[key] = cls()
        hub.transport = DatagramSocket(sock, hub.datagram_received, hub._error)
        return hub

    def _error(self, exc: Exception) -> None:
        self.decoder.stats.bad_frames += 1  # a receive error (ICMP and the like): counted only

    def datagram_received(self, data: bytes, addr: Addr) -> None:
        frames = self.decoder.decode(data)
        for link in list(self.links):
            st = link.stats
            st.datagrams += 1
            st.packets += len(frames)
            link._deliver(frames)

    def remove(self, link: McastLink) -> None:
        if link in self.links:
            self.links.remove(link)
        if not self.links and self.transport is not None:
            self.transport.close()
            self.transport = None


class McastLink(Link):
    """A member of a multicast group (module docstring)."""

    def __init__(self, endpoint: Endpoint, handler: Handler, name: str, **kw: Any) -> None:
        super().__init__(endpoint, handler, name, **kw)
        self.hub: _McastHub | None = None

    async def open(self) -> None:
        try:
            self.hub = _McastHub.get(self.endpoint)
        except OSError as exc:
            raise MfswarmError(f"{self.flag} {self.url!r}: cannot join the group "
                               f"({exc.strerror or exc}); check the interface address") from None
        self.hub.links.append(self)

    def send(self, data: bytes, sysid: int | None = None) -> int:
        hub = self.hub
        if hub is None or hub.transport is None:
            return 0
        ep = self.endpoint
        return self._counted(hub.transport.sendto(data, (ep.host, ep.port)), len(data))

    def drain(self) -> int:
        hub = self.hub
        return hub.transport.drain() if hub is not None and hub.transport is not None else 0

    def hold(self) -> None:
        if self.hub is not None and self.hub.transport is not None:
            self.hub.transport.hold()

    def flush(self) -> None:
        if self.hub is not None and self.hub.transport is not None:
            self.hub.transport.flush()

    @property
    def local_address(self) -> Addr | None:
        hub = self.hub
        return (hub.transport.getsockname()[:2]
                if hub is not None and hub.transport is not None else None)

    def close(self) -> None:
        if self.hub is not None:
            self.hub.remove(self)
            self.hub = None


class SerialLink(Link):
    """A serial port: opened and configured (baud rate, raw mode) by pyserial, its descriptor
    read and written without blocking from the event loop. A serial stream has no packet
    boundaries: the decoder keeps a partial frame between chunks. A write the port's buffer
    cannot take whole is counted in ``send_errors`` (the far end's parser resynchronises)."""

    def __init__(self, endpoint: Endpoint, handler: Handler, name: str, **kw: Any) -> None:
        super().__init__(endpoint, handler, name, stream=True, **kw)
        self._port: Any = None
        self._fd: int | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    async def open(self) -> None:
        ep = self.endpoint
        try:
            import serial  # pyserial
        except ImportError:
            raise MfswarmError(f"{self.flag} {self.url!r}: serial links need pyserial "
                               "(pip install pyserial)") from None
        port = serial.Serial()
        port.port, port.baudrate, port.timeout = ep.host, ep.baud, 0
        try:
            port.open()
            fd = port.fileno()
        except (OSError, ValueError, AttributeError, serial.SerialException) as exc:
            port.close()
            errno = getattr(exc, "errno", None)
            if errno:
                raise MfswarmError(f"{self.flag} {self.url!r}: cannot open {ep.host} "
                                   f"({os.strerror(errno)}); check the device and your "
                                   "permissions") from None
            raise MfswarmError(f"{self.flag} {self.url!r}: {ep.host} is not a usable serial "
                               f"port ({exc})") from None
        self._port, self._fd = port, fd
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(fd, self._readable)

    def _readable(self) -> None:
        try:
            data = os.read(self._fd, 4096)  # type: ignore[arg-type]
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if not data:  # unplugged, or the far end is gone: stop watching, the link is dead
            self._unwatch()
            return
        self._feed(data)

    def send(self, data: bytes, sysid: int | None = None) -> int:
        if self._fd is None:
            return 0
        try:
            ok = os.write(self._fd, data) == len(data)
        except OSError:
            ok = False
        return self._counted(ok, len(data))

    def _unwatch(self) -> None:
        if self._loop is not None and self._fd is not None:
            try:
                self._loop.remove_reader(self._fd)
            except (ValueError, RuntimeError):  # the loop is already closed
                pass
        self._loop = None

    def close(self) -> None:
        self._unwatch()
        if self._port is not None:
            self._port.close()
            self._port = None
            self._fd = None


def make_link(url: str | Endpoint, handler: Handler, name: str, *, per_source: bool = False,
              **kw: Any) -> Link:
    """A link for connection string (or endpoint) ``url`` (not yet open: ``await
    link.open()``); keywords as :class:`Link` (``flag``, ``decode_ids``, ``busy``) and
    ``per_source`` for UDP (:class:`UdpLink`)."""
    flag = kw.get("flag") or f"--{name}"
    ep = url if isinstance(url, Endpoint) else parse_url(url, flag)
    if ep.kind == "serial":
        return SerialLink(ep, handler, name, **kw)
    if ep.kind == "udpmcast":
        return McastLink(ep, handler, name, **kw)
    return UdpLink(ep, handler, name, per_source=per_source, **kw)
