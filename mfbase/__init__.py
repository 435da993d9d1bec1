"""mfswarm's base layer: what every mfswarm package needs, below ``onboard``, ``sim``,
``repertoires`` and ``gcs`` (which may all import it); it imports none of them.

Public names are re-exported here from private modules (pyribs style):

* :class:`MfswarmError`, the error every mfswarm part raises for bad input;
* :class:`Scenario`, :class:`ScenarioError` and :func:`preset_path` (:mod:`mfbase.scenario`): the
  scenario schema, every constant of the model, with the shipped presets (``mfbase/scenarios/``);
* :func:`atomic_write`, :func:`write_json_atomic` (:mod:`mfbase.atomic`): the one atomic write;
* :func:`mfbase.version.software_version`, the installed version (``mfswarm --version``);
* :mod:`mfbase.geo` (area frame <-> WGS84), :mod:`mfbase.ports` (the simulator's port plan) and
  :mod:`mfbase.cliutil` (the commands' shared helpers);
* :mod:`mfbase.autopilots`, the autopilot personalities (PX4, ArduPilot Copter: mode names and
  requests from pymavlink's tables) that the simulator, the onboard node and the GCS share;
* :mod:`mfbase.mavlink`, the one MAVLink layer (framing, signing check, counters, encoder, UDP /
  multicast / serial links, tlog files) that the simulator, the onboard node, the ground station
  and the tests share.
"""

from mfbase.atomic import atomic_write, write_json_atomic
from mfbase.errors import MfswarmError
from mfbase.scenario import Scenario, ScenarioError, preset_path

__all__ = [
    "MfswarmError",
    "Scenario",
    "ScenarioError",
    "atomic_write",
    "preset_path",
    "write_json_atomic",
]
