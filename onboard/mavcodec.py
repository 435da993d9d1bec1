"""MAVLink framing for UDP datagrams: split, verify (CRC, signature) and decode; count garbage.

Every datagram is parsed on its own (UDP keeps packet boundaries), so a corrupt datagram can never
desynchronise the next one. Bytes that do not form a valid frame are skipped one at a time and
counted. Decoding uses pymavlink's MAVLink 2 ``common`` dialect.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from onboard.errors import MfswarmError

V1 = 0xFE
V2 = 0xFD
IFLAG_SIGNED = 0x01
SIGNED_UNSIGNED_OK: frozenset[int] = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})


@dataclass
class RxStats:
    """Receive counters (all cumulative)."""

    datagrams: int = 0
    bytes: int = 0
    packets: int = 0
    garbage_bytes: int = 0
    bad_frames: int = 0
    unknown_msgid: int = 0
    unsigned_rejected: int = 0
    bad_signature_rejected: int = 0
    by_type: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["by_type"] = dict(sorted(self.by_type.items()))
        return d


class FrameDecoder:
    """Splits datagrams into MAVLink messages.

    Args:
        signing_key: 32-byte secret; when given, every incoming message must carry a valid
            MAVLink 2 signature (monotonic timestamps per link/sysid/compid, replay-protected)
            except ``RADIO_STATUS``; others are rejected and counted.
        stats: counters to update.
    """

    def __init__(self, signing_key: bytes | None, stats: RxStats) -> None:
        self.mav = mavlink.MAVLink(None, 0, 0)
        self.mav.robust_parsing = True
        self.stats = stats
        self.signing_key = signing_key
        self.streams: dict[tuple[int, int, int], int] = {}  # (link, sysid, compid) -> timestamp
        self.newest = 0

    def decode(self, data: bytes) -> list[tuple[mavlink.MAVLink_message, bytes]]:
        """All valid messages in ``data`` with their raw frame bytes, in order."""
        st = self.stats
        st.datagrams += 1
        st.bytes += len(data)
        out: list[tuple[mavlink.MAVLink_message, bytes]] = []
        n = len(data)
        i = 0
        garbage = 0
        while i < n:
            b = data[i]
            if b == V2 and n - i >= 12:
                flen = 12 + data[i + 1] + (13 if data[i + 2] & IFLAG_SIGNED else 0)
                if data[i + 2] & ~IFLAG_SIGNED:
                    flen = 0
            elif b == V1 and n - i >= 8:
                flen = 8 + data[i + 1]
            else:
                flen = 0
            if flen and i + flen <= n:
                frame = data[i:i + flen]
                msg = self._decode_frame(frame)
                if msg is not None:
                    out.append((msg, frame))
                    i += flen
                    continue
            garbage += 1
            i += 1
        st.garbage_bytes += garbage
        return out

    def _decode_frame(self, frame: bytes) -> mavlink.MAVLink_message | None:
        st = self.stats
        try:
            msg = self.mav.decode(bytearray(frame))
        except Exception:  # noqa: BLE001 - any decoder failure on hostile input is garbage
            st.bad_frames += 1
            return None
        if isinstance(msg, mavlink.MAVLink_unknown):
            st.unknown_msgid += 1
            return _REJECTED
        if self.signing_key is not None:
            verdict = self._check_signature(frame, msg.get_msgId())
            if verdict is not None:
                # a well-formed but refused frame is not garbage: it is consumed and counted
                if verdict == "unsigned":
                    st.unsigned_rejected += 1
                else:
                    st.bad_signature_rejected += 1
                return _REJECTED
        st.packets += 1
        t = msg.get_type()
        st.by_type[t] = st.by_type.get(t, 0) + 1
        return msg


    def _check_signature(self, frame: bytes, msg_id: int) -> str | None:
        """None if ``frame`` is acceptable under signing, else ``unsigned``/``bad``/``replay``.

        The signature is verified before the replay state is touched, so a forged packet can
        never lock out the real sender (pymavlink's own check updates the timestamp first).
        """
        if frame[0] != V2 or not frame[2] & IFLAG_SIGNED:
            return None if msg_id in SIGNED_UNSIGNED_OK else "unsigned"
        sig = hashlib.sha256(self.signing_key + frame[:-6]).digest()[:6]
        if sig != frame[-6:]:
            return "bad"
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        key = (link_id, frame[5], frame[6])
        last = self.streams.get(key)
        if last is not None and ts <= last:
            return "replay"
        if last is None and ts + 6_000_000 < self.newest:  # a new stream > 1 min in the past
            return "replay"
        self.streams[key] = ts
        self.newest = max(self.newest, ts)
        return None


class _Rejected(mavlink.MAVLink_message):
    """Marker for a well-formed frame that is refused (bad signature, unknown id)."""

    def __init__(self) -> None:
        super().__init__(-1, "REJECTED")


_REJECTED = _Rejected()


def valid(messages: list[tuple[mavlink.MAVLink_message, bytes]]) -> list:
    """Drop rejected frames from :meth:`FrameDecoder.decode`'s output."""
    return [(m, f) for m, f in messages if m is not _REJECTED]


class Encoder:
    """Packs messages for one source (sysid, compid) with its own sequence number; signs them
    when a key is given (link id 0, pymavlink's timestamping)."""

    def __init__(self, sysid: int, compid: int, signing_key: bytes | None = None) -> None:
        self.mav = mavlink.MAVLink(None, sysid, compid)
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            import time

            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100000)

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        """MAVLink 2 bytes of ``msg``; advances the sequence number."""
        mav = self.mav
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf


def load_signing_key(path: str | Path) -> bytes:
    """Read a MAVLink 2 signing key.

    The file holds either exactly 32 raw bytes, or 64 hexadecimal characters, or a passphrase
    (any other text; key = SHA-256 of the stripped passphrase, as MAVProxy's ``signing setup``).
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise MfswarmError(f"--signing-key: cannot read {p}: {exc.strerror}; give a file with "
                           "32 raw bytes, 64 hex digits or a passphrase") from exc
    if len(raw) == 32:
        return raw
    text = raw.decode("utf-8", errors="replace").strip()
    if not text:
        raise MfswarmError(f"--signing-key: {p} is empty; put 64 hex digits or a passphrase in it")
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    return hashlib.sha256(text.encode()).digest()
