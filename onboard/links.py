"""MAVLink links for the onboard node: UDP (asyncio datagram endpoints) and serial (a reader
thread feeding the event loop), addressed by pymavlink-style connection strings.

* ``udpout:HOST:PORT``: send to HOST:PORT from an ephemeral port; replies come back to it.
* ``udpin:HOST:PORT`` / ``udp:HOST:PORT``: listen on HOST:PORT; send to whoever spoke last
  (pymavlink's meaning of ``udp:``).
* ``udpmcast:GROUP:PORT[:IFACE]``: an IP multicast group, the shape of a mesh radio that
  presents the swarm as one broadcast segment: everything sent reaches every member, the kernel
  does the fan-out. IFACE is the IPv4 address of the interface (default: the system's choice;
  ``127.0.0.1`` for one machine). Links of one process on the same group share one socket, so
  each datagram is received once however many nodes the process hosts.
* ``serial:DEVICE[:BAUD]`` or ``/dev/tty...[:BAUD]``, ``/dev/tty...[,BAUD]`` / ``COM3[,BAUD]``: a
  serial port (default 57600 baud), read by a thread so the event loop never blocks.

One parser (:func:`parse_url`) serves the onboard node's links and the ground station's
``--connect`` / ``--swarm``.

Every datagram or serial chunk is decoded by :class:`onboard.mavcodec.FrameDecoder`; garbage is
dropped and counted in ``link.stats``.
"""

from __future__ import annotations

import asyncio
import socket
import sys
import threading
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass

from mfbase.errors import MfswarmError
from onboard.mavcodec import FrameDecoder, RxStats, valid

Handler = Callable[[object, bytes], None]

#: Decoded frames shared by every unsigned link of the process (``FrameDecoder.decode``'s
#: cache). A swarm radio delivers the same frame to every member; with many nodes in one process
#: (``mfswarm onboard --sim N``) each is decoded once instead of N times, whichever datagrams it
#: came in. Bounded; messages in it must not be mutated.
_SHARED: dict[bytes, object] = {}
_SHARED_MAX = 4096


#: Largest datagram :meth:`DatagramSocket.flush` makes of coalesced packets [bytes]: under the
#: 1472-byte UDP payload of a 1500-byte Ethernet MTU, so a coalesced datagram is never fragmented.
MAX_DATAGRAM = 1400

#: Baud rates a serial link accepts (the standard termios speeds telemetry radios use).
SERIAL_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1000000,
                1500000, 2000000)


@dataclass(frozen=True)
class Endpoint:
    """A parsed connection string.

    Attributes:
        kind: ``udpout`` | ``udpin`` | ``udpmcast`` | ``serial``.
        host: address to send to (udpout), to bind (udpin), the group (udpmcast) or the
            device path (serial).
        port: UDP port (0 for serial). baud: serial baud rate. iface: multicast interface.
        url: the text it was parsed from ("" when built directly).
    """

    kind: str
    host: str
    port: int
    baud: int = 57600
    iface: str = "0.0.0.0"
    url: str = ""

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"serial:{self.host}:{self.baud}"
        if self.kind == "udpmcast":
            return f"udpmcast:{self.host}:{self.port}:{self.iface}"
        return f"{self.kind}:{self.host}:{self.port}"


