"""mfswarm's base layer: what every mfswarm package needs, below ``onboard``, ``sim``,
``repertoires`` and ``gcs`` (which may all import it); it imports none of them.

Public names are re-exported here from private modules (pyribs style):

* :class:`MfswarmError`, the error every mfswarm part raises for bad input;
* :mod:`mfbase.autopilots`, the autopilot personalities (PX4, ArduPilot Copter: mode names and
  requests from pymavlink's tables) that the simulator, the onboard node and the GCS share;
* :mod:`mfbase.mavlink`, the one MAVLink layer (framing, signing check, counters, encoder, UDP /
  multicast / serial links, tlog files) that the simulator, the onboard node, the ground station
  and the tests share.
"""

from mfbase.errors import MfswarmError

__all__ = ["MfswarmError"]
