"""MAVLink framing for UDP datagrams: split, verify (CRC, signature) and decode; count garbage.

Every datagram is parsed on its own (UDP keeps packet boundaries), so a corrupt datagram can never
desynchronise the next one. Bytes that do not form a valid frame are skipped one at a time and
counted. Decoding uses pymavlink's MAVLink 2 ``common`` dialect.
"""

from __future__ import annotations

import hashlib
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from mfbase.errors import MfswarmError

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
    #: valid messages whose handler raised (a bug or absurd content, not a bad frame)
    handler_errors: int = 0
    #: frames of message ids the reader does not read, passed over undecoded
    skipped: int = 0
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

    def decode(self, data: bytes, cache: dict | None = None,
               only: frozenset[int] | None = None
               ) -> list[tuple[mavlink.MAVLink_message, bytes]]:
        """All valid messages in ``data`` with their raw frame bytes, in order.

        ``cache`` (frame bytes -> decoded message, shared by decoders that see the same frames;
        ignored under signing, whose replay check is per decoder): a frame seen before is not
        decoded again, only counted. Its messages are shared: do not mutate them.
        ``only``: message ids the caller reads; a frame of another id is passed over by the
        length in its header, undecoded (counted in ``stats.skipped``)."""
        if self.signing_key is not None:
            cache = None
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
                if only is not None:
                    mid = (data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16) if b == V2 \
                        else data[i + 5]
                    if mid not in only:
                        st.skipped += 1
                        i += flen
                        continue
                frame = data[i:i + flen]
                msg = cache.get(frame) if cache is not None else None
                if msg is not None:
                    self._count(msg)
                else:
                    msg = self._decode_frame(frame)
                    if msg is not None and cache is not None:
                        cache[frame] = msg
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
        self._count(msg)
        return msg

    def _count(self, msg: mavlink.MAVLink_message) -> None:
        """Count a decoded (or cached) message in the stats."""
        st = self.stats
        if msg is _REJECTED:
            st.unknown_msgid += 1  # only unknown ids are cached as rejected (no signing)
            return
        st.packets += 1
        t = msg.get_type()
        st.by_type[t] = st.by_type.get(t, 0) + 1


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


#: Range of each MAVLink integer wire type.
INT_RANGES: dict[str, tuple[int, int]] = {
    "int8_t": (-(1 << 7), (1 << 7) - 1), "uint8_t": (0, (1 << 8) - 1),
    "int16_t": (-(1 << 15), (1 << 15) - 1), "uint16_t": (0, (1 << 16) - 1),
    "int32_t": (-(1 << 31), (1 << 31) - 1), "uint32_t": (0, (1 << 32) - 1),
    "int64_t": (-(1 << 63), (1 << 63) - 1), "uint64_t": (0, (1 << 64) - 1),
    "uint8_t_mavlink_version": (0, (1 << 8) - 1),
}
#: Largest finite float32 (MAVLink ``float``).
FLOAT32_MAX = 3.4028234663852886e38


def _clamp_value(v: object, ftype: str) -> object:
    """``v`` made packable as ``ftype``: integers clipped to the type's range (non-integral
    numbers rounded, NaN -> 0), finite floats beyond float32 to +-FLOAT32_MAX (inf and NaN stay:
    MAVLink floats carry them)."""
    rng = INT_RANGES.get(ftype)
    if rng is not None:
        if not isinstance(v, int):
            try:
                f = float(v)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                return 0
            if math.isnan(f):
                return 0
            v = rng[1] if f > rng[1] else rng[0] if f < rng[0] else int(round(f))
        return min(max(v, rng[0]), rng[1])
    if ftype == "float":
        try:
            f = float(v)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return 0.0
        if math.isfinite(f) and abs(f) > FLOAT32_MAX:
            return math.copysign(FLOAT32_MAX, f)
        return f
    return v


