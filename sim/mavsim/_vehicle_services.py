"""The MAVLink microservices of a :class:`sim.mavsim.vehicle.Vehicle` that are conversations
rather than commands: the parameter protocol (PARAM_REQUEST_LIST/READ, PARAM_SET with range
checks and PARAM_ERROR), the mission protocol (upload with PX4's retries, download, clear, set
current) and TIMESYNC.

A mixin of :class:`~sim.mavsim.vehicle.Vehicle`, split from it (issue 14: files stay near 500
lines). The upload retry timer runs on the event loop's wall clock (:data:`UPLOAD_RETRY_S`), as a
ground station's link does.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

from ._vehicle_common import Addr, M
from .params import decode_param, encode_param

UPLOAD_RETRY_S = 0.5  # wall seconds before a mission item is asked for again
UPLOAD_RETRIES = 5


class ServicesMixin:
    """Parameter and mission protocols, TIMESYNC."""

    # parameters
    def _param_value(self, name: str, addr: Addr | None) -> None:
        ptype = self.param_types[name]
        self.send(M.MAVLink_param_value_message(
            name.encode(), encode_param(self.params[name], ptype, self.ap.ap.bytewise_params),
            ptype,
            len(self.param_names), self.param_names.index(name)), addr)

    def on_param_request_list(self, msg: Any, addr: Addr, t: float) -> None:
        for name in self.param_names:
            self._param_value(name, addr)

    def on_param_request_read(self, msg: Any, addr: Addr, t: float) -> None:
        pid = msg.param_id
        name = pid.decode(errors="replace") if isinstance(pid, bytes) else str(pid)
        name = name.rstrip("\x00")
        if msg.param_index >= 0:
            if msg.param_index < len(self.param_names):
                self._param_value(self.param_names[msg.param_index], addr)
        elif name in self.params:
            self._param_value(name, addr)

    def on_param_set(self, msg: Any, addr: Addr, t: float) -> None:
        """PARAM_SET: a value inside the parameter's range (:data:`px4.PARAMS`,
        :data:`ardupilot.PARAMS`) is taken; one
        outside it, a non-finite one or a read-only parameter is refused with PARAM_ERROR to the
        sender and a STATUSTEXT. Either way PARAM_VALUE (new or unchanged value) goes to all
        links, as PX4 broadcasts it, so a client that knows no PARAM_ERROR sees the refusal."""
        pid = msg.param_id
        name = (pid.decode(errors="replace") if isinstance(pid, bytes) else str(pid)).rstrip("\x00")
        if name not in self.params:
            return  # PX4 stays silent on unknown names
        ptype = self.param_types[name]
        value = decode_param(msg.param_value, ptype, self.ap.ap.bytewise_params)
        lo, hi = self.param_ranges[name]
        if self.ap.params[name].read_only:
            self._param_error(name, msg, addr, "READ_ONLY", f"Param {name} is read-only")
        elif not (math.isfinite(value) and lo <= value <= hi):
            self._param_error(name, msg, addr, "VALUE_OUT_OF_RANGE",
                              f"Param {name}: {value:.6g} outside {lo:g}..{hi:g}")
        else:
            self.params[name] = value
            self._refresh_quantities()
            if name in ("MPC_XY_CRUISE", "WPNAV_SPEED", "RTL_SPEED"):
                self.cruise = self.q("cruise")
        self._param_value(name, None)  # PX4 broadcasts the (new or kept) value on all links

    def _param_error(self, name: str, msg: Any, addr: Addr, error: str, text: str) -> None:
        """Refuse a PARAM_SET: PARAM_ERROR (when the dialect has it) and a STATUSTEXT."""
        self.w.counters["param_set_refused"] += 1
        self.statustext(M.MAV_SEVERITY_WARNING, text)
        make = getattr(M, "MAVLink_param_error_message", None)
        if make is not None:
            self.send(make(msg.get_srcSystem(), msg.get_srcComponent(), name.encode(),
                           self.param_names.index(name),
                           getattr(M, f"MAV_PARAM_ERROR_{error}")), addr)

    # mission protocol
    def on_mission_request_list(self, msg: Any, addr: Addr, t: float) -> None:
        n = len(self.mission) if msg.mission_type == M.MAV_MISSION_TYPE_MISSION else 0
        self.send(M.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), n,
                                                  msg.mission_type), addr)

    def on_mission_request(self, msg: Any, addr: Addr, t: float) -> None:
        if msg.mission_type != M.MAV_MISSION_TYPE_MISSION or msg.seq >= len(self.mission):
            self.send(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                    M.MAV_MISSION_INVALID_SEQUENCE,
                                                    msg.mission_type), addr)
            return
        it = self.mission[msg.seq]
        self.send(M.MAVLink_mission_item_int_message(
            msg.get_srcSystem(), msg.get_srcComponent(), msg.seq, it.frame, it.command,
            int(msg.seq == self.mission_cur), it.autocontinue, it.param1, it.param2, it.param3,
            it.param4, int(it.x), int(it.y), it.z, M.MAV_MISSION_TYPE_MISSION), addr)

    def on_mission_count(self, msg: Any, addr: Addr, t: float) -> None:
        if msg.count == 0:
            if msg.mission_type == M.MAV_MISSION_TYPE_MISSION:
                self.mission = []
            self.send(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                    M.MAV_MISSION_ACCEPTED, msg.mission_type),
                      addr)
            return
        if self.upload is not None and self.upload.get("timer") is not None:
            self.upload["timer"].cancel()
        self.upload = {"count": msg.count, "items": [], "type": msg.mission_type, "addr": addr,
                       "sys": msg.get_srcSystem(), "comp": msg.get_srcComponent()}
        self._request_item()

    def _request_item(self) -> None:
        """Ask for the next item; re-ask after UPLOAD_RETRY_S (wall) up to UPLOAD_RETRIES times,
        then give up with MISSION_ACK OPERATION_CANCELLED, as PX4's mission manager does."""
        u = self.upload
        if u is None:
            return
        seq = len(u["items"])
        self.send(M.MAVLink_mission_request_int_message(u["sys"], u["comp"], seq, u["type"]),
                  u["addr"])
        if u.get("timer") is not None:
            u["timer"].cancel()
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            return
        u["timer"] = loop.call_later(UPLOAD_RETRY_S, self._upload_timeout, u, seq)

    def _upload_timeout(self, u: dict, seq: int) -> None:
        if self.upload is not u or len(u["items"]) != seq:
            return
        u["retries"] = u.get("retries", 0) + 1
        if u["retries"] > UPLOAD_RETRIES:
            self.upload = None
            self.send(M.MAVLink_mission_ack_message(u["sys"], u["comp"],
                                                    M.MAV_MISSION_OPERATION_CANCELLED, u["type"]),
                      u["addr"])
            return
        self._request_item()

    def on_mission_item(self, msg: Any, addr: Addr, t: float) -> None:
        u = self.upload
        if u is None or addr != u["addr"]:
            return
        if msg.seq != len(u["items"]):
            self._request_item()
            return
        bad = self._bad_item_position(msg)
        if bad is not None:  # as PX4: refuse the item and end the upload
            if u.get("timer") is not None:
                u["timer"].cancel()
            self.upload = None
            self.send(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                    bad, u["type"]), addr)
            return
        if msg.get_type() == "MISSION_ITEM":  # float lat/lon: convert to the INT form
            msg.x = int(round(msg.x * 1e7)) if msg.frame not in (M.MAV_FRAME_LOCAL_NED,) else msg.x
            msg.y = int(round(msg.y * 1e7)) if msg.frame not in (M.MAV_FRAME_LOCAL_NED,) else msg.y
            msg.frame = {M.MAV_FRAME_GLOBAL: M.MAV_FRAME_GLOBAL_INT,
                         M.MAV_FRAME_GLOBAL_RELATIVE_ALT: M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
                         }.get(msg.frame, msg.frame)
        u["items"].append(msg)
        if len(u["items"]) < u["count"]:
            self._request_item()
            return
        if u["type"] == M.MAV_MISSION_TYPE_MISSION:
            self.mission = u["items"]
            self.mission_cur = 0
        if u.get("timer") is not None:
            u["timer"].cancel()
        self.upload = None
        self.send(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                M.MAV_MISSION_ACCEPTED, u["type"]), addr)

    @staticmethod
    def _bad_item_position(msg: Any) -> int | None:
        """MAV_MISSION_INVALID_PARAM5_X / _PARAM6_Y for an item whose x / y is not a position
        (non-finite; latitude beyond +-90 or longitude beyond +-180 deg in global frames), else
        None."""
        scale = 1e-7 if msg.get_type() == "MISSION_ITEM_INT" else 1.0
        local = msg.frame == M.MAV_FRAME_LOCAL_NED
        for value, limit, error in ((msg.x, 90.0, M.MAV_MISSION_INVALID_PARAM5_X),
                                    (msg.y, 180.0, M.MAV_MISSION_INVALID_PARAM6_Y)):
            v = value * scale
            if not math.isfinite(v) or (not local and abs(v) > limit):
                return error
        return None

    def on_mission_clear_all(self, msg: Any, addr: Addr, t: float) -> None:
        if msg.mission_type in (M.MAV_MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_ALL):
            self.mission = []
            self.mission_cur = 0
        self.send(M.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(),
                                                M.MAV_MISSION_ACCEPTED, msg.mission_type), addr)

    def on_mission_set_current(self, msg: Any, addr: Addr, t: float) -> None:
        if msg.seq < len(self.mission):
            self.mission_cur = msg.seq
        self.send(M.MAVLink_mission_current_message(self.mission_cur, len(self.mission)), addr)

    def on_timesync(self, msg: Any, addr: Addr, t: float) -> None:
        """A TIMESYNC request (tc1 = 0) is answered as PX4 does: tc1 = our clock [ns], ts1 = the
        request's. Newer dialects address the reply (target_system/component)."""
        if msg.tc1 == 0:
            fields = {"tc1": int(t * 1e9), "ts1": msg.ts1,
                      "target_system": msg.get_srcSystem(),
                      "target_component": msg.get_srcComponent()}
            names = M.MAVLink_timesync_message.fieldnames
            self.send(M.MAVLink_timesync_message(**{k: v for k, v in fields.items()
                                                    if k in names}), addr)
