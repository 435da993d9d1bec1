"""What a recorded flight did, from its tlog: per vehicle the trajectory, the autopilot modes, the
primitive each onboard node flew and when, the link quality; for the swarm the primitive
segments and their descriptors over time against the repertoire's prediction; the command and
acknowledgement timeline; failsafes and STATUSTEXT events.

No plotting here (:mod:`gcs.report.figures` draws, :mod:`gcs.report.page` writes the page).
Times are seconds since the log's first packet ("log time"); descriptors use the vehicles' own
clock (``time_boot_ms``), which runs ``clock_rate`` times the log's (1 on real vehicles, the
``--speed`` of a simulator).

The result types (:class:`Flight` and its parts) are in :mod:`gcs.report._flight` and import
from here; this module is the one pass over the tlog (:func:`analyse`) and its helpers.
"""

from __future__ import annotations

import json
import math
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from mfbase.geo import latlon_to_area
from mfbase.mavlink import Tlog
from sim.flightlog import FlightLog, descriptor_series, flight_descriptors

from ..commands import MAV_CMD_ENGAGE, MAV_CMD_SELECT_PRIMITIVE, RESULT_NAMES
from ..fleet import (
    LOST_S,
    NO_PRIMITIVE,
    ONBOARD_COMPID,
    REPERTOIRE_ID_NAME,
    STALE_S,
    Fleet,
    char_field,
)
from ._flight import (  # noqa: F401  (re-exported)
    Event,
    Flight,
    Segment,
    SwarmSegment,
    Sweep,
    TargetResult,
    Track,
)

AXES = ("exploration", "network", "localization")
#: Link-loss windows [s of log time].
LOSS_WINDOW_S = 10.0
#: A first transmission (confirmation 0) this long after the previous one starts a new sweep [s].
SWEEP_JOIN_S = 1.0
#: A selection counts as accepted if an onboard node's ACCEPTED ack comes this soon [s].
SELECT_ACK_WINDOW_S = 10.0
#: A swarm segment shorter than this is not analysed [s of vehicle time].
MIN_SEGMENT_S = 20.0
#: STATUSTEXT words that mark a failsafe.
FAILSAFE_WORDS = ("failsafe", "fail-safe", "emergency", "lost", "critical battery")
_AUTOPILOTS = {M.MAV_AUTOPILOT_PX4: "PX4", M.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot",
               M.MAV_AUTOPILOT_GENERIC: "generic"}


def command_name(command: int, param1: float = math.nan) -> str:
    """A command's short name: mfswarm's own (``SELECT_PRIMITIVE``, ``ENGAGE`` /
    ``DISENGAGE``), ``DISARM`` for ARM_DISARM 0, else pymavlink's without ``MAV_CMD_``."""
    if command == MAV_CMD_SELECT_PRIMITIVE:
        return "SELECT_PRIMITIVE"
    if command == MAV_CMD_ENGAGE:
        return "ENGAGE" if param1 >= 0.5 else "DISENGAGE"
    if command == M.MAV_CMD_COMPONENT_ARM_DISARM:
        return "ARM" if param1 >= 0.5 else "DISARM"
    if command == M.MAVLINK_MSG_ID_SET_MODE and math.isnan(param1):
        return "SET_MODE"
    e = mavutil.mavlink.enums["MAV_CMD"].get(command)
    return e.name.removeprefix("MAV_CMD_") if e is not None else f"CMD_{command}"



# ------------------------------------------------------------------------------ analysis

def _fit_rate(t: np.ndarray, boot: np.ndarray) -> float:
    """Slope of the vehicle's clock against the log's (robust: from the first to the last
    report, restarts excluded)."""
    if len(t) < 5 or t[-1] - t[0] < 2.0:
        return math.nan
    d = np.diff(boot)
    if (d < -1.0).any():  # the vehicle rebooted: use the longest run
        cut = np.flatnonzero(d < -1.0)
        bounds = np.concatenate([[0], cut + 1, [len(t)]])
        k = int(np.argmax(np.diff(bounds)))
        t, boot = t[bounds[k]:bounds[k + 1]], boot[bounds[k]:bounds[k + 1]]
        if len(t) < 5 or t[-1] - t[0] < 2.0:
            return math.nan
    return float((boot[-1] - boot[0]) / (t[-1] - t[0]))