def clamp_fields(msg: mavlink.MAVLink_message) -> list[str]:
    """Clip every field of ``msg`` to its wire type, in place (see :func:`_clamp_value`).

    The one place that makes an out-of-range value packable: a simulated vehicle climbing at an
    absurd rate must send ``vz = 32767`` cm/s, not die in ``struct.pack``. Returns the names of
    the fields it changed (``[]``: the message was already packable)."""
    changed = []
    for name, ftype in zip(msg.fieldnames, msg.fieldtypes):
        v = getattr(msg, name)
        if isinstance(v, (bytes, bytearray, str)):
            continue
        if isinstance(v, (list, tuple)):
            new = [_clamp_value(x, ftype) for x in v]
            same = all(_same(a, b) for a, b in zip(new, v))
        else:
            new = _clamp_value(v, ftype)
            same = _same(new, v)
        setattr(msg, name, new)  # even when equal: 3.0 in an integer field becomes 3
        if not same:
            changed.append(name)
    return changed


def _same(a: object, b: object) -> bool:
    """Equal values, NaN equal to NaN."""
    try:
        return a == b or (math.isnan(a) and math.isnan(b))  # type: ignore[arg-type]
    except TypeError:
        return False


class Encoder:
    """Packs messages for one source (sysid, compid) with its own sequence number; signs them
    when a key is given (link id 0, pymavlink's timestamping).

    A field outside its wire type's range (e.g. ``GLOBAL_POSITION_INT.vz`` beyond int16) is
    clipped by :func:`clamp_fields` instead of raising; ``clamped`` counts them per
    ``MESSAGE.field``."""

    def __init__(self, sysid: int, compid: int, signing_key: bytes | None = None) -> None:
        self.mav = mavlink.MAVLink(None, sysid, compid)
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.sign_outgoing = True
            import time

            self.mav.signing.timestamp = int((time.time() - 1420070400) * 100000)
        self.clamped: dict[str, int] = {}

    def pack(self, msg: mavlink.MAVLink_message) -> bytes:
        """MAVLink 2 bytes of ``msg``; advances the sequence number. Out-of-range fields are
        clipped to their wire type (counted in ``clamped``)."""
        mav = self.mav
        try:
            buf = msg.pack(mav)
        except (struct.error, OverflowError, TypeError):
            # struct.pack runs before pymavlink touches the sequence or signing state
            for name in clamp_fields(msg):
                key = f"{msg.get_type()}.{name}"
                self.clamped[key] = self.clamped.get(key, 0) + 1
            buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return buf


#: The forms of a signing key file, as :func:`read_signing_key` names them.
KEY_FORMS = ("32 raw bytes", "64 hex digits", "passphrase")
_KEY_HINT = ("give a file with exactly 32 raw bytes, 64 hex digits, or a text passphrase "
             "(key = SHA-256 of the stripped text, as MAVProxy's 'signing setup')")


def read_signing_key(path: str | Path) -> tuple[bytes, str]:
    """Read a MAVLink 2 signing key and say which form the file held.

    The file holds exactly 32 raw bytes, or 64 hexadecimal characters (surrounding whitespace
    allowed), or a passphrase: UTF-8 text without control characters, key = SHA-256 of the
    stripped text (as MAVProxy's ``signing setup``). Anything else is refused rather than
    guessed: binary data of another length (a truncated or padded key would silently become
    a different key) and hex-digit text of the wrong length (a mistyped key).

    Returns:
        ``(key: 32 bytes, form: one of KEY_FORMS)``.
    Raises:
        MfswarmError: unreadable, empty or ambiguous file.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise MfswarmError(f"--signing-key: cannot read {p}: {exc.strerror}; {_KEY_HINT}"
                           ) from exc
    if len(raw) == 32:
        return raw, KEY_FORMS[0]
    try:
        text = raw.decode("utf-8").strip()
    except UnicodeDecodeError:
        text = None
    if text is None or any(ord(c) < 32 or ord(c) == 127 for c in text if c not in "\t\n\r"):
        raise MfswarmError(f"--signing-key: {p} holds {len(raw)} bytes of binary data, not a "
                           f"key (a truncated or padded raw key?); {_KEY_HINT}")
    if not text:
        raise MfswarmError(f"--signing-key: {p} is empty; {_KEY_HINT}")
    if all(c in "0123456789abcdefABCDEF" for c in text):
        if len(text) == 64:
            return bytes.fromhex(text), KEY_FORMS[1]
        if len(text) >= 32:
            raise MfswarmError(f"--signing-key: {p} holds {len(text)} hex digits; a hex key "
                               f"has exactly 64; {_KEY_HINT}")
    return hashlib.sha256(text.encode()).digest(), KEY_FORMS[2]


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte key of :func:`read_signing_key` (without the form)."""
    return read_signing_key(path)[0]
