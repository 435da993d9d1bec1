"""Simulator configuration and the fault specification language shared by flags and tests."""

from __future__ import annotations

import math
import socket
from dataclasses import dataclass, field
from pathlib import Path

from mfbase.autopilots import Autopilot, parse_autopilots
from mfbase.errors import MfswarmError
from mfbase.ports import DEFAULT_PORT_BASE, check_plan
from mfbase.scenario import Scenario

FAULT_KINDS = ("kill", "gps", "battery", "link", "radio")


@dataclass(frozen=True)
class FaultSpec:
    """A fault to inject at simulated time ``at_s`` into vehicles ``sysids``.

    kinds: ``kill`` (the vehicle dies: it falls and goes silent), ``gps`` (GPS loss; ``value`` > 0
    restores it after ``value`` s), ``battery`` (the battery jumps to ``value`` of its capacity,
    default 0.06 = critical -> return), ``link`` (the vehicle's autopilot port goes deaf and mute
    for ``value`` s, 0 = for ever), ``radio`` (its swarm radio link fails for ``value`` s, 0 = for
    ever).
    """

    at_s: float
    kind: str
    sysids: tuple[int, ...]
    value: float = 0.0


def parse_fault(text: str, vehicles: int) -> FaultSpec:
    """Parse ``[T@]KIND[=VALUE]:SYSIDS`` (SYSIDS: ``3``, ``1,2,5``, ``2-4`` or ``all``)."""
    hint = ("expected [T@]KIND[=VALUE]:SYSIDS, e.g. 30@kill:3, gps:1,2, 10@link=5:all, "
            f"battery=0.1:2-4; KIND one of {', '.join(FAULT_KINDS)}")
    s = text.strip()
    at = 0.0
    try:
        if "@" in s:
            t, s = s.split("@", 1)
            at = float(t)
        head, ids = s.split(":", 1)
        value = 0.0
        if "=" in head:
            head, v = head.split("=", 1)
            value = float(v)
        kind = head.strip().lower()
    except (ValueError, IndexError) as exc:
        raise MfswarmError(f"--fault {text!r}: {hint}") from exc
    if kind not in FAULT_KINDS:
        raise MfswarmError(f"--fault {text!r}: {hint}")
    try:
        sysids = parse_sysids(ids, vehicles)
    except ValueError as exc:  # the form is right, the vehicles are not
        raise MfswarmError(f"--fault {text!r}: {exc}") from None
    if kind not in FAULT_KINDS or not math.isfinite(at) or at < 0 or not math.isfinite(value):
        raise MfswarmError(f"--fault {text!r}: {hint}")
    if kind == "battery" and value == 0.0:
        value = 0.06
    if kind == "battery" and not 0 < value < 1:
        raise MfswarmError(f"--fault {text!r}: battery level must be in (0, 1), got {value}")
    return FaultSpec(at, kind, sysids, value)


def parse_sysids(text: str, vehicles: int) -> tuple[int, ...]:
    """``3``, ``1,2,5``, ``2-4`` or ``all`` -> sorted sysids, each checked against 1..vehicles."""
    text = text.strip().lower()
    if text == "all":
        return tuple(range(1, vehicles + 1))
    out: set[int] = set()
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                a, b = (int(x) for x in part.split("-", 1))
                out.update(range(a, min(b, vehicles + 1) + 1))
            else:
                out.add(int(part))
        except ValueError:
            raise ValueError(f"sysids {text!r}: expected 3, 1,2,5, 2-4 or all") from None
    bad = sorted(s for s in out if not 1 <= s <= vehicles)
    if bad or not out:
        which = f"vehicle {bad[0]}" if bad else "no vehicle"
        raise ValueError(f"{which} does not exist: this simulator has vehicles 1..{vehicles} "
                         f"(--vehicles {vehicles})")
    return tuple(sorted(out))


def parse_endpoint(text: str) -> tuple[str, int]:
    """A ``--gcs`` destination: ``udp:HOST:PORT``, ``udpout:HOST:PORT`` or bare ``HOST:PORT``
    -> (host, port), parsed by the project's one connection-string parser
    (:func:`mfbase.mavlink.parse_url`). The simulator sends to it, as PX4 SITL sends to QGC, so
    ``udp:`` names the destination here; listening, multicast and serial forms are refused."""
    from mfbase.mavlink import parse_url

    s = text.strip()
    scheme = s.partition(":")[0].lower()
    if scheme not in ("udp", "udpin", "udpout", "udpmcast", "serial") and not s.startswith("/"):
        s = f"udpout:{s}"  # bare HOST:PORT
    forms = "expected a UDP destination udp:HOST:PORT, e.g. udp:127.0.0.1:14550"
    try:
        ep = parse_url(s, "--gcs")
    except MfswarmError as exc:  # keep the parser's diagnosis, name the forms --gcs takes
        problem = str(exc).split("; expected")[0].replace(repr(s), repr(text))
        raise MfswarmError(f"{problem}; {forms}") from None
    if scheme in ("udpin", "udpmcast", "serial") or s.startswith("/"):
        raise MfswarmError(f"--gcs {text!r}: the simulator sends telemetry there; {forms}")
    if not s.partition(":")[2].rpartition(":")[0]:
        raise MfswarmError(f"--gcs {text!r}: no HOST; {forms}")
    return resolve_host(ep.host, ep.port, f"--gcs {text!r}"), ep.port