def analyse(tlog: Tlog, repertoire: Any = None, audit_path: Path | None = None) -> Flight:
    """Read the story of a flight out of ``tlog`` (see the module docstring).

    Args:
        tlog: from :func:`mfbase.mavlink.read_tlog`.
        repertoire: a :class:`repertoires.repertoire.Repertoire` (its scenario gives the area
            frame, the descriptor rules and the predictions), or None.
        audit_path: the ground station's audit log (JSON lines), or None.
    """
    order = np.argsort(np.asarray(tlog.times), kind="stable")
    t_unix = np.asarray(tlog.times)[order]
    msgs = [tlog.messages[i] for i in order]
    start = float(t_unix[0])
    ts = t_unix - start
    types = Counter(m.get_type() for m in msgs)
    scn = repertoire.scenario if repertoire is not None else None

    # ground stations: whoever sends a GCS heartbeat, and sysid 255
    ground = sorted({m.get_srcSystem() for m in msgs if m.get_type() == "HEARTBEAT"
                     and m.type == M.MAV_TYPE_GCS} | {255})
    tracks: dict[int, Track] = {}
    pos: dict[int, list[tuple[float, float, float, float, float]]] = defaultdict(list)
    onboard_state: dict[int, list[tuple[float, int | None, bool]]] = defaultdict(list)
    preds: dict[int, list[tuple[float, float, float]]] = defaultdict(list)
    events: list[Event] = []
    carried: set[int] = set()  # repertoire ids the onboard nodes said they carry (REP_ID)
    commands: list[tuple[float, Any]] = []
    acks: list[tuple[float, Any]] = []
    fleet = Fleet()  # its sequence tracking gives the link loss (the GCS's own rule)
    loss_rows: dict[int, list[tuple[float, float]]] = defaultdict(list)
    next_roll = LOSS_WINDOW_S
    heard: dict[int, list[float]] = defaultdict(list)
    last_seq: dict[tuple[int, int], int] = {}

    totals: dict[int, list[int]] = defaultdict(lambda: [0, 0])

    def roll(at: float) -> None:
        """Close a link-loss window (the counts since the last one) at log time ``at``."""
        for s, fv in fleet.vehicles.items():
            totals[s][0] += fv._win_rx
            totals[s][1] += fv._win_lost
            fv.loss_pct = math.nan
        fleet.roll_link_window()
        for s, fv in fleet.vehicles.items():
            if math.isfinite(fv.loss_pct):
                loss_rows[s].append((at, fv.loss_pct))

    def track(s: int) -> Track:
        if s not in tracks:
            tracks[s] = Track(s)
        return tracks[s]

    for t, m in zip(ts, msgs):
        typ = m.get_type()
        src, comp = m.get_srcSystem(), m.get_srcComponent()
        if t >= next_roll:
            roll(next_roll)
            next_roll = (math.floor(t / LOSS_WINDOW_S) + 1) * LOSS_WINDOW_S
        if src in ground:
            if typ in ("COMMAND_LONG", "COMMAND_INT", "SET_MODE"):
                commands.append((t, m))
            continue
        if not 1 <= src <= 250:
            continue
        if comp == M.MAV_COMP_ID_AUTOPILOT1 and src in fleet:
            fleet.track_seq(src, comp, m.get_seq(), m.get_msgId())
        # a packet heard twice (direct and relayed over the swarm network) or late: its state
        # is not news (modes would flap, tracks jump back)
        key = (src, comp)
        d = (m.get_seq() - last_seq.get(key, m.get_seq() - 1)) & 0xFF
        if d == 0 or d >= 128:
            continue
        last_seq[key] = m.get_seq()
        if typ == "COMMAND_ACK":
            acks.append((t, m))
        if comp == ONBOARD_COMPID:
            if typ == "HEARTBEAT":
                cm = int(m.custom_mode)
                onboard_state[src].append((t, None if cm == NO_PRIMITIVE else cm,
                                           m.system_status in (M.MAV_STATE_ACTIVE,
                                                               M.MAV_STATE_CRITICAL)))
            elif typ == "NAMED_VALUE_INT" and char_field(m.name) == REPERTOIRE_ID_NAME:
                carried.add(int(m.value))  # the repertoire this node carries
            elif typ == "DEBUG_VECT" and str(m.name).rstrip("\x00") == "EMIT":
                if math.isfinite(m.x) and math.isfinite(m.y):
                    preds[src].append((t, float(m.y), float(m.x)))  # (east, north)
            elif typ == "STATUSTEXT":
                events.append(_event(t, src, comp, m))
            continue
        if comp != M.MAV_COMP_ID_AUTOPILOT1:
            continue
        v = track(src)
        v.first = min(v.first, t)
        v.last = max(v.last, t)
        heard[src].append(t)
        if src not in fleet:
            fleet.handle(m, t)
            fleet.track_seq(src, comp, m.get_seq(), m.get_msgId())
        else:
            fleet.handle(m, t)
        if typ == "HEARTBEAT" and m.type not in (M.MAV_TYPE_GCS, M.MAV_TYPE_ONBOARD_CONTROLLER):
            v.autopilot = _AUTOPILOTS.get(m.autopilot, f"autopilot {m.autopilot}")
            name = (fleet.get(src).mode if m.autopilot == M.MAV_AUTOPILOT_PX4
                    else mavutil.mode_string_v10(m))
            if not v.modes or v.modes[-1][1] != name:
                v.modes.append((t, name))
            armed = bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED)
            if not v.armed or v.armed[-1][1] != armed:
                v.armed.append((t, armed))
        elif typ == "GLOBAL_POSITION_INT":
            pos[src].append((t, m.time_boot_ms / 1000.0, m.lat * 1e-7, m.lon * 1e-7,
                             m.relative_alt / 1000.0))
        elif typ == "STATUSTEXT":
            events.append(_event(t, src, comp, m))
    duration = float(ts[-1]) if len(ts) else 0.0

    # link loss per vehicle (sequence gaps of the autopilot's packets) and silences
    roll(duration)
    for s, v in tracks.items():
        rows = loss_rows.get(s, [])
        v.loss_t = np.array([r[0] for r in rows])
        v.loss_pct = np.array([r[1] for r in rows])
        h = np.array(heard[s])
        if len(h) > 1:
            gaps = np.flatnonzero(np.diff(h) > STALE_S)
            v.silences = [(float(h[g]), float(h[g + 1])) for g in gaps]
        if duration - v.last > STALE_S:
            v.silences.append((v.last, duration))
        v.rx, v.lost = totals[s]

    # positions: the repertoire's area frame when the flight is in it, else a local one
    notes: list[str] = []
    all_ll = np.array([(p[2], p[3]) for s in pos for p in pos[s]]).reshape(-1, 2)
    frame = "none"
    area = None
    origin = None
    if len(all_ll):
        if scn is not None:
            o = (scn.area.origin_lat_deg, scn.area.origin_lon_deg)
            x, y = latlon_to_area(float(np.median(all_ll[:, 0])), float(np.median(all_ll[:, 1])),
                                  *o)
            if -2 * scn.area.width_m <= x <= 3 * scn.area.width_m and \
                    -2 * scn.area.height_m <= y <= 3 * scn.area.height_m:
                origin, frame, area = o, "area", (scn.area.width_m, scn.area.height_m)
            else:
                notes.append(f"the flight is {math.hypot(x, y) / 1000:.1f} km from the "
                             "repertoire's area: drawn in a local frame, descriptors not "
                             "compared")
        if origin is None:
            origin = (float(all_ll[:, 0].min()), float(all_ll[:, 1].min()))
            frame = "local"
    rates = []
    for s, rows in pos.items():
        a = np.array(rows)
        v = track(s)
        v.t, v.boot, v.lat, v.lon, v.alt = a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4]
        xy = np.array([latlon_to_area(la, lo, *origin) for la, lo in zip(v.lat, v.lon)])
        v.x, v.y = xy[:, 0], xy[:, 1]
        r = _fit_rate(v.t, v.boot)
        if math.isfinite(r):
            rates.append(r)
    rate = float(np.median(rates)) if rates else 1.0
    if abs(rate - 1.0) < 0.05:
        rate = 1.0
    elif rates:
        notes.append(f"the vehicles' clock runs {rate:.2f} x the log's (a simulator at "
                     f"--speed {rate:.3g}?): descriptor times are vehicle seconds")

    # onboard segments
    for s, rows in onboard_state.items():
        v = track(s)
        segs: list[Segment] = []
        for t, cell, eng in rows:
            # a state holds until the node says otherwise, across silences up to LOST_S (a lossy
            # link must not cut a primitive into pieces)
            if segs and segs[-1].cell == cell and segs[-1].engaged == eng and \
                    t - segs[-1].t1 <= LOST_S:
                segs[-1].t1 = t
            else:
                if segs and t - segs[-1].t1 <= LOST_S:
                    segs[-1].t1 = t
                segs.append(Segment(t, t, cell, eng))
        v.segments = segs

    sweeps = _sweeps(commands, acks, tracks)
    warnings = list(tlog.warnings)
    flown = flown_repertoire_ids(commands, acks) | carried
    other_repertoire = False
    if repertoire is not None:
        given = int(repertoire.repertoire_id)
        names = ", ".join(f"0x{i:06x}" for i in sorted(flown))
        if not flown:
            notes.append("the log names no repertoire (no onboard node's REP_ID, no accepted "
                         "primitive selection), so the report cannot check that the repertoire "
                         "given is the one flown")
        elif given not in flown:
            other_repertoire = True
            warnings.append(f"the onboard nodes flew repertoire {names}, not the one given "
                            f"(0x{given:06x}): labels, descriptors and predictions are left out; "
                            "give --repertoire the file that was flown")
        elif len(flown) > 1:
            warnings.append(f"the onboard nodes flew several repertoires ({names}); labels and "
                            f"predictions are those of the one given (0x{given:06x})")
    for e in events:
        low = e.text.lower()
        e.failsafe = e.severity <= M.MAV_SEVERITY_CRITICAL or any(w in low for w in
                                                                  FAILSAFE_WORDS)
    swarm = _swarm_segments(tracks, duration)
    label_of = {}
    if repertoire is not None and not other_repertoire:
        e = repertoire.elites
        label_of = {int(e.index[i]): str(e.label[i]) for i in range(len(e)) if e.label[i]}
    for seg in swarm:
        seg.label = label_of.get(seg.cell, "")
        if other_repertoire:
            seg.note = "flown from another repertoire than the one given: not analysed"
        elif scn is not None and frame == "area":
            _descriptors(seg, tracks, preds, repertoire, rate)
        elif scn is None:
            seg.note = "no repertoire: descriptors not computed (give --repertoire)"
        else:
            seg.note = "the flight is outside the repertoire's area: descriptors not computed"
    audit = _read_audit(audit_path) if audit_path is not None else []
    return Flight(tlog.path, start, duration, len(msgs), warnings, tracks, sweeps,
                  events, swarm, ground, rate, frame, area, audit, types, notes)


