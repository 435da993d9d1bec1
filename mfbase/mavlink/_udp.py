"""UDP sockets for MAVLink: a non-blocking datagram socket read in batches, and the multicast
membership set-up. The simulator's vehicle and radio ports, the onboard node's and the ground
station's links and the tests' client all use them."""

from __future__ import annotations

import asyncio
import socket
from collections.abc import Callable, Collection

#: Largest datagram :meth:`DatagramSocket.flush` makes of coalesced packets [bytes]: under the
#: 1472-byte UDP payload of a 1500-byte Ethernet MTU, so a coalesced datagram is never fragmented.
MAX_DATAGRAM = 1400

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
    loop (Linux, macOS; not Windows' proactor loop). ``serve=False``: no event loop at all, the
    owner calls :meth:`drain` (a synchronous client such as the tests' ground station).
    """

    #: datagrams read per reader wake-up before yielding to the event loop (fairness)
    BATCH = 256

    def __init__(self, sock: socket.socket, on_datagram: Callable[[bytes, tuple], None],
                 on_error: Callable[[Exception], None] | None = None, *,
                 serve: bool = True) -> None:
        sock.setblocking(False)
        self.sock = sock
        self.on_datagram = on_datagram
        self.on_error = on_error
        self._closed = False
        self._held: dict[tuple, list[bytes]] | None = None
        self._carry: dict[tuple, list[bytes]] = {}  # kept back by flush(keep=...)
        self._loop = asyncio.get_running_loop() if serve else None
        if self._loop is not None:
            self._loop.add_reader(sock.fileno(), self._readable)

    @classmethod
    def bind(cls, host: str, port: int, on_datagram: Callable[[bytes, tuple], None],
             on_error: Callable[[Exception], None] | None = None, *,
             serve: bool = True) -> DatagramSocket:
        """A socket bound to ``host:port`` (port 0: an ephemeral port). Raises OSError."""
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.bind((host, port))
        except OSError:
            sock.close()
            raise
        return cls(sock, on_datagram, on_error, serve=serve)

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
        if held is None and self._carry and addr in self._carry:
            held = self._carry  # held back by the last flush: keep the order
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
            self._held, self._carry = self._carry, {}

    def flush(self, keep: Collection[tuple] = ()) -> None:
        """End :meth:`hold`: send what it queued, destinations in the order first used; what is
        queued for an address in ``keep`` stays queued (later packets to it join it) and goes
        out with a later flush. Lockstep keeps a sleeping participant's datagrams until its
        next tick: one wake-up of the participant instead of one a step."""
        held, self._held = self._held, None
        if not held:
            return
        if keep:
            self._carry = {a: held.pop(a) for a in keep if a in held}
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
            if self._loop is not None:
                try:
                    self._loop.remove_reader(self.sock.fileno())
                except (ValueError, RuntimeError):  # the loop is already closed
                    pass
            self.sock.close()


def multicast_socket(group: str, port: int, iface: str = "0.0.0.0",
                     rcvbuf: int = 4 << 20) -> socket.socket:
    """A UDP socket that is a member of multicast ``group`` on ``port`` (blocking mode as
    created; :class:`DatagramSocket` makes it non-blocking).

    Several sockets of one host may join the same group and port (``SO_REUSEADDR`` /
    ``SO_REUSEPORT``): each receives every datagram. ``iface`` is the IPv4 address of the
    interface (``0.0.0.0``: the system's choice; ``127.0.0.1`` for one machine); what is sent
    loops back to the host's other members and stays on the local segment (TTL 1).
    ``rcvbuf`` [bytes] is the receive buffer asked for. Raises OSError.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if hasattr(socket, "SO_REUSEPORT"):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
        sock.bind(("", port))
        addr = socket.inet_aton(iface)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP,
                        socket.inet_aton(group) + addr)
        if iface != "0.0.0.0":
            sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, addr)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
    except OSError:
        sock.close()
        raise
    return sock
