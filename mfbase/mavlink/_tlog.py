"""Telemetry logs (``.tlog``): writing them (the ground station records every packet) and
reading them back (the post-flight report and the replay).

A tlog is what mfswarm's ground station writes (:class:`TlogWriter`) and what MAVProxy,
QGroundControl and Mission Planner write: per packet an 8-byte big-endian timestamp [µs since the
Unix epoch] then the raw MAVLink 1 or 2 packet. Reading is pymavlink's own
(:class:`pymavlink.mavutil.mavlogfile`, whatever the file is called).

What is refused (:class:`TlogError`, one line naming the file and what it is instead): an empty
file, a file in which no MAVLink packet is found (random bytes, a zip/``.npz``, an ArduPilot
DataFlash ``.bin``), a file of which less than half is telemetry, and timestamps that are not
Unix times. What is a **warning** (:attr:`Tlog.warnings`), not a refusal: an incomplete last
packet (a log cut by power loss or a kill; everything before it is read) and corrupt bytes in
the middle (skipped, counted). A flight log is often cut short; refusing it would lose the
flight.
"""

from __future__ import annotations

import os
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mfbase.errors import MfswarmError

#: Timestamps outside these Unix times [s] (2000-01-01 .. 2100-01-01) are not a tlog's.
_T_MIN, _T_MAX = 946684800.0, 4102444800.0
#: The longest MAVLink packet (v2, 255-byte payload, signed) plus its timestamp [bytes].
MAX_RECORD = 8 + 280


class TlogError(MfswarmError):
    """The file is not a telemetry log we can read (the message says what it is and what to
    do)."""


@dataclass
class Tlog:
    """A telemetry log read into memory.

    Attributes:
        path: the file.
        times: Unix time [s] of each message (file order; not necessarily sorted).
        messages: the decoded pymavlink messages, same order as ``times``.
        size: file size [bytes].
        bad_bytes: corrupt bytes skipped in the middle of the file.
        tail_bytes: bytes of an incomplete last packet (ignored).
        warnings: one line each (the truncation, corrupt data), for the report and stderr.
    """

    path: Path
    times: list[float] = field(default_factory=list)
    messages: list[Any] = field(default_factory=list)
    size: int = 0
    bad_bytes: int = 0
    tail_bytes: int = 0
    warnings: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.messages)

    @property
    def start(self) -> float:
        """Unix time [s] of the first message."""
        return min(self.times)

    @property
    def end(self) -> float:
        return max(self.times)


class TlogWriter:
    """Append every MAVLink packet to a ``.tlog``: per packet an 8-byte big-endian timestamp [µs
    since the Unix epoch] followed by the raw packet bytes (the format pymavlink and MAVProxy
    read). Writes are buffered in memory; :meth:`flush` writes them out (call it from a timer).

    Raises:
        MfswarmError: the file cannot be opened for appending (naming ``--tlog``).
    """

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


def _what_is_it(head: bytes) -> str:
    """A guess at what a file that is not a tlog is, from its first bytes."""
    if head[:4] == b"PK\x03\x04":
        return "a zip archive (a repertoire .npz?)"
    if head[:2] == b"\xa3\x95":
        return ("an ArduPilot DataFlash log (.bin); use the telemetry log (.tlog) the ground "
                "station recorded")
    if head[:1] in (b"\xfd", b"\xfe"):
        return "a raw MAVLink stream without timestamps, not a .tlog"
    if head[:1] in (b"{", b"#") or head[:6].isascii() and head[:6].isalnum():
        return "a text file (an audit log .jsonl? give the .tlog beside it)"
    return "not MAVLink telemetry"


def read_tlog(path: str | os.PathLike[str]) -> Tlog:
    """Read every MAVLink message of a tlog (see the module docstring for what is refused).

    Raises:
        TlogError: missing, unreadable, empty or foreign file.
    """
    from pymavlink import mavutil

    p = Path(path)
    try:
        size = p.stat().st_size
        with open(p, "rb") as f:
            head = f.read(16)
    except FileNotFoundError:
        raise TlogError(f"{p}: no such file") from None
    except OSError as exc:
        raise TlogError(f"{p}: cannot read it ({exc.strerror})") from None
    if p.is_dir():
        raise TlogError(f"{p} is a directory; give a .tlog file")
    if size == 0:
        raise TlogError(f"{p} is empty: no telemetry was recorded")
    log = Tlog(p, size=size)
    mlog = mavutil.mavlogfile(str(p), robust_parsing=True)
    good_end = 0  # file offset after the last complete good packet
    good_bytes = 0
    try:
        while True:
            try:
                m = mlog.recv_msg()
            except Exception:  # noqa: BLE001 - pymavlink on hostile bytes: count and go on
                log.bad_bytes += 1
                continue
            if m is None:
                break
            if m.get_type() == "BAD_DATA":
                log.bad_bytes += len(m.data) if hasattr(m, "data") else 1
                continue
            good_end = mlog.f.tell()
            good_bytes += 8 + len(m.get_msgbuf())
            log.times.append(float(m._timestamp))
            log.messages.append(m)
    finally:
        mlog.close()
    if not log.messages:
        raise TlogError(f"{p}: no MAVLink packet in its {size} bytes: {_what_is_it(head)}. "
                        "mfswarm reads telemetry logs (.tlog) as written by 'mfswarm gcs', "
                        "MAVProxy, QGroundControl or Mission Planner")
    if good_bytes < 0.5 * size:
        raise TlogError(f"{p}: only {100 * good_bytes / size:.0f} % of it is MAVLink telemetry "
                        f"({len(log.messages)} packets): {_what_is_it(head)}, or badly corrupt")
    bad_t = sum(not _T_MIN <= t <= _T_MAX for t in log.times)
    if bad_t > 0.5 * len(log.times):
        raise TlogError(f"{p}: its timestamps are not Unix times ({bad_t} of "
                        f"{len(log.times)}): {_what_is_it(head)}")
    if bad_t:
        keep = [k for k, t in enumerate(log.times) if _T_MIN <= t <= _T_MAX]
        log.times = [log.times[k] for k in keep]
        log.messages = [log.messages[k] for k in keep]
        log.warnings.append(f"{bad_t} packets with impossible timestamps dropped")
    tail = size - good_end
    if 0 < tail <= MAX_RECORD:
        log.tail_bytes = tail
        log.bad_bytes = max(0, log.bad_bytes - tail)
        log.warnings.append(f"the log ends in an incomplete packet ({tail} bytes; cut off by "
                            "power loss or a kill?): ignored, everything before it is read")
    if log.bad_bytes:
        log.warnings.append(f"{log.bad_bytes} corrupt bytes skipped inside the log")
    return log
