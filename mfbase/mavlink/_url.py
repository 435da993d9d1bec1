"""Connection strings, pymavlink style: the one parser of mfswarm's links (the onboard node's
``--autopilot`` / ``--swarm``, the ground station's ``--connect`` / ``--swarm``, the simulator's
``--gcs``).

* ``udpout:HOST:PORT``: send to HOST:PORT from an ephemeral port; replies come back to it.
* ``udpin:HOST:PORT`` / ``udp:HOST:PORT``: listen on HOST:PORT (pymavlink's meaning of ``udp:``).
* ``udpmcast:GROUP:PORT[:IFACE]``: an IP multicast group; IFACE is the IPv4 address of the
  interface (default: the system's choice; ``127.0.0.1`` for one machine).
* ``serial:DEVICE[:BAUD]`` or ``/dev/tty...[:BAUD]``, ``/dev/tty...[,BAUD]`` / ``COM3[,BAUD]``: a
  serial port (default 57600 baud).
"""

from __future__ import annotations

import socket
from dataclasses import dataclass

from mfbase.errors import MfswarmError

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
