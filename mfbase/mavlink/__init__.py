"""mfswarm's one MAVLink layer, shared by the simulator, the onboard node, the ground station and
the tests: framing with the signing check and one counter type, the sequence-numbered encoder
with field clipping, signing-key files, connection strings, UDP / multicast / serial links and
telemetry logs. MAVLink 2, pymavlink's ``common`` dialect; constants come from pymavlink.

Public names are re-exported here from the private modules:

* framing (``_framing``): :class:`FrameDecoder`, :class:`LinkStats`, :func:`frame_ids`,
  :func:`frame_sysid`, ``V1``, ``V2``, ``IFLAG_SIGNED``, ``SIGNED_UNSIGNED_OK``;
* packing (``_encode``): :class:`Encoder`, :func:`clamp_fields`, ``INT_RANGES``,
  ``FLOAT32_MAX``;
* signing keys (``_keys``): :func:`read_signing_key`, :func:`load_signing_key`, ``KEY_FORMS``;
* connection strings (``_url``): :class:`Endpoint`, :func:`parse_url`, ``SERIAL_BAUDS``;
* sockets (``_udp``): :class:`DatagramSocket`, :func:`multicast_socket`;
* links (``_links``): :class:`Link`, :class:`UdpLink`, :class:`McastLink`, :class:`SerialLink`,
  :func:`make_link`, ``VEHICLE_SYSIDS``;
* telemetry logs (``_tlog``): :class:`TlogWriter`, :func:`read_tlog`, :class:`Tlog`,
  :class:`TlogError`.
"""

from ._encode import FLOAT32_MAX, INT_RANGES, Encoder, clamp_fields
from ._framing import (
    IFLAG_SIGNED,
    SIGNED_UNSIGNED_OK,
    V1,
    V2,
    Frame,
    FrameDecoder,
    LinkStats,
    frame_ids,
    frame_sysid,
)
from ._keys import KEY_FORMS, load_signing_key, read_signing_key
from ._links import VEHICLE_SYSIDS, Handler, Link, McastLink, SerialLink, UdpLink, make_link
from ._tlog import Tlog, TlogError, TlogWriter, read_tlog
from ._udp import DatagramSocket, multicast_socket
from ._url import SERIAL_BAUDS, Endpoint, parse_url

__all__ = [
    "FLOAT32_MAX", "IFLAG_SIGNED", "INT_RANGES", "KEY_FORMS", "SERIAL_BAUDS",
    "SIGNED_UNSIGNED_OK", "V1", "V2", "VEHICLE_SYSIDS", "DatagramSocket", "Encoder", "Endpoint",
    "Frame", "FrameDecoder", "Handler", "Link", "LinkStats", "McastLink", "SerialLink", "Tlog",
    "TlogError", "TlogWriter", "UdpLink", "clamp_fields", "frame_ids", "frame_sysid",
    "load_signing_key", "make_link", "multicast_socket", "parse_url", "read_signing_key",
    "read_tlog",
]