def parse_url(url: str, what: str = "connection") -> Endpoint:
    """Parse a pymavlink-style connection string (module docstring) into an :class:`Endpoint`.

    Raises:
        MfswarmError: malformed, naming ``what`` (e.g. ``--connect``), the problem (empty,
            unknown scheme, missing HOST:PORT, a port that is not a number or outside 1..65535,
            an unsupported baud rate, a non-multicast group) and the accepted forms.
    """
    forms = ("expected udpout:HOST:PORT, udpin:HOST:PORT, udp:HOST:PORT (listen), "
             "udpmcast:GROUP:PORT[:IFACE] or serial:DEVICE[:BAUD] (also /dev/DEVICE[:BAUD] or "
             "/dev/DEVICE,BAUD), e.g. udpin:0.0.0.0:14550")
    u = (url or "").strip()

    def bad(problem: str) -> MfswarmError:
        return MfswarmError(f"{what} {url!r}: {problem}; {forms}")

    def port_of(text: str) -> int:
        try:
            port = int(text)
        except ValueError:
            raise bad(f"port {text!r} is not a number") from None
        if not 1 <= port <= 65535:
            raise bad(f"port {port} outside 1..65535")
        return port

    def serial(dev: str, baud_text: str) -> Endpoint:
        if not dev:
            raise bad("no serial device")
        if not baud_text:
            return Endpoint("serial", dev, 0, 57600, url=u)
        try:
            baud = int(baud_text)
        except ValueError:
            raise bad(f"baud rate {baud_text!r} is not a number") from None
        if baud not in SERIAL_BAUDS:
            raise bad(f"unsupported baud rate {baud} (use one of "
                      f"{', '.join(map(str, SERIAL_BAUDS))})")
        return Endpoint("serial", dev, 0, baud, url=u)

    if not u:
        raise bad("empty connection string")
    if u.startswith("/") or (u.upper().startswith("COM") and u[3:4].isdigit()):
        dev, sep, baud = u.partition(",") if "," in u else u.rpartition(":")
        return serial(dev, baud) if sep else serial(u, "")
    scheme, sep, rest = u.partition(":")
    scheme = scheme.lower()
    if not sep or scheme not in ("udp", "udpin", "udpout", "udpmcast", "serial"):
        raise bad(f"unknown scheme {scheme!r}")
    if scheme == "serial":
        dev, sep, baud = rest.rpartition(":")
        return serial(dev, baud) if sep else serial(rest, "")
    if scheme == "udpmcast":
        parts = rest.split(":")
        if len(parts) not in (2, 3) or not parts[0]:
            raise bad("missing GROUP:PORT")
        port = port_of(parts[1])
        try:
            first = int(socket.inet_aton(parts[0])[0])
        except OSError:
            raise bad(f"{parts[0]!r} is not an IPv4 address") from None
        if not 224 <= first <= 239:
            raise bad(f"{parts[0]} is not a multicast group (224.0.0.0 - 239.255.255.255)")
        return Endpoint("udpmcast", parts[0], port,
                        iface=parts[2] if len(parts) == 3 else "0.0.0.0", url=u)
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        raise bad("missing HOST:PORT")
    port = port_of(port_text)
    host = host.strip("[]") or "0.0.0.0"
    return Endpoint("udpin" if scheme == "udp" else scheme, host, port, url=u)