def resolve_host(host: str, port: int, what: str) -> str:
    """``host`` as an IPv4 address, resolved once now: a name that does not resolve is a
    mistake to report before the start (the simulator would otherwise send nowhere, and look
    the name up again, blocking, on every packet)."""
    try:
        infos = socket.getaddrinfo(host, port, socket.AF_INET, socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        reason = exc.strerror if isinstance(exc, socket.gaierror) else str(exc)
        raise MfswarmError(f"{what}: cannot resolve host {host!r} ({reason}); give an IPv4 "
                           "address or a name that resolves, e.g. udp:127.0.0.1:14550") from None
    return infos[0][4][0]


def _loopback(addr: str) -> bool:
    return addr.startswith("127.")


DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "BATTERY_STATUS": 1.0,
    "GPS_RAW_INT": 1.0,
    "HOME_POSITION": 0.5,
    "ALTITUDE": 1.0,
    "GLOBAL_POSITION_INT": 5.0,
    "LOCAL_POSITION_NED": 5.0,
    "ATTITUDE": 10.0,
    "POSITION_TARGET_LOCAL_NED": 5.0,
    "SYSTEM_TIME": 0.0,  # off: in lockstep it is the tick, sent to the participants only
}


@dataclass
class SimConfig:
    """Everything ``mfswarm sim`` needs. Times in simulated seconds unless stated."""

    vehicles: int
    scenario: Scenario
    gcs: list[tuple[str, int]] = field(default_factory=lambda: [("127.0.0.1", 14550)])
    speed: float = 1.0
    seed: int = 0
    bind: str = "127.0.0.1"
    port_base: int = DEFAULT_PORT_BASE
    emitter: int = 0
    physics_hz: float = 20.0
    rss_hz: float = 1.0
    rss_distance: str = "2d"
    radio_range_m: float = 0.0
    radio_loss: float = 0.0
    radio_latency_s: float = 0.0
    radio_jitter_s: float = 0.0
    radio_telemetry_hz: float = 2.0
    radio_fail: tuple[int, ...] = ()
    battery_s: float = 1800.0
    faults: list[FaultSpec] = field(default_factory=list)
    signing_key: bytes | None = None
    stats_path: Path | None = None
    duration_s: float | None = None
    rates_hz: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_RATES_HZ))
    quiet: bool = False
    lockstep: bool = False
    lockstep_participants: int | None = None  # None: one per vehicle
    lockstep_join_timeout_s: float = 120.0  # wall seconds
    lockstep_timeout_s: float = 10.0  # wall seconds
    autostart_alt_m: float | None = None
    autopilot: str = "px4"  # px4, ardupilot, or a list repeated over the fleet (px4,ardupilot)

    def autopilots(self) -> tuple[Autopilot, ...]:
        """One personality per vehicle (sysid order), from ``autopilot``."""
        try:
            return parse_autopilots(self.autopilot, self.vehicles)
        except ValueError as exc:
            raise MfswarmError(f"--autopilot {self.autopilot!r}: {exc}") from None

    def validate(self) -> None:
        """Raise :class:`MfswarmError` naming the first impossible setting."""
        check_plan(self.port_base, self.vehicles, [p for _, p in self.gcs])
        if _loopback(self.bind):
            far = [f"{h}:{p}" for h, p in self.gcs if not _loopback(h)]
            if far:
                raise MfswarmError(f"--gcs {far[0]}: not reachable from --bind {self.bind} "
                                   "(a loopback socket cannot send off the machine); add "
                                   "--bind 0.0.0.0 or an address of this machine's network")
        checks = [
            (self.speed > 0 and (math.isfinite(self.speed) or self.lockstep), "--speed",
             "must be > 0 (max, as fast as possible, needs --lockstep)"),
            (1 <= self.physics_hz <= 1000, "--physics-hz", "must be in 1..1000"),
            (0 <= self.rss_hz <= 100, "--rss-hz", "must be in 0..100 (0 = off)"),
            (self.rss_distance in ("2d", "3d"), "--rss-distance", "must be 2d or 3d"),
            (self.radio_range_m >= 0, "--radio-range", "must be >= 0 (0 = unlimited)"),
            (0 <= self.radio_loss <= 1, "--radio-loss", "must be a probability in [0, 1]"),
            (self.radio_latency_s >= 0, "--radio-latency", "must be >= 0 s"),
            (self.radio_jitter_s >= 0, "--radio-jitter", "must be >= 0 s"),
            (0 <= self.radio_telemetry_hz <= 50, "--radio-telemetry-hz", "must be in 0..50"),
            (self.battery_s > 0, "--battery-minutes", "must be > 0"),
            (0 <= self.emitter < len(self.scenario.emitters), "--emitter",
             f"must be in 0..{len(self.scenario.emitters) - 1} (the scenario's emitters)"),
            (self.duration_s is None or self.duration_s > 0, "--duration", "must be > 0 s"),
            (self.lockstep_participants is None or 0 <= self.lockstep_participants <= 10000,
             "--lockstep-participants", "must be in 0..10000"),
            (0 < self.lockstep_join_timeout_s <= 86400, "--lockstep-join-timeout",
             "must be in (0, 86400] s"),
            (0 < self.lockstep_timeout_s <= 3600, "--lockstep-timeout", "must be in (0, 3600] s"),
            (self.autostart_alt_m is None or 0.5 <= self.autostart_alt_m <= 500, "--autostart",
             "must be in 0.5..500 m above home"),
        ]
        for ok, flag, msg in checks:
            if not ok:
                raise MfswarmError(f"{flag}: {msg}")
        self.autopilots()