def flown_repertoire_ids(commands: list[tuple[float, Any]],
                         acks: list[tuple[float, Any]]) -> set[int]:
    """The repertoire ids (param2 of ``MAV_CMD_USER_1``, docs/onboard.md) of the primitive
    selections that an onboard node accepted: a ``COMMAND_ACK`` ACCEPTED for the command from
    compid 191 within :data:`SELECT_ACK_WINDOW_S` log seconds and before the next selection.

    Args:
        commands: (log time [s], COMMAND_LONG / COMMAND_INT / SET_MODE) the ground sent.
        acks: (log time [s], COMMAND_ACK) the vehicles and nodes sent.
    """
    sel = [(t, m) for t, m in commands if m.get_type() in ("COMMAND_LONG", "COMMAND_INT")
           and m.command == MAV_CMD_SELECT_PRIMITIVE and math.isfinite(m.param2)]
    ok = [t for t, a in acks if a.command == MAV_CMD_SELECT_PRIMITIVE
          and a.result == M.MAV_RESULT_ACCEPTED and a.get_srcComponent() == ONBOARD_COMPID]
    ids = set()
    for i, (t, m) in enumerate(sel):
        until = min(sel[i + 1][0] if i + 1 < len(sel) else math.inf, t + SELECT_ACK_WINDOW_S)
        if any(t <= ta < until for ta in ok):
            ids.add(int(round(m.param2)))
    return ids


