"""What an :class:`onboard.node.OnboardNode` hears and routes: its autopilot's messages (its
own state, the lockstep ticks, the traffic to forward to the swarm under :data:`FORWARD_HZ`) and
the swarm's (other vehicles' positions and RSS readings, a ground station's HEARTBEAT, commands,
and what targets its vehicle, relayed to the autopilot).

A mixin of :class:`~onboard.node.OnboardNode`, split from it (issue 14: files stay near 500
lines); it updates the node's tracks, samples, coverage counts and status. Positions in the area
frame [m], times in the node's simulated seconds (:meth:`OnboardNode.now`).
"""

from __future__ import annotations

import time

from mfbase.autopilots import of_heartbeat
from mfbase.geo import latlon_to_area
from mfbase.mavlink import Encoder
from onboard._node_defs import GCS_SYSID, ONBOARD_COMPID, M, Track
from onboard.coverage import enter_cell
from onboard.rng import rng_from_seed


class RoutingMixin:
    """Receiving on both links and routing between them."""

    def _adopt_sysid(self, sysid: int) -> None:
        if self.sysid is None and 1 <= sysid <= 250:
            self.sysid = sysid
            self.enc = Encoder(sysid, ONBOARD_COMPID)
            self.rng = rng_from_seed(self.cfg.seed, sysid, ONBOARD_COMPID)

    def _position(self, msg) -> tuple[float, float, float]:  # noqa: ANN001
        """Area-frame (x, y, altitude) [m] of a GLOBAL_POSITION_INT. The result is cached on the
        message: nodes of one process share decoded swarm messages (see mfbase.mavlink)."""
        a = self.scn.area
        key = (a.origin_lat_deg, a.origin_lon_deg)
        cached = getattr(msg, "_mf_area", None)
        if cached is not None and cached[0] == key:
            return cached[1]
        x, y = latlon_to_area(msg.lat * 1e-7, msg.lon * 1e-7, a.origin_lat_deg, a.origin_lon_deg)
        out = (x, y, msg.relative_alt * 1e-3)
        msg._mf_area = (key, out)
        return out

    def _update_track(self, sysid: int, x: float, y: float, alt: float, t: float) -> Track:
        tr = self.tracks.get(sysid)
        if tr is None:
            tr = self.tracks[sysid] = Track(x, y, alt, t)
        tr.x, tr.y, tr.alt, tr.heard = x, y, alt, t
        # an entry into a cell (MODEL 4.1), for every vehicle seen
        if enter_cell(x, y, self.scn.cell_size_m, self.counts, tr.cell, 0) and \
                sysid == self.sysid:
            self.new_cell = True
        return tr

    def _on_autopilot(self, msg, raw: bytes) -> None:  # noqa: ANN001
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if comp == 1 and self.sysid is None and msg.get_type() in ("HEARTBEAT", "SYSTEM_TIME"):
            self._adopt_sysid(src)
        if self.cfg.lockstep and comp == 1 and src == self.sysid and msg.get_type() == \
                "SYSTEM_TIME":
            self._on_tick(msg)
            return
        if comp != 1 or src != self.sysid:
            # forwarded by the autopilot (PX4's MAVLink forwarding): a ground station on the
            # vehicle's own telemetry radio reaches the node this way
            if src == self.sysid and comp == ONBOARD_COMPID:
                return
            kind = msg.get_type()
            if src == GCS_SYSID and kind == "HEARTBEAT":
                self._heard_gcs = self.now()
                self._heard_gcs_wall = time.monotonic()
            elif kind in ("COMMAND_LONG", "COMMAND_INT"):
                self._on_command(msg, self.autopilot)
            return
        t = self.now()
        self._heard_autopilot = t
        kind = msg.get_type()
        cap = self.cfg.forward_hz.get(kind, 0.0)
        if kind == "COMMAND_ACK" and msg.target_system == self.sysid and \
                msg.target_component == ONBOARD_COMPID:
            cap = 0.0  # the answer to this node's own command: nothing for the swarm
        if cap > 0 and t - self._forwarded.get(kind, -1e9) >= 1.0 / cap - 1e-9:
            self._forwarded[kind] = t
            if self.cfg.lockstep:  # on the next tick: the radio then has it before that step
                self._forward_held.append(raw)
            else:
                self.swarm.send(raw)  # router: the autopilot's traffic goes to the swarm
        if kind == "HEARTBEAT":
            self.status.armed = bool(msg.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            ap = of_heartbeat(msg)
            if ap is not None and ap is not self.ap:
                self.ap = ap
                self.status.autopilot = ap.label
                self._say(f"autopilot: {ap.label}, flies {ap.companion_mode}")
            self.status.offboard = ap is not None and ap.is_mode(msg.custom_mode,
                                                                  ap.companion_mode)
        elif kind == "GLOBAL_POSITION_INT":
            x, y, alt = self._position(msg)
            self.own = self._update_track(src, x, y, alt, t)
            self._heard_position = t
        elif kind == "GPS_RAW_INT":
            self._gps_fix = msg.fix_type
        elif kind == "EXTENDED_SYS_STATE":
            self.status.airborne = msg.landed_state == M.MAV_LANDED_STATE_IN_AIR
        elif kind == "DEBUG_VECT" and _name(msg) == "RSS":
            self.samples[src] = (msg.y, msg.x, msg.z, t)  # x = north, y = east

    def _on_swarm(self, msg, raw: bytes) -> None:  # noqa: ANN001
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if src == self.sysid and comp in (1, ONBOARD_COMPID):
            return  # our own traffic coming back
        t = self.now()
        kind = msg.get_type()
        if src == GCS_SYSID and kind == "HEARTBEAT":
            self._heard_gcs = t
            self._heard_gcs_wall = time.monotonic()
        if comp == 1 and 1 <= src <= 250:
            if kind == "GLOBAL_POSITION_INT":
                x, y, alt = self._position(msg)
                self._update_track(src, x, y, alt, t)
            elif kind == "DEBUG_VECT" and _name(msg) == "RSS":
                self.samples[src] = (msg.y, msg.x, msg.z, t)
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            if self._on_command(msg, self.swarm):
                return
        target = getattr(msg, "target_system", None)
        if target is not None and target in (0, self.sysid):
            tcomp = getattr(msg, "target_component", 0)
            if tcomp in (0, 1):
                self.autopilot.send(raw)  # relay what is addressed to our vehicle (or all)


def _name(msg) -> str:  # noqa: ANN001
    n = msg.name
    return (n.decode(errors="replace") if isinstance(n, bytes) else str(n)).rstrip("\x00")