class DatagramSocket:
    """A non-blocking UDP socket served by the event loop's reader callback.

    asyncio's datagram transport reads one datagram per loop iteration and offers no way to read
    what is queued *now*; this reads everything queued per wake-up (fewer loop iterations at high
    packet rates) and :meth:`drain` reads the queue synchronously, which the lockstep protocol
    needs (docs/mavsim.md, "Lockstep"): on one host a datagram is in the receiving socket's queue
    before ``sendto`` returns, so a program that drains its other sockets when a tick or a done
    message arrives has seen everything sent before it.

    ``on_datagram(data, addr)`` is called for each datagram; ``on_error(exc)`` for socket errors
    (ICMP port unreachable and the like), which never stop the reader. Needs a selector event
    loop (Linux, macOS; not Windows' proactor loop).
    """

    #: datagrams read per reader wake-up before yielding to the event loop (fairness)
    BATCH = 256

    def __init__(self, sock: socket.socket, on_datagram: Callable[[bytes, tuple], None],
                 on_error: Callable[[Exception], None] | None = None) -> None:
        sock.setblocking(False)
        self.sock = sock
        self.on_datagram = on_datagram
        self.on_error = on_error
        self._loop = asyncio.get_running_loop()
        self._closed = False
        self._held: dict[tuple, list[bytes]] | None = None
        self._loop.add_reader(sock.fileno(), self._readable)

    @classmethod
    def bind(cls, host: str, port: int, on_datagram: Callable[[bytes, tuple], None],
             on_error: Callable[[Exception], None] | None = None) -> DatagramSocket:
        """A socket bound to ``host:port`` (port 0: an ephemeral port). Raises OSError."""
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.bind((host, port))
        except OSError:
            sock.close()
            raise
        return cls(sock, on_datagram, on_error)

    def _readable(self) -> None:
        self.drain(self.BATCH)

    def drain(self, limit: int = 1 << 30) -> int:
        """Read and hand on every datagram queued now (at most ``limit``); return how many."""
        n = 0
        errors = 0
        recv = self.sock.recvfrom
        while n < limit and not self._closed:
            try:
                data, addr = recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:  # e.g. ECONNREFUSED after an ICMP port unreachable
                if self.on_error is not None:
                    self.on_error(exc)
                errors += 1
                if errors > 16:
                    break
                continue
            n += 1
            self.on_datagram(data, addr)
        return n

    def sendto(self, data: bytes, addr: tuple) -> bool:
        """Send one datagram; never blocks. False if it could not be sent (a full send buffer,
        an unreachable address): UDP gives no delivery promise, so the caller only counts it.
        While :meth:`hold` is on, the packet is queued (True) and goes out with :meth:`flush`."""
        held = self._held
        if held is not None:
            q = held.get(addr)
            if q is None:
                held[addr] = [data]
            else:
                q.append(data)
            return True
        try:
            self.sock.sendto(data, addr)
        except OSError:
            return False
        return True

    def hold(self) -> None:
        """Queue what is sent until :meth:`flush`: then the packets for each address go out
        coalesced, as few datagrams of at most :data:`MAX_DATAGRAM` bytes as keep their order
        (MAVLink readers take several frames per datagram). Lockstep uses it: one datagram per
        destination and step instead of one per message, and so far fewer system calls and
        wake-ups. Nested holds are one."""
        if self._held is None:
            self._held = {}

    def flush(self) -> None:
        """End :meth:`hold`: send what it queued, destinations in the order first used."""
        held, self._held = self._held, None
        if not held:
            return
        send = self.sock.sendto
        for addr, packets in held.items():
            chunk: list[bytes] = []
            size = 0
            for data in packets:
                if chunk and size + len(data) > MAX_DATAGRAM:
                    try:
                        send(b"".join(chunk), addr)
                    except OSError:
                        pass
                    chunk, size = [], 0
                chunk.append(data)
                size += len(data)
            try:
                send(b"".join(chunk) if len(chunk) > 1 else chunk[0], addr)
            except OSError:
                pass

    def getsockname(self) -> tuple:
        return self.sock.getsockname()

    def is_closing(self) -> bool:
        return self._closed

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            try:
                self._loop.remove_reader(self.sock.fileno())
            except (ValueError, RuntimeError):  # the loop is already closed
                pass
            self.sock.close()


class Link(ABC):
    """Base class: decode incoming bytes, hand each message to ``handler(msg, raw)``."""

    def __init__(self, endpoint: Endpoint, handler: Handler, name: str) -> None:
        self.endpoint = endpoint
        self.handler = handler
        self.name = name
        self.stats = RxStats()
        self.decoder = FrameDecoder(None, self.stats)
        self.send_errors = 0
        self.sent = 0
        self._handler_errors_seen: set[str] = set()
        #: links whose output is held (:meth:`hold`) while one datagram received here is
        #: handled, flushed in this order afterwards: what the handlers send goes out in as
        #: few datagrams as possible (the lockstep node: swarm, then autopilot with the echo)
        self.batch: tuple[Link, ...] = ()
        #: message ids the handler reads (None: all); others are not decoded
        #: (:meth:`FrameDecoder.decode`)
        self.only: frozenset[int] | None = None

    def _decode(self, data: bytes) -> list:
        if len(_SHARED) >= _SHARED_MAX:
            _SHARED.clear()
        return valid(self.decoder.decode(data, _SHARED, self.only))

    def _feed(self, data: bytes) -> None:
        batch = self.batch
        for link in batch:
            link.hold()
        try:
            for msg, raw in self._decode(data):
                try:
                    self.handler(msg, raw)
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
            print(f"mfswarm onboard: {self.name} link: handling {kind} failed: {exc!r} "
                  "(message dropped; more are counted in handler_errors)", file=sys.stderr,
                  flush=True)

    @abstractmethod
    async def open(self) -> None:
        """Open the link (bind or connect); MfswarmError if impossible."""

    def drain(self) -> int:
        """Handle every datagram queued on the link now, synchronously (UDP links; others
        return 0). The lockstep node calls it on each tick (docs/mavsim.md, "Lockstep")."""
        return 0

    @abstractmethod
    def send(self, data: bytes) -> None:
        """Send one packet (never blocks; failures are counted in ``send_errors``)."""

    def close(self) -> None:  # noqa: B027 - optional hook, most links have nothing to free
        """Release the link."""