def audit_session(path: Path) -> dict[str, Any] | None:
    """The session line (``"event": "session"``) of a ground station's audit log: the software
    and the repertoire file and id the operator flew from; None if it has none (an audit log of
    before 2026-12-25, or another tool's)."""
    return next((r for r in _read_audit(path) if r.get("event") == "session"), None)


def _event(t: float, src: int, comp: int, m: Any) -> Event:
    text = m.text if isinstance(m.text, str) else m.text.decode("utf-8", "replace")
    return Event(t, src, comp, int(m.severity), text.split("\x00", 1)[0])


def _command_args(m: Any) -> tuple:
    """The arguments that make a command what it is (a retry repeats them): COMMAND_LONG's
    param1-7, COMMAND_INT's param1-4 and x, y, z, SET_MODE's modes; NaN as None (NaN != NaN)."""
    typ = m.get_type()
    if typ == "SET_MODE":
        return (int(m.base_mode), int(m.custom_mode))
    names = ("param1", "param2", "param3", "param4", "param5", "param6", "param7") \
        if typ == "COMMAND_LONG" else ("param1", "param2", "param3", "param4", "x", "y", "z")
    vals = (getattr(m, n) for n in names)
    return tuple(None if isinstance(v, float) and math.isnan(v) else v for v in vals)


