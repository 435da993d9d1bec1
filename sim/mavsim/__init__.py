"""``mfswarm sim``: a point-mass MAVLink simulator standing in for a swarm of PX4-style vehicles.

See ``docs/mavsim.md``. Public pieces: :class:`SimConfig`, :class:`World`, :func:`serve`, the port
plan (:func:`autopilot_port`, :func:`swarm_port`) and the area-frame/WGS84 conversions.
"""

from mfbase.geo import area_to_latlon, latlon_to_area
from mfbase.ports import DEFAULT_GCS_PORT, DEFAULT_PORT_BASE, autopilot_port, swarm_port

from .config import FaultSpec, SimConfig, parse_fault
from .world import World, serve

__all__ = ["DEFAULT_GCS_PORT", "DEFAULT_PORT_BASE", "FaultSpec", "SimConfig", "World",
           "area_to_latlon", "autopilot_port", "latlon_to_area", "parse_fault", "serve",
           "swarm_port"]