class UdpLink(Link):
    """A UDP endpoint (see the module docstring for udpin vs udpout)."""

    def __init__(self, endpoint: Endpoint, handler: Handler, name: str) -> None:
        super().__init__(endpoint, handler, name)
        self.transport: DatagramSocket | None = None
        self.peer: tuple[str, int] | None = (
            (endpoint.host, endpoint.port) if endpoint.kind == "udpout" else None)

    async def open(self) -> None:
        ep = self.endpoint
        try:
            if ep.kind == "udpout":
                info = socket.getaddrinfo(ep.host, ep.port, type=socket.SOCK_DGRAM)
                self.peer = info[0][4][:2]
                local = "::" if info[0][0] == socket.AF_INET6 else "0.0.0.0"
                self.transport = DatagramSocket.bind(local, 0, self._received, self._error)
            else:
                self.transport = DatagramSocket.bind(ep.host, ep.port, self._received,
                                                     self._error)
        except OSError as exc:
            raise MfswarmError(f"{self.name} link {ep}: cannot open ({exc.strerror or exc}); "
                               "check the address, or whether another program uses the port"
                               ) from None

    def _received(self, data: bytes, addr) -> None:  # noqa: ANN001
        if self.endpoint.kind == "udpin":
            self.peer = addr
        self._feed(data)

    def _error(self, exc: Exception) -> None:
        self.send_errors += 1

    def drain(self) -> int:
        return self.transport.drain() if self.transport is not None else 0

    def hold(self) -> None:
        if self.transport is not None:
            self.transport.hold()

    def flush(self) -> None:
        if self.transport is not None:
            self.transport.flush()

    def send(self, data: bytes) -> None:
        if self.transport is None or self.peer is None:
            return
        if self.transport.sendto(data, self.peer):
            self.sent += 1
        else:
            self.send_errors += 1

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()


class _McastHub:
    """One socket per (group, port, iface) in the process, shared by its multicast links."""

    hubs: dict[tuple[str, int, str], _McastHub] = {}

    def __init__(self) -> None:
        self.links: list[McastLink] = []
        self.transport: DatagramSocket | None = None
        self.decoder_stats = RxStats()
        self.decoder = FrameDecoder(None, self.decoder_stats)

    @classmethod
    async def get(cls, ep: Endpoint) -> _McastHub:
        key = (ep.host, ep.port, ep.iface)
        hub = cls.hubs.get(key)
        if hub is not None and hub.transport is not None:
            return hub
        hub = cls.hubs[key] = cls()
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if hasattr(socket, "SO_REUSEPORT"):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        sock.bind(("", ep.port))
        iface = socket.inet_aton(ep.iface)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                        socket.inet_aton(ep.host) + iface)
        if ep.iface != "0.0.0.0":
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, iface)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        hub.transport = DatagramSocket(sock, hub.datagram_received, hub._error)
        return hub

    def _error(self, exc: Exception) -> None:
        self.decoder_stats.bad_frames += 1  # a receive error (ICMP and the like): counted only

    def datagram_received(self, data: bytes, addr) -> None:  # noqa: ANN001
        msgs = valid(self.decoder.decode(data))
        for link in list(self.links):
            st = link.stats
            st.datagrams += 1
            st.packets += len(msgs)
            for msg, raw in msgs:
                try:
                    link.handler(msg, raw)
                except Exception as exc:  # noqa: BLE001
                    link._handler_failed(msg, exc)

    def remove(self, link: McastLink) -> None:
        if link in self.links:
            self.links.remove(link)
        if not self.links and self.transport is not None:
            self.transport.close()
            self.transport = None