def _sweeps(commands: list[tuple[float, Any]], acks: list[tuple[float, Any]],
            tracks: dict[int, Track]) -> list[Sweep]:
    """Group commands into sweeps and match the acknowledgements (module docstring)."""
    sweeps: list[Sweep] = []
    current: dict[tuple[int, int], Sweep] = {}
    last_first: dict[tuple[int, int], float] = {}
    for t, m in commands:
        if m.get_type() == "SET_MODE":
            cmd, comp, conf, p1 = M.MAVLINK_MSG_ID_SET_MODE, 1, 0, math.nan
            target = m.target_system
        else:
            cmd, comp, conf = int(m.command), int(m.target_component), \
                int(getattr(m, "confirmation", 0))
            p1 = float(m.param1)
            target = int(m.target_system)
        # by arguments too, not only command id: ENGAGE and DISENGAGE (ARM and DISARM) are one
        # command id with another param1, two selections another cell, and an operator may
        # send one right after the other; a retry repeats its command's arguments
        key = (cmd, comp, _command_args(m))
        sw = current.get(key)
        if sw is None or (conf == 0 and t - last_first.get(key, -1e9) > SWEEP_JOIN_S):
            sw = Sweep(t, command_name(cmd, p1), cmd, comp, m.get_srcSystem())
            sweeps.append(sw)
            current[key] = sw
        if conf == 0:
            last_first[key] = t
        if target == 0:
            sw.broadcast = True
            ids = [s for s, v in tracks.items() if v.first <= t]
        else:
            ids = [target]
        for s in ids:
            sw.targets.setdefault(s, TargetResult(s)).attempts += 1
    # acks: the first final answer of each target after its sweep started, before the next
    by_key: dict[tuple[int, int], list[Sweep]] = defaultdict(list)
    for sw in sweeps:
        by_key[(sw.command, sw.compid)].append(sw)
    for t, a in acks:
        cmd = int(a.command)
        comp = a.get_srcComponent()
        cands = by_key.get((cmd, comp)) or by_key.get((cmd, 0)) or []
        sw = None
        for c in cands:
            if c.t <= t:
                sw = c
        if sw is None:
            continue
        r = sw.targets.get(a.get_srcSystem())
        if r is None:
            if not sw.broadcast:
                continue
            r = sw.targets.setdefault(a.get_srcSystem(), TargetResult(a.get_srcSystem(), 1))
        if r.result and r.result != "IN_PROGRESS":
            continue
        r.result = RESULT_NAMES.get(int(a.result), str(int(a.result)))
        if r.result != "IN_PROGRESS":
            r.latency_s = t - sw.t
    return sweeps


