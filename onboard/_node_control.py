"""What an :class:`onboard.node.OnboardNode` does: the DESIGN.md commands (select a primitive,
engage / disengage) with their checks, the mode requests to the autopilot, and the periodic jobs
(link health, PDOA predictions, the controller, the setpoint stream).

A mixin of :class:`~onboard.node.OnboardNode`, split from it (issue 14: files stay near 500
lines). Commands and jobs share one module because they drive each other: engaging runs the
controller at once, the health job disengages on ground-station loss, the stream asks for the
companion mode and disengages when the vehicle leaves it. Velocities [m/s] in the area frame
(east, north); the stream sends them in LOCAL_NED.
"""

from __future__ import annotations

import math
import time

import numpy as np

from mfbase.mavlink import Link
from onboard._node_defs import CMD_ENGAGE, CMD_SELECT, ONBOARD_COMPID, TYPE_MASK_VELOCITY, M
from onboard.controller import decode_genome, velocity_setpoint
from onboard.coverage import least_visited_direction
from onboard.pdoa import pdoa_predict
from onboard.safety import safe_velocity


class ControlMixin:
    """Commands, mode requests and the periodic jobs."""

    def _on_command(self, msg, link: Link) -> bool:  # noqa: ANN001
        """Handle a command addressed to this node; True if it was ours."""
        if msg.command not in (CMD_SELECT, CMD_ENGAGE):
            return False
        if msg.target_system not in (0, self.sysid) or msg.target_component not in (
                0, ONBOARD_COMPID):
            return False
        if self.sysid is None:
            return True  # cannot answer before knowing who we are
        if msg.command == CMD_SELECT:
            result = self._select(int(round(msg.param1)), int(round(msg.param2)))
        else:
            result = self._engage(msg.param1 >= 0.5)
        ack = M.MAVLink_command_ack_message(msg.command, result, 0, 0, msg.get_srcSystem(),
                                            msg.get_srcComponent())
        self._send(link, ack)
        key = f"{msg.command}:{result}"
        self.status.acks[key] = self.status.acks.get(key, 0) + 1
        return True

    def _select(self, flat: int, rep_id: int | None) -> int:
        if self.rep is None:
            self._say("select refused: no repertoire loaded", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED
        if rep_id is not None and rep_id != self.rep.repertoire_id:
            self._say(f"select refused: repertoire {rep_id:#08x} is not ours "
                      f"({self.rep.repertoire_id:#08x})", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED
        genome = self.rep.genome_of(flat)
        if genome is None:
            self._say(f"select refused: cell {flat} is empty", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED
        # Seamless: only the parameters change; emitter history, coverage, least-visited state
        # and the setpoint stream carry on.
        self.params = decode_genome(np.ascontiguousarray(genome, dtype=np.float64))
        self.active = flat
        self._say(f"primitive {flat} active")
        return M.MAV_RESULT_ACCEPTED

    def _engage(self, on: bool) -> int:
        st = self.status
        if not on:
            was = self.engaged
            self.engaged = False
            self.vsp = (0.0, 0.0)
            if was or st.offboard:
                self._set_hold()
            self._say("disengaged: holding")
            return M.MAV_RESULT_ACCEPTED
        reason = None
        if self.params is None:
            reason = "no primitive selected"
        elif not st.autopilot_ok:
            reason = "no autopilot link"
        elif not st.position_ok:
            reason = "no position"
        elif not st.armed:
            reason = "not armed"
        elif not st.airborne:
            reason = "not airborne"
        if reason:
            self._say(f"engage refused: {reason}", M.MAV_SEVERITY_WARNING)
            return M.MAV_RESULT_DENIED
        self.engaged = True
        self._controller_tick()
        # the stream job asks for the companion mode once setpoints flow (PX4 refuses OFFBOARD
        # before; ArduPilot ignores setpoints outside GUIDED, so they take effect then)
        self._mode_request_at = -1e9
        self._mode_requests = 0
        self._engaged_setpoints = 0
        self._offboard_seen = st.offboard
        self._say("engaged")
        return M.MAV_RESULT_ACCEPTED

    def _set_mode(self, name: str) -> None:
        """Ask the autopilot for mode ``name`` (MAV_CMD_DO_SET_MODE in its personality's form)."""
        if self.sysid is None or self.ap is None:
            return
        cmd = M.MAVLink_command_long_message(self.sysid, 1, M.MAV_CMD_DO_SET_MODE, 0,
                                             *self.ap.set_mode_params(name), 0, 0, 0, 0)
        self._send(self.autopilot, cmd)

    def _set_hold(self) -> None:
        if self.ap is not None:
            self._set_mode(self.ap.hold_mode)

    def _timeout(self, sim_s: float) -> float:
        """A link timeout in simulated seconds, never shorter than 1 wall second: under time
        acceleration a busy host's scheduling jitter is magnified ``speed`` times. In lockstep
        the autopilot's messages come on the same clock as the ticks: no wall-clock floor."""
        if self.cfg.lockstep:
            return sim_s
        return max(sim_s, 1.0 * self.cfg.speed)

    def _health(self) -> None:
        t = self.now()
        st = self.status
        ap = t - self._heard_autopilot < self._timeout(self.cfg.autopilot_timeout_s)
        pos = (ap and t - self._heard_position < self._timeout(self.cfg.position_timeout_s)
               and self._gps_fix >= 3)
        gcs = t - self._heard_gcs < self._timeout(self.cfg.gcs_timeout_s)
        if self.cfg.lockstep:  # a ground station lives in wall time: silent on both clocks
            gcs = gcs or time.monotonic() - self._heard_gcs_wall < self.cfg.gcs_timeout_s
        if ap != st.autopilot_ok:
            self._say("autopilot link " + ("up" if ap else "LOST: not commanding"),
                      M.MAV_SEVERITY_INFO if ap else M.MAV_SEVERITY_CRITICAL)
        if pos != st.position_ok:
            self._say("own position " + ("ok" if pos else "LOST: not commanding"),
                      M.MAV_SEVERITY_INFO if pos else M.MAV_SEVERITY_CRITICAL)
        if gcs != st.gcs_ok and st.gcs_ok:
            if self.cfg.hold_on_gcs_loss and self.engaged:
                self._say("ground station lost: holding", M.MAV_SEVERITY_WARNING)
                self._engage(False)
            elif self.engaged:
                self._say("ground station lost: flying on", M.MAV_SEVERITY_WARNING)
        st.autopilot_ok, st.position_ok, st.gcs_ok = ap, pos, gcs
        for sysid in [s for s, tr in self.tracks.items() if t - tr.heard > self.cfg.
                      neighbour_timeout_s and s != self.sysid]:
            del self.tracks[sysid]  # dropped from the neighbour inputs (coverage stays)
        for sysid in [s for s, smp in self.samples.items() if t - smp[3] > self.cfg.rss_max_age_s]:
            del self.samples[sysid]
        if (self.cfg.auto_engage and not self._auto_engaged and not self.engaged
                and self.params is not None and st.armed and st.airborne and st.position_ok):
            self._auto_engaged = True
            self._engage(True)

    def _predict(self) -> None:
        loc = self.scn.localization
        if len(self.samples) < loc.samples_per_prediction:
            return
        smp = np.array(list(self.samples.values()))
        a = self.scn.area
        px, py = pdoa_predict(np.ascontiguousarray(smp[:, 0]), np.ascontiguousarray(smp[:, 1]),
                              np.ascontiguousarray(smp[:, 2]), loc.samples_per_prediction,
                              loc.candidates, a.width_m, a.height_m,
                              self.scn.rf.path_loss_exponent, self.rng)
        self.prediction = (px, py)
        self.status.predictions += 1
        self._send(self.swarm, M.MAVLink_debug_vect_message(
            b"EMIT", int(self.now() * 1e6), py, px, 0.0))

    def _controller_tick(self) -> None:
        if self.prediction is not None:  # the unbounded mean of own predictions (MODEL 5.2)
            self.emit_sum += self.prediction
            self.emit_n += 1
        own = self.own
        if own is None or self.params is None or self.sysid is None:
            return
        if self.new_cell:
            ux, uy, ok = least_visited_direction(own.x, own.y, self.counts,
                                                 self.scn.cell_size_m, self.rng)
            self.lv[:] = (ux, uy)
            self.lv_ok = ok
            self.new_cell = False
        others = [(tr.x, tr.y) for s, tr in self.tracks.items() if s != self.sysid]
        pos = np.array([(own.x, own.y), *others], dtype=np.float64).reshape(-1, 2)
        em = self.emit_sum / max(self.emit_n, 1)
        v = velocity_setpoint(pos, 0, self.lv, self.lv_ok, em, self.emit_n > 0, self.params,
                              self.mask, self.ctrl)
        a = self.scn.area
        self.vsp = safe_velocity(own.x, own.y, float(v[0]), float(v[1]), width=a.width_m,
                                 height=a.height_m, margin=self.cfg.fence_margin_m,
                                 lookahead_s=self.cfg.fence_lookahead_s,
                                 max_speed=self.scn.vehicle.max_speed_mps)

    def _stream(self) -> None:
        st = self.status
        if not self.engaged or not (st.autopilot_ok and st.position_ok) or self.own is None:
            return  # the autopilot stops by itself (COM_OF_LOSS_T, GUID_TIMEOUT)
        vx, vy = self.vsp
        err = self.own.alt - self.cfg.altitude_m
        vz = max(-self.cfg.max_climb_mps, min(self.cfg.max_climb_mps,
                                              self.cfg.altitude_gain * err))  # NED: + is down
        if not all(map(math.isfinite, (vx, vy, vz))):
            vx = vy = vz = 0.0
        msg = M.MAVLink_set_position_target_local_ned_message(
            int(self.now() * 1000) & 0xFFFFFFFF, self.sysid, 1, M.MAV_FRAME_LOCAL_NED,
            TYPE_MASK_VELOCITY, 0.0, 0.0, 0.0, vy, vx, vz, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._send(self.autopilot, msg)
        st.setpoints_sent += 1
        self._engaged_setpoints += 1
        t = self.now()
        if st.offboard:
            self._offboard_seen = True
        elif self.ap is None:
            return  # no HEARTBEAT yet: which mode to ask for is not known
        elif self._offboard_seen:
            # the vehicle left its companion mode after we had it: the pilot or a failsafe
            # took over
            self._say(f"vehicle left {self.ap.companion_mode}: disengaged",
                      M.MAV_SEVERITY_WARNING)
            self.engaged = False
        elif self._engaged_setpoints > 2 and t - self._mode_request_at > 1.0:
            if self._mode_requests >= 5:
                self._say(f"autopilot refuses {self.ap.companion_mode}: disengaged",
                          M.MAV_SEVERITY_ERROR)
                self.engaged = False
                return
            self._mode_request_at = t
            self._mode_requests += 1
            self._set_mode(self.ap.companion_mode)
