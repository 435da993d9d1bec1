"""What an :class:`onboard.node.OnboardNode` is configured with and keeps: the protocol
constants (its component id, the DESIGN.md commands, the velocity type mask), the forwarding
rate caps :data:`FORWARD_HZ` and decode filters, :class:`NodeConfig`, and the records of its
state (:class:`Track`, :class:`NodeStatus`).

A module of its own (issue 14: files stay near 500 lines) so that the node's parts
(``_node_*.py``) use these names without importing :mod:`onboard.node`, which imports them and
re-exports every one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

M = mavlink
ONBOARD_COMPID = M.MAV_COMP_ID_ONBOARD_COMPUTER
GCS_SYSID = 255
CMD_SELECT = M.MAV_CMD_USER_1
CMD_ENGAGE = M.MAV_CMD_USER_2
#: The node says which repertoire it carries (its 24-bit content id, the one MAV_CMD_USER_1's
#: param2 must match) on the swarm as NAMED_VALUE_INT of this name, every
#: :data:`REPERTOIRE_ID_EVERY` heartbeats (the first at once): a cell index means nothing
#: without it, and a ground station holding another file would show another controller's
#: label and band for the cell a node reports.
REPERTOIRE_ID_NAME = "REP_ID"
REPERTOIRE_ID_EVERY = 5
#: ignore position, acceleration, yaw, yaw rate (3527): a velocity setpoint
TYPE_MASK_VELOCITY = (
    M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
    | M.POSITION_TARGET_TYPEMASK_Z_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
    | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
    | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


#: Autopilot messages forwarded to the swarm, with their rate caps [Hz of simulated time]
#: (inf: every one). Messages not listed are not forwarded.
FORWARD_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0, "GLOBAL_POSITION_INT": 2.0, "SYS_STATUS": 0.5, "BATTERY_STATUS": 0.2,
    "GPS_RAW_INT": 0.5, "EXTENDED_SYS_STATE": 1.0, "HOME_POSITION": 0.2, "DEBUG_VECT": math.inf,
    "COMMAND_ACK": math.inf, "STATUSTEXT": math.inf, "PARAM_VALUE": math.inf,
    "AUTOPILOT_VERSION": math.inf, "MISSION_COUNT": math.inf, "MISSION_ITEM_INT": math.inf,
    "MISSION_REQUEST_INT": math.inf, "MISSION_ACK": math.inf, "MISSION_CURRENT": 0.2,
    "MESSAGE_INTERVAL": math.inf, "PROTOCOL_VERSION": math.inf,
}


#: Autopilot-link messages the node acts on (besides those it forwards): its own state, the
#: lockstep ticks, and commands a ground station sends through the autopilot's forwarding.
AUTOPILOT_READS = ("HEARTBEAT", "GLOBAL_POSITION_INT", "GPS_RAW_INT", "EXTENDED_SYS_STATE",
                   "DEBUG_VECT", "SYSTEM_TIME", "COMMAND_LONG", "COMMAND_INT")
#: Swarm messages without a target that the node does not read: the other vehicles'
#: routed telemetry and the other nodes' reports (the node reads GLOBAL_POSITION_INT,
#: DEBUG_VECT, a ground station's HEARTBEAT and commands, and relays what targets its vehicle).
SWARM_IGNORED = ("SYS_STATUS", "BATTERY_STATUS", "GPS_RAW_INT", "EXTENDED_SYS_STATE",
                 "HOME_POSITION", "MISSION_CURRENT", "NAMED_VALUE_INT", "STATUSTEXT",
                 "ATTITUDE", "ALTITUDE", "LOCAL_POSITION_NED", "VFR_HUD", "PARAM_VALUE",
                 "AUTOPILOT_VERSION", "SYSTEM_TIME")


@dataclass
class NodeConfig:
    """Tunables of a node (units in the names; times are simulated seconds)."""

    sysid: int | None = None  # None: adopt the autopilot's
    altitude_m: float = 20.0
    altitude_gain: float = 0.8  # vz = gain * altitude error, clipped to max_climb_mps
    max_climb_mps: float = 2.0
    setpoint_hz: float = 10.0
    heartbeat_hz: float = 1.0
    neighbour_timeout_s: float = 3.0
    autopilot_timeout_s: float = 2.0
    position_timeout_s: float = 2.0
    gcs_timeout_s: float = 5.0
    hold_on_gcs_loss: bool = False
    fence_margin_m: float = 20.0
    fence_lookahead_s: float = 3.0
    rss_max_age_s: float = 3.0
    speed: float = 1.0
    seed: int = 0
    forward_hz: dict[str, float] = field(default_factory=lambda: dict(FORWARD_HZ))
    lockstep: bool = False  # the clock is the autopilot's SYSTEM_TIME ticks (module docstring)
    auto_engage: bool = False  # engage once, as soon as armed, airborne, with a position


@dataclass
class Track:
    """A vehicle as this node knows it: area position [m], altitude [m], when heard [s]."""

    x: float
    y: float
    alt: float
    heard: float
    #: (1, 2) int64 its current coverage cell, (-1, -1) before it is heard
    cell: np.ndarray = field(default_factory=lambda: np.full((1, 2), -1, dtype=np.int64))


@dataclass
class NodeStatus:
    """Health flags and counters, for the heartbeat, STATUSTEXT and tests."""

    autopilot_ok: bool = False
    position_ok: bool = False
    gcs_ok: bool = False
    armed: bool = False
    airborne: bool = False
    offboard: bool = False  # in the autopilot's companion mode (PX4 OFFBOARD, ArduPilot GUIDED)
    autopilot: str = ""  # the autopilot's label once heard (PX4, ArduPilot)
    setpoints_sent: int = 0
    predictions: int = 0
    acks: dict[str, int] = field(default_factory=dict)
    messages: list[str] = field(default_factory=list)