class McastLink(Link):
    """A member of a multicast group (see the module docstring)."""

    def __init__(self, endpoint: Endpoint, handler: Handler, name: str) -> None:
        super().__init__(endpoint, handler, name)
        self.hub: _McastHub | None = None

    async def open(self) -> None:
        try:
            self.hub = await _McastHub.get(self.endpoint)
        except OSError as exc:
            raise MfswarmError(f"{self.name} link {self.endpoint}: cannot join the group "
                               f"({exc.strerror or exc}); check the interface address") from None
        self.hub.links.append(self)

    def send(self, data: bytes) -> None:
        hub = self.hub
        if hub is None or hub.transport is None:
            return
        if hub.transport.sendto(data, (self.endpoint.host, self.endpoint.port)):
            self.sent += 1
        else:
            self.send_errors += 1

    def drain(self) -> int:
        hub = self.hub
        return hub.transport.drain() if hub is not None and hub.transport is not None else 0

    def hold(self) -> None:
        if self.hub is not None and self.hub.transport is not None:
            self.hub.transport.hold()

    def flush(self) -> None:
        if self.hub is not None and self.hub.transport is not None:
            self.hub.transport.flush()

    def close(self) -> None:
        if self.hub is not None:
            self.hub.remove(self)
            self.hub = None


class SerialLink(Link):
    """A serial port via pyserial (through pymavlink), read in a daemon thread."""

    def __init__(self, endpoint: Endpoint, handler: Handler, name: str) -> None:
        super().__init__(endpoint, handler, name)
        self._port = None
        self._stop = threading.Event()
        from pymavlink.dialects.v20 import common as mavlink

        # a serial stream has no packet boundaries: pymavlink's streaming parser keeps partial
        # frames between chunks
        self._parser = mavlink.MAVLink(None, 0, 0)
        self._parser.robust_parsing = True

    def _feed(self, data: bytes) -> None:
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - hostile bytes
            self.stats.bad_frames += 1
            return
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.stats.garbage_bytes += len(msg.get_msgbuf() or b"")
                continue
            self.stats.packets += 1
            try:
                self.handler(msg, bytes(msg.get_msgbuf()))
            except Exception as exc:  # noqa: BLE001
                self._handler_failed(msg, exc)

    async def open(self) -> None:
        try:
            import serial  # pyserial, a pymavlink dependency for serial links
        except ImportError:
            raise MfswarmError(f"{self.name} link {self.endpoint}: serial links need pyserial "
                               "(pip install pyserial)") from None
        try:
            self._port = serial.Serial(self.endpoint.host, self.endpoint.baud, timeout=0.1)
        except (OSError, serial.SerialException) as exc:
            raise MfswarmError(f"{self.name} link {self.endpoint}: cannot open ({exc})") from None
        loop = asyncio.get_running_loop()

        def reader() -> None:
            while not self._stop.is_set():
                try:
                    data = self._port.read(512)
                except Exception:  # noqa: BLE001 - unplugged, or closed by close(): link gone
                    break
                if data and not self._stop.is_set():
                    try:
                        loop.call_soon_threadsafe(self._feed, data)
                    except RuntimeError:  # the event loop has closed
                        break

        threading.Thread(target=reader, name=f"{self.name}-serial", daemon=True).start()

    def send(self, data: bytes) -> None:
        try:
            self._port.write(data)
            self.sent += 1
        except Exception:  # noqa: BLE001
            self.send_errors += 1

    def close(self) -> None:
        self._stop.set()
        if self._port is not None:
            self._port.close()


def make_link(url: str, handler: Handler, name: str) -> Link:
    """A link for connection string ``url`` (not yet open: ``await link.open()``)."""
    ep = parse_url(url, f"--{name}")
    cls = {"serial": SerialLink, "udpmcast": McastLink}.get(ep.kind, UdpLink)
    return cls(ep, handler, name)
