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
    #: well-formed frames passed on undecoded (not in the decoder's ``decode_ids``)
    skipped: int = 0
    by_type: dict[str, int] = field(default_factory=dict)

    def count(self, msg: mavlink.MAVLink_message) -> None:
        """Count one accepted, decoded message (``packets`` and ``by_type``)."""
        self.packets += 1
        t = msg.get_type()
        self.by_type[t] = self.by_type.get(t, 0) + 1

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["by_type"] = dict(sorted(self.by_type.items()))
        return d


class FrameDecoder:
    """Splits datagrams into MAVLink messages: the one MAVLink frame splitter of mfswarm (the
    simulator, the onboard nodes and the ground station all use it).

    Args:
        signing_key: 32-byte secret; when given, every incoming message must carry a valid
            MAVLink 2 signature (monotonic timestamps per link/sysid/compid, replay-protected)
            except ``RADIO_STATUS``; others are rejected and counted.
        stats: counters to update.
        decode_ids: message ids to decode (None: all). Frames with other ids are returned
            undecoded, as ``(None, frame)``, and counted in ``stats.skipped``: a receiver that
            only records them (the ground station's .tlog with hundreds of vehicles) saves the
            decode. Their CRC is not checked (pymavlink checks it while decoding); their
            signature is, when ``signing_key`` is given.
    """

    def __init__(self, signing_key: bytes | None, stats: RxStats,
                 decode_ids: frozenset[int] | None = None) -> None:
        self.mav = mavlink.MAVLink(None, 0, 0)
        self.mav.robust_parsing = True
        self.stats = stats
        self.signing_key = signing_key
        self.decode_ids = decode_ids
        self.streams: dict[tuple[int, int, int], int] = {}  # (link, sysid, compid) -> timestamp
        self.newest = 0

    def decode(self, data: bytes) -> list[tuple[mavlink.MAVLink_message | None, bytes]]:
        """All well-formed frames in ``data`` with their raw bytes, in order: the decoded
        message, ``None`` for a frame outside ``decode_ids``, or the rejected marker (drop those
        with :func:`valid`)."""
        st = self.stats
        st.datagrams += 1
        st.bytes += len(data)
        out: list[tuple[mavlink.MAVLink_message | None, bytes]] = []
        ids = self.decode_ids
        n = len(data)
        i = 0
        garbage = 0
        while i < n:
            b = data[i]
            if b == V2 and n - i >= 12:
                flen = 12 + data[i + 1] + (13 if data[i + 2] & IFLAG_SIGNED else 0)
                if data[i + 2] & ~IFLAG_SIGNED:
                    flen = 0
                msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
            elif b == V1 and n - i >= 8:
                flen = 8 + data[i + 1]
                msgid = data[i + 5]
            else:
                flen = 0
            if flen and i + flen <= n:
                frame = data[i:i + flen]
                if ids is not None and msgid not in ids:
                    out.append((self._skip_frame(frame, msgid), frame))
                    i += flen
                    continue
                msg = self._decode_frame(frame)
                if msg is not None:
                    out.append((msg, frame))
                    i += flen
                    continue
            garbage += 1
            i += 1
        st.garbage_bytes += garbage
        return out

    def _skip_frame(self, frame: bytes, msgid: int) -> None | _Rejected:
        """None (pass on undecoded), or the rejected marker if signing refuses ``frame``."""
        if self._refused(frame, msgid):
            return _REJECTED
        self.stats.skipped += 1
        return None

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
        if self._refused(frame, msg.get_msgId()):
            return _REJECTED
        st.count(msg)
        return msg

    def _refused(self, frame: bytes, msg_id: int) -> bool:
        """True (and counted) if signing is on and refuses ``frame``. A well-formed but refused
        frame is not garbage: it is consumed."""
        if self.signing_key is None:
            return False
        verdict = self._check_signature(frame, msg_id)
        if verdict is None:
            return False
        if verdict == "unsigned":
            self.stats.unsigned_rejected += 1
        else:
            self.stats.bad_signature_rejected += 1
        return True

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


class StreamDecoder:
    """MAVLink messages from a byte stream (a serial port), which has no packet boundaries:
    pymavlink's streaming parser keeps partial frames between chunks, which
    :class:`FrameDecoder` (one datagram at a time) cannot. Counts into ``stats`` like it."""

    def __init__(self, stats: RxStats) -> None:
        self._parser = mavlink.MAVLink(None, 0, 0)
        self._parser.robust_parsing = True
        self.stats = stats

    def decode(self, chunk: bytes) -> list[tuple[mavlink.MAVLink_message, bytes]]:
        """The messages completed by ``chunk``, with their raw frame bytes, in order."""
        st = self.stats
        st.bytes += len(chunk)
        try:
            msgs = self._parser.parse_buffer(chunk) or []
        except Exception:  # noqa: BLE001 - hostile bytes
            st.bad_frames += 1
            return []
        out = []
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                st.garbage_bytes += len(msg.get_msgbuf() or b"")
                continue
            st.count(msg)
            out.append((msg, bytes(msg.get_msgbuf())))
        return out


class _Rejected(mavlink.MAVLink_message):
    """Marker for a well-formed frame that is refused (bad signature, unknown id)."""

    def __init__(self) -> None:
        super().__init__(-1, "REJECTED")


_REJECTED = _Rejected()


def frame_header(frame: bytes) -> tuple[int, int, int, int]:
    """(seq, sysid, compid, msgid) of a MAVLink 2 or 1 frame as split by :class:`FrameDecoder`
    (no validation: the frame's length and magic byte are already checked)."""
    if frame[0] == V2:
        return frame[4], frame[5], frame[6], frame[7] | (frame[8] << 8) | (frame[9] << 16)
    return frame[2], frame[3], frame[4], frame[5]


def valid(messages: list[tuple[mavlink.MAVLink_message | None, bytes]]) -> list:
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
