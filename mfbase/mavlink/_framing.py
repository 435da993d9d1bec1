"""MAVLink framing: split bytes into frames, verify them (CRC, signature), decode, count.

The one splitter of mfswarm: the simulator, the onboard node, the ground station and the tests'
client all receive through :class:`FrameDecoder`. A datagram is parsed on its own (UDP keeps
packet boundaries), so a corrupt datagram can never desynchronise the next one; a serial stream
(``stream=True``) keeps an incomplete last frame until the rest arrives. Bytes that do not form a
valid frame are skipped one at a time and counted. Decoding is pymavlink's MAVLink 2 ``common``
dialect.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

V1 = mavlink.PROTOCOL_MARKER_V1  # 0xFE
V2 = mavlink.PROTOCOL_MARKER_V2  # 0xFD
IFLAG_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
#: Messages accepted unsigned on a signed link (the radio's own, as PX4 and ArduPilot do).
SIGNED_UNSIGNED_OK: frozenset[int] = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})
#: Timestamps of a stream first heard this far [10 µs] behind the newest one are replays.
_REPLAY_WINDOW = 6_000_000

#: One received frame: the decoded message (None when its id is outside ``decode_ids``) and its
#: raw bytes.
Frame = tuple["mavlink.MAVLink_message | None", bytes]


@dataclass
class LinkStats:
    """Counters of one link or decoder (all cumulative): mfswarm's one counter type.

    Receive: ``datagrams`` (or serial chunks) and their ``bytes``; ``packets`` accepted and
    decoded; ``skipped`` accepted but not decoded (outside ``decode_ids``); ``garbage_bytes``
    that formed no frame; ``bad_frames`` (CRC or decoder failure); ``unknown_msgid``;
    ``unsigned_rejected`` / ``bad_signature_rejected`` (signing); ``handler_errors`` (valid
    messages whose handler raised: a bug or absurd content, not a bad frame); ``by_type``
    (decoded packets per message name). Send: ``sent`` packets, ``sent_bytes``, ``send_errors``.
    """

    datagrams: int = 0
    bytes: int = 0
    packets: int = 0
    skipped: int = 0
    garbage_bytes: int = 0
    bad_frames: int = 0
    unknown_msgid: int = 0
    unsigned_rejected: int = 0
    bad_signature_rejected: int = 0
    handler_errors: int = 0
    sent: int = 0
    sent_bytes: int = 0
    send_errors: int = 0
    by_type: dict[str, int] = field(default_factory=dict)

    @property
    def frames(self) -> int:
        """Frames accepted, decoded or not."""
        return self.packets + self.skipped

    def as_dict(self) -> dict:
        d = dict(self.__dict__)
        d["by_type"] = dict(sorted(self.by_type.items()))
        return d


def frame_ids(frame: bytes) -> tuple[int, int, int, int]:
    """``(sysid, compid, seq, msgid)`` from the header of a MAVLink 1 or 2 frame."""
    if frame[0] == V2:
        return frame[5], frame[6], frame[4], frame[7] | (frame[8] << 8) | (frame[9] << 16)
    return frame[3], frame[4], frame[2], frame[5]


def frame_sysid(frame: bytes) -> int:
    """The source sysid in the header of a MAVLink 1 or 2 frame."""
    return frame[5] if frame[0] == V2 else frame[3]


_GARBAGE, _REFUSED = object(), object()  # what _accept says of a frame it does not deliver


class FrameDecoder:
    """Splits datagrams (or a serial stream) into MAVLink messages.

    Args:
        signing_key: 32-byte secret; when given, every incoming message must carry a valid
            MAVLink 2 signature (monotonic timestamps per link/sysid/compid, replay-protected)
            except ``RADIO_STATUS``; others are refused and counted.
        stats: counters to update (default: a new :class:`LinkStats`).
        decode_ids: message ids to decode (None: all); a frame of another id is passed over by
            the length in its header, undecoded (CRC not checked), and counted as ``skipped``.
            A node reading a few of its autopilot's messages, or a ground station recording
            hundreds of vehicles' telemetry but showing a few messages, saves the decoding.
        keep_skipped: deliver the skipped frames as ``(None, frame)`` (the ground station
            records them) instead of dropping them.
        stream: the input is a byte stream (serial), not datagrams: an incomplete frame at the
            end of a chunk is kept and completed by the next chunk.
        cache: frame bytes -> decoded message, shared by decoders that see the same frames
            (ignored under signing, whose replay check is per decoder): a frame seen before is
            not decoded again, only counted. Its messages are shared: do not mutate them. The
            owner bounds its size.
    """

    def __init__(self, signing_key: bytes | None = None, stats: LinkStats | None = None, *,
                 decode_ids: frozenset[int] | None = None, keep_skipped: bool = False,
                 stream: bool = False, cache: dict | None = None) -> None:
        self.mav = mavlink.MAVLink(None, 0, 0)
        self.mav.robust_parsing = True
        self.stats = LinkStats() if stats is None else stats
        self.signing_key = signing_key
        self.decode_ids = decode_ids
        self.keep_skipped = keep_skipped
        self.stream = stream
        self.cache = cache if signing_key is None else None
        self._pending = b""
        self.streams: dict[tuple[int, int, int], int] = {}  # (link, sysid, compid) -> timestamp
        self.newest = 0

    def decode(self, data: bytes) -> list[Frame]:
        """Every accepted frame in ``data`` as ``(message, raw frame bytes)``, in order.

        The message is None only for skipped ids kept by ``keep_skipped``; refused frames (bad
        signature, unknown id) are consumed and counted, not returned."""
        st = self.stats
        st.datagrams += 1
        st.bytes += len(data)
        if self._pending:
            data = self._pending + data
            self._pending = b""
        out: list[Frame] = []
        ids = self.decode_ids
        cache = self.cache
        n = len(data)
        i = 0
        garbage = 0
        while i < n:
            b = data[i]
            if b == V2:
                if n - i < 12:
                    flen = -1
                else:
                    flags = data[i + 2]
                    flen = 0 if flags & ~IFLAG_SIGNED else (
                        12 + data[i + 1] + (13 if flags & IFLAG_SIGNED else 0))
            elif b == V1:
                flen = 8 + data[i + 1] if n - i >= 8 else -1
            else:
                flen = 0
            if flen and (flen < 0 or i + flen > n):
                if self.stream:  # the rest of this frame comes with the next chunk
                    self._pending = data[i:]
                    break
                flen = 0
            if flen:
                if ids is not None:
                    mid = (data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16) if b == V2 \
                        else data[i + 5]
                    if mid not in ids:
                        if self.keep_skipped:
                            frame = data[i:i + flen]
                            if self.signing_key is not None and not self._signed_ok(frame, mid):
                                i += flen
                                continue
                            out.append((None, frame))
                        st.skipped += 1
                        i += flen
                        continue
                frame = data[i:i + flen]
                got = cache.get(frame) if cache is not None else None
                if got is not None:
                    self._count(got)
                else:
                    got = self._accept(frame)
                    if cache is not None and got is not _GARBAGE:
                        cache[frame] = got
                if got is not _GARBAGE:
                    if got is not _REFUSED:
                        out.append((got, frame))
                    i += flen
                    continue
            garbage += 1
            i += 1
        st.garbage_bytes += garbage
        return out

    def _accept(self, frame: bytes):  # noqa: ANN202 - a message, _GARBAGE or _REFUSED
        try:
            msg = self.mav.decode(bytearray(frame))
        except Exception:  # noqa: BLE001 - any decoder failure on hostile input is garbage
            self.stats.bad_frames += 1
            return _GARBAGE
        if isinstance(msg, mavlink.MAVLink_unknown):
            self.stats.unknown_msgid += 1
            return _REFUSED  # cached as such (only without signing): counted on each hit
        if self.signing_key is not None and not self._signed_ok(frame, msg.get_msgId()):
            return _REFUSED  # a well-formed but refused frame is not garbage: consumed, counted
        self._count(msg)
        return msg

    def _count(self, msg) -> None:  # noqa: ANN001
        """Count a decoded (or cached) message in the stats."""
        st = self.stats
        if msg is _REFUSED:
            st.unknown_msgid += 1
            return
        st.packets += 1
        t = msg.get_type()
        st.by_type[t] = st.by_type.get(t, 0) + 1

    def _signed_ok(self, frame: bytes, msg_id: int) -> bool:
        """Whether ``frame`` is acceptable under signing; a refusal is counted."""
        verdict = self._check_signature(frame, msg_id)
        if verdict is None:
            return True
        if verdict == "unsigned":
            self.stats.unsigned_rejected += 1
        else:
            self.stats.bad_signature_rejected += 1
        return False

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
        if last is None and ts + _REPLAY_WINDOW < self.newest:  # a new stream > 1 min behind
            return "replay"
        self.streams[key] = ts
        self.newest = max(self.newest, ts)
        return None
