"""Commands to the swarm with acknowledgement sweeps, and the audit log.

A :class:`Sweep` sends one ``COMMAND_LONG`` to a set of vehicles and waits for each one's
``COMMAND_ACK``: optionally one broadcast first (sysid 0), then every ``retry_s`` a targeted copy
(with ``confirmation`` incremented, as MAVLink's command protocol says) to each vehicle that has not
answered, until all have answered or ``timeout_s`` has passed. ``IN_PROGRESS`` acks keep it waiting;
any other result is final for that vehicle. Every send and every ack goes to the :class:`AuditLog`.
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from mfbase.autopilots import Autopilot
from mfbase.errors import MfswarmError
from onboard.node import CMD_ENGAGE, CMD_SELECT

from .fleet import ONBOARD_COMPID, AckState

M = mavlink
#: The onboard node's commands (docs/onboard.md), as the node defines them.
MAV_CMD_SELECT_PRIMITIVE = CMD_SELECT
MAV_CMD_ENGAGE = CMD_ENGAGE
AUTOPILOT_COMPID = M.MAV_COMP_ID_AUTOPILOT1
NAN = float("nan")

#: MAV_RESULT -> pymavlink's name without the prefix (TEMPORARILY_REJECTED shortened as before);
#: CANCELLED (6) is missing from some pymavlink dialects.
RESULT_NAMES = {
    **{value: entry.name.removeprefix("MAV_RESULT_")
       for value, entry in M.enums["MAV_RESULT"].items() if not entry.name.endswith("ENUM_END")},
    M.MAV_RESULT_TEMPORARILY_REJECTED: "TEMP_REJECTED",
    getattr(M, "MAV_RESULT_CANCELLED", 6): "CANCELLED",
}


@dataclass(frozen=True)
class CommandSpec:
    """What to send.

    Attributes:
        short: short name shown in the table (``ARM``, ``TKO``, ``LND``, ``RTL``, ``SEL``, ...).
        title: human name for messages and the audit log.
        command: MAV_CMD number.
        compid: target component (1 autopilot, 191 onboard node).
        params: the 7 parameters, or a function sysid -> 7 parameters (per-vehicle values).
        broadcast: send one sysid-0 copy first (when the targets are every known vehicle).
        timeout_s: this command's ack timeout [s] (None: the dispatcher's).
        only: which targets the command is for (None: all); with a chain the others pass on
            to the next command (e.g. GUIDED before an ArduPilot take-off, nothing for PX4).
    """

    short: str
    title: str
    command: int
    compid: int
    params: tuple[float, ...] | Callable[[int], tuple[float, ...]]
    broadcast: bool = False
    timeout_s: float | None = None
    only: Callable[[int], bool] | None = None

    def params_for(self, sysid: int) -> tuple[float, ...]:
        p = self.params(sysid) if callable(self.params) else self.params
        return tuple(float(x) for x in p) + (0.0,) * (7 - len(p))


def arm(on: bool = True) -> CommandSpec:
    """MAV_CMD_COMPONENT_ARM_DISARM."""
    return CommandSpec("ARM" if on else "DSRM", "arm" if on else "disarm",
                       M.MAV_CMD_COMPONENT_ARM_DISARM, AUTOPILOT_COMPID, (1.0 if on else 0.0,))


def takeoff(param7: Callable[[int], float]) -> CommandSpec:
    """MAV_CMD_NAV_TAKEOFF; param7 per vehicle: PX4 the target altitude AMSL [m] (NaN: its
    default), ArduPilot the altitude above home (:meth:`Autopilot.takeoff_param7`)."""
    return CommandSpec("TKO", "take off", M.MAV_CMD_NAV_TAKEOFF, AUTOPILOT_COMPID,
                       lambda s: (NAN, 0.0, 0.0, NAN, NAN, NAN, param7(s)))


def set_mode(autopilot_of: Callable[[int], Autopilot | None], name: Callable[[Autopilot],
             str | None], short: str = "MODE", title: str = "set mode") -> CommandSpec:
    """MAV_CMD_DO_SET_MODE in each vehicle's autopilot's form (:mod:`mfbase.autopilots`): mode
    ``name(autopilot)``; vehicles whose autopilot is unknown or has no such mode (None) are
    left out (:attr:`CommandSpec.only`)."""
    def params(s: int) -> tuple[float, ...]:
        ap = autopilot_of(s)
        mode = name(ap) if ap is not None else None
        return ap.set_mode_params(mode) if ap is not None and mode is not None else (0.0,)

    def only(s: int) -> bool:
        ap = autopilot_of(s)
        return ap is not None and name(ap) is not None

    return CommandSpec(short, title, M.MAV_CMD_DO_SET_MODE, AUTOPILOT_COMPID, params,
                       only=only)


def land() -> CommandSpec:
    """MAV_CMD_NAV_LAND at the current position."""
    return CommandSpec("LND", "land", M.MAV_CMD_NAV_LAND, AUTOPILOT_COMPID,
                       (0.0, 0.0, 0.0, NAN, NAN, NAN, NAN))


def return_home() -> CommandSpec:
    """MAV_CMD_NAV_RETURN_TO_LAUNCH."""
    return CommandSpec("RTL", "return", M.MAV_CMD_NAV_RETURN_TO_LAUNCH, AUTOPILOT_COMPID, ())


def select_primitive(flat_index: int, repertoire_id: int, broadcast: bool) -> CommandSpec:
    """MAV_CMD_USER_1 to the onboard nodes: param1 = flat cell index, param2 = repertoire id
    (both float32-exact integers: < 2**24)."""
    if not 0 <= flat_index < 2**24 or not 0 <= repertoire_id < 2**24:
        raise MfswarmError(f"cell index {flat_index} or repertoire id {repertoire_id} does not "
                           "fit a float32 parameter exactly")
    return CommandSpec("SEL", f"select primitive {flat_index}", MAV_CMD_SELECT_PRIMITIVE,
                       ONBOARD_COMPID, (float(flat_index), float(repertoire_id)), broadcast)


def engage(on: bool, broadcast: bool, timeout_s: float | None = None) -> CommandSpec:
    """MAV_CMD_USER_2 to the onboard nodes: param1 1 = fly the active primitive, 0 = stop."""
    return CommandSpec("ENG" if on else "DIS", "engage" if on else "disengage", MAV_CMD_ENGAGE,
                       ONBOARD_COMPID, (1.0 if on else 0.0,), broadcast, timeout_s)


class AuditLog:
    """JSON lines, one per event: ``{"t": unix_s, "event": "send"|"ack"|"done"|..., ...}``.
    Each line is written and flushed at once (a ground station's record must survive a crash)."""

    def __init__(self, path: str | os.PathLike[str] | None,
                 clock: Callable[[], float] = time.time) -> None:
        self.path = Path(path) if path is not None else None
        self.clock = clock
        self.events: list[dict[str, Any]] = []
        self._f = None
        if self.path is not None:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self._f = open(self.path, "a", encoding="utf-8")  # noqa: SIM115
            except OSError as exc:
                raise MfswarmError(f"--audit {self.path}: cannot open it for writing "
                                   f"({exc.strerror}); choose a writable path") from None

    def write(self, event: str, **fields: Any) -> dict[str, Any]:
        rec = {"t": round(self.clock(), 6), "event": event, **fields}
        self.events.append(rec)
        if len(self.events) > 10000:
            del self.events[:5000]
        if self._f is not None:
            self._f.write(json.dumps(rec, allow_nan=False, default=_jsonable) + "\n")
            self._f.flush()
        return rec

    def write_session(self, repertoire: Any = None,
                      repertoire_path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
        """The line an audit log starts with: the software (``mfswarm --version``) and the
        repertoire the operator picks from (its file, absolute, its id and size), so that
        ``mfswarm report`` reads the flight against the repertoire that was flown rather than
        whatever file is the default on the day of the analysis."""
        from mfbase.version import software_version

        rep: dict[str, Any] = {"repertoire": None}
        if repertoire is not None:
            rep = {"repertoire": (str(Path(repertoire_path).resolve())
                                  if repertoire_path is not None else None),
                   "repertoire_id": int(repertoire.repertoire_id),
                   "elites": len(repertoire)}
        return self.write("session", software=f"mfswarm {software_version()}", **rep)

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


def _jsonable(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return str(x)


def _clean(p: Iterable[float]) -> list[float | None]:
    return [x if math.isfinite(x) else None for x in p]


@dataclass
class Sweep:
    """One command to a set of vehicles, tracked to the last acknowledgement.

    Args:
        spec: what to send.
        targets: sysids.
        send: ``send(message, sysid_or_0)`` -> datagrams sent (the link's ``send``).
        audit: where every send and ack is recorded.
        retry_s: seconds between retries to the vehicles that have not answered.
        timeout_s: give up on the silent ones after this many seconds.
        on_change: called with the sysids whose state changed.
        clock: monotonic seconds.
    """

    spec: CommandSpec
    targets: list[int]
    send: Callable[[Any, int], int]
    audit: AuditLog
    retry_s: float = 0.5
    timeout_s: float = 5.0
    on_change: Callable[[list[int]], None] | None = None
    clock: Callable[[], float] = time.monotonic
    states: dict[int, AckState] = field(default_factory=dict)
    sweep_id: int = 0
    started: float = 0.0
    finished: float | None = None
    _done: asyncio.Event | None = None

    def __post_init__(self) -> None:
        self.targets = sorted(set(self.targets))
        self.states = {s: AckState(self.spec.short) for s in self.targets}

    @property
    def pending(self) -> list[int]:
        """Targets that have not answered (yet)."""
        return [s for s, a in self.states.items() if a.state == "pending"]

    def summary(self) -> dict[str, list[int]]:
        """state -> sysids."""
        out: dict[str, list[int]] = {"ok": [], "pending": [], "rejected": [], "timeout": []}
        for s, a in self.states.items():
            out[a.state].append(s)
        return out

    def _message(self, sysid: int, confirmation: int) -> Any:
        p = self.spec.params_for(sysid)
        return M.MAVLink_command_long_message(sysid, self.spec.compid, self.spec.command,
                                              min(confirmation, 255), *p)

    def _send_to(self, sysid: int, attempt: int) -> None:
        n = self.send(self._message(sysid, attempt - 1), sysid)
        self.audit.write("send", sweep=self.sweep_id, command=self.spec.command,
                         name=self.spec.title, target_system=sysid,
                         target_component=self.spec.compid, attempt=attempt,
                         params=_clean(self.spec.params_for(sysid or self.targets[0])),
                         datagrams=n)

    def on_ack(self, sysid: int, compid: int, result: int) -> bool:
        """An ack arrived; True if it belonged to this sweep."""
        a = self.states.get(sysid)
        if a is None or compid != self.spec.compid or self.finished is not None:
            return False
        name = RESULT_NAMES.get(result, str(result))
        self.audit.write("ack", sweep=self.sweep_id, command=self.spec.command,
                         name=self.spec.title, sysid=sysid, compid=compid, result=name,
                         latency_s=round(self.clock() - self.started, 4),
                         duplicate=a.state != "pending")
        if a.state != "pending":
            return True
        if result == M.MAV_RESULT_IN_PROGRESS:
            a.result = name
        else:
            a.result = name
            a.state = "ok" if result == M.MAV_RESULT_ACCEPTED else "rejected"
        if self.on_change is not None:
            self.on_change([sysid])
        if not self.pending and self._done is not None:
            self._done.set()
        return True

    async def run(self) -> dict[str, list[int]]:
        """Send, retry and wait; returns :meth:`summary`."""
        self._done = asyncio.Event()
        self.started = self.clock()
        self.audit.write("command", sweep=self.sweep_id, command=self.spec.command,
                         name=self.spec.title, targets=self.targets,
                         target_component=self.spec.compid, broadcast=self.spec.broadcast,
                         retry_s=self.retry_s, timeout_s=self.timeout_s)
        attempt = 1
        if self.spec.broadcast:
            self._send_to(0, 1)
            for a in self.states.values():
                a.attempts = 1
        else:
            for s in self.targets:
                self._send_to(s, 1)
                self.states[s].attempts = 1
        if self.on_change is not None:
            self.on_change(list(self.targets))
        deadline = self.started + self.timeout_s
        while self.pending:
            now = self.clock()
            if now >= deadline:
                break
            try:
                await asyncio.wait_for(self._done.wait(), min(self.retry_s, deadline - now))
            except TimeoutError:
                pass
            if not self.pending or self.clock() >= deadline:
                break
            attempt += 1
            for s in self.pending:
                a = self.states[s]
                a.attempts += 1
                self._send_to(s, a.attempts)
            if self.on_change is not None:
                self.on_change(self.pending)
        silent = self.pending
        for s in silent:
            self.states[s].state = "timeout"
        self.finished = self.clock()
        if silent and self.on_change is not None:
            self.on_change(silent)
        summ = self.summary()
        self.audit.write("done", sweep=self.sweep_id, command=self.spec.command,
                         name=self.spec.title, accepted=summ["ok"], rejected=summ["rejected"],
                         no_ack=summ["timeout"], results={str(s): a.result for s, a in
                                                          self.states.items()},
                         duration_s=round(self.finished - self.started, 4))
        return summ


class Dispatcher:
    """Runs sweeps and routes acks to the one that is waiting for them (newest first)."""

    def __init__(self, send: Callable[[Any, int], int], audit: AuditLog,
                 clock: Callable[[], float] = time.monotonic, retry_s: float = 0.5,
                 timeout_s: float = 5.0) -> None:
        self.send = send
        self.audit = audit
        self.clock = clock
        self.retry_s = retry_s
        self.timeout_s = timeout_s
        self.active: list[Sweep] = []
        self.history: list[Sweep] = []
        self._next_id = 1

    def new_sweep(self, spec: CommandSpec, targets: Iterable[int],
                  on_change: Callable[[list[int]], None] | None = None) -> Sweep:
        timeout = spec.timeout_s if spec.timeout_s is not None else self.timeout_s
        sw = Sweep(spec, list(targets), self.send, self.audit, min(self.retry_s, timeout),
                   timeout, on_change, self.clock, sweep_id=self._next_id)
        self._next_id += 1
        return sw

    async def run(self, sweep: Sweep) -> dict[str, list[int]]:
        self.active.append(sweep)
        try:
            return await sweep.run()
        finally:
            self.active.remove(sweep)
            self.history.append(sweep)
            del self.history[:-50]

    def on_ack(self, sysid: int, compid: int, msg: Any) -> None:
        """Route a COMMAND_ACK (from :class:`gcs.fleet.Fleet`)."""
        if getattr(msg, "target_system", 0) not in (0, 255):
            return
        for sw in reversed(self.active):
            if sw.spec.command == msg.command and sw.on_ack(sysid, compid, int(msg.result)):
                return
        self.audit.write("ack", sweep=None, command=int(msg.command), sysid=sysid,
                         compid=compid, result=RESULT_NAMES.get(int(msg.result),
                                                                str(msg.result)),
                         unsolicited=True)
