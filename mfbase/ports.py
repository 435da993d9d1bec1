"""The simulator's UDP port plan; in the base layer so that the simulator, the onboard node
(``--sim N``) and the GCS share one rule.

With the default base 14600:

* ``swarm_port(base)`` = base = 14600: the swarm radio (one port for the whole swarm);
* ``autopilot_port(sysid, base)`` = base + sysid = 14601 .. 14850: vehicle ``sysid``'s own
  autopilot port. Its onboard computer (and anything else) sends MAVLink there; the vehicle
  answers to the sender's address and streams its telemetry to every address that has sent it a
  valid packet. The vehicle also sends its GCS telemetry *from* this socket to every ``--gcs``
  endpoint, like PX4 SITL.
* the GCS port (default 14550) lies below ``base`` and is never used by the simulator for listening.

No two of these collide for 1..250 vehicles as long as ``base`` > the GCS ports or
``base + 250`` < them; :func:`check_plan` enforces that.
"""

from __future__ import annotations

from mfbase.errors import MfswarmError

DEFAULT_PORT_BASE = 14600
DEFAULT_GCS_PORT = 14550
MAX_VEHICLES = 250


def swarm_port(base: int = DEFAULT_PORT_BASE) -> int:
    """UDP port of the swarm radio."""
    return base


def autopilot_port(sysid: int, base: int = DEFAULT_PORT_BASE) -> int:
    """UDP port of vehicle ``sysid``'s autopilot (1 <= sysid <= 250)."""
    if not 1 <= sysid <= MAX_VEHICLES:
        raise ValueError(f"sysid must be in 1..{MAX_VEHICLES}, got {sysid}")
    return base + sysid


def check_plan(base: int, vehicles: int, gcs_ports: list[int] | tuple[int, ...] = ()) -> None:
    """Raise :class:`MfswarmError` if the plan for ``vehicles`` vehicles is impossible or
    overlaps a GCS port."""
    if not 1 <= vehicles <= MAX_VEHICLES:
        raise MfswarmError(f"--vehicles: must be in 1..{MAX_VEHICLES}, got {vehicles}")
    if not 1024 <= base <= 65535 - MAX_VEHICLES:
        raise MfswarmError(f"--port-base: must be in 1024..{65535 - MAX_VEHICLES}, got {base}; "
                           f"the plan uses base..base+{MAX_VEHICLES}")
    for p in gcs_ports:
        if base <= p <= base + vehicles:
            raise MfswarmError(f"--gcs port {p} collides with the simulator's ports "
                               f"{base}..{base + vehicles}; choose a --port-base above {p} or "
                               f"below {p - vehicles - 1}")