def _swarm_segments(tracks: dict[int, Track], duration: float) -> list[SwarmSegment]:
    """Maximal intervals where at least half the vehicles with a node fly the same engaged
    primitive (sampled every second of log time and at every state change)."""
    nodes = [v for v in tracks.values() if v.segments]
    if not nodes:
        return []
    out: list[SwarmSegment] = []
    # every second, and at every node's state change (a short engagement falls between seconds)
    grid = sorted(set(np.arange(0.0, duration + 1.0, 1.0).tolist())
                  | {x for v in nodes for sg in v.segments for x in (sg.t0, sg.t1)})
    prev = None
    for t in grid:
        flying: dict[int, list[int]] = defaultdict(list)
        for v in nodes:
            now = [sg for sg in v.segments if sg.t0 <= t <= sg.t1 + 1.0]
            if now and now[-1].engaged and now[-1].cell is not None:
                flying[now[-1].cell].append(v.sysid)
        best = max(flying.items(), key=lambda kv: len(kv[1]), default=None)
        cell = best[0] if best and len(best[1]) >= max(1, math.ceil(len(nodes) / 2)) else None
        if cell is not None and prev is not None and prev.cell == cell:
            prev.t1 = float(t)
            prev.vehicles = sorted(set(prev.vehicles) | set(best[1]))
        elif cell is not None:
            prev = SwarmSegment(float(t), float(t), cell, sorted(best[1]))
            out.append(prev)
        else:
            prev = None
    return out


def _descriptors(seg: SwarmSegment, tracks: dict[int, Track],
                 preds: dict[int, list[tuple[float, float, float]]], rep: Any,
                 rate: float) -> None:
    """The segment's descriptors over time (vehicle seconds since its start) and the predicted
    band of its primitive."""
    scn = rep.scenario
    log = FlightLog()
    for s in seg.vehicles:
        v = tracks[s]
        k = (v.t >= seg.t0) & (v.t <= seg.t1)
        for t, x, y in zip(v.t[k], v.x[k], v.y[k]):
            log.add_position(s, (t - seg.t0) * rate, x, y)
        for t, x, y in preds.get(s, []):
            if seg.t0 <= t <= seg.t1:
                log.add_prediction(s, (t - seg.t0) * rate, x, y)
    length = (seg.t1 - seg.t0) * rate
    if not log.positions or length < MIN_SEGMENT_S:
        seg.note = f"{length:.0f} s long: too short for descriptors"
        return
    end_t = scn.time.end_snapshot_s
    seg.tau = np.arange(10.0, min(length, end_t) + 1e-9, 10.0)
    seg.series = descriptor_series(log, scn, seg.tau)
    if length >= end_t:
        seg.final = flight_descriptors(log, scn)
    else:
        seg.note = (f"{length:.0f} s of the {end_t:.0f} s an evaluation lasts: the final "
                    "descriptors are not comparable; the curves show how far it got")
    if len(seg.vehicles) != scn.agents:
        seg.note = (seg.note + "; " if seg.note else "") + \
            f"{len(seg.vehicles)} vehicles flew it (the repertoire was evolved with " \
            f"{scn.agents})"
    if rep.has_cell(seg.cell):
        el = rep.flat(seg.cell)
        p = getattr(el, "prediction", None)
        if p is not None:
            seg.band = np.column_stack([p.q10, p.mean, p.q90])
            seg.band_kind = (f"one flight's q10-q90 and mean (the file's prediction block, "
                             f"{int(p.evals) if hasattr(p, 'evals') else '?'} simulations)")
        else:
            m, sd = np.asarray(el.descriptor), np.asarray(el.descriptor_std)
            sd = np.where(np.isfinite(sd), sd, 0.0)
            seg.band = np.column_stack([m - sd, m, m + sd])
            seg.band_kind = ("the filed evolution mean ± std (this repertoire has no "
                             "prediction block: the spread of a mean of "
                             f"{int(el.n_evals)} evaluations, narrower than one flight's)")
    else:
        seg.note = (seg.note + "; " if seg.note else "") + \
            f"cell {seg.cell} is not in the repertoire given: no prediction"


def _read_audit(path: Path) -> list[dict[str, Any]]:
    out = []
    try:
        for line in path.read_text(errors="replace").splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue
    except OSError:
        return []
    return out


def lost_vehicles(flight: Flight) -> list[int]:
    """Vehicles silent for longer than the GCS's LOST threshold at some point."""
    return sorted(s for s, v in flight.tracks.items()
                  if any(b - a > LOST_S for a, b in v.silences))
