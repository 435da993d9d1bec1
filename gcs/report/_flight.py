"""The result types of a flight's analysis (:func:`gcs.report.analysis.analyse` fills them; the
figures and the page read them): per vehicle a :class:`Track` with its primitive
:class:`Segment` s, the command :class:`Sweep` s, :class:`Event` s, the swarm's
:class:`SwarmSegment` s, all in one :class:`Flight`. Private: import them from
:mod:`gcs.report.analysis`.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass
class Segment:
    """What one onboard node did from ``t0`` to ``t1`` [log s]: ``cell`` (flat index, None: no
    primitive) and whether it was engaged (flying it)."""

    t0: float
    t1: float
    cell: int | None
    engaged: bool


@dataclass
class Track:
    """One vehicle. Arrays are (K,) over its position reports; x, y [m] in the report's frame
    (east, north), alt [m] above home."""

    sysid: int
    autopilot: str = "?"
    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    boot: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lat: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lon: np.ndarray = field(default_factory=lambda: np.zeros(0))
    x: np.ndarray = field(default_factory=lambda: np.zeros(0))
    y: np.ndarray = field(default_factory=lambda: np.zeros(0))
    alt: np.ndarray = field(default_factory=lambda: np.zeros(0))
    modes: list[tuple[float, str]] = field(default_factory=list)
    armed: list[tuple[float, bool]] = field(default_factory=list)
    segments: list[Segment] = field(default_factory=list)
    first: float = math.inf
    last: float = -math.inf
    rx: int = 0
    lost: int = 0
    loss_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    loss_pct: np.ndarray = field(default_factory=lambda: np.zeros(0))
    silences: list[tuple[float, float]] = field(default_factory=list)

    @property
    def loss_total_pct(self) -> float:
        n = self.rx + self.lost
        return 100.0 * self.lost / n if n else math.nan


@dataclass
class TargetResult:
    sysid: int
    attempts: int = 0
    result: str = ""  # MAV_RESULT name, '' = no final ack
    latency_s: float = math.nan


@dataclass
class Sweep:
    """One command to a set of vehicles and what each answered."""

    t: float
    name: str
    command: int
    compid: int
    source: int
    targets: dict[int, TargetResult] = field(default_factory=dict)
    broadcast: bool = False

    def counts(self) -> Counter:
        return Counter(r.result or "NO ACK" for r in self.targets.values())


@dataclass
class Event:
    t: float
    sysid: int
    compid: int
    severity: int
    text: str
    failsafe: bool = False


@dataclass
class SwarmSegment:
    """The swarm flying one primitive: from ``t0`` to ``t1`` [log s], ``vehicles`` engaged on
    ``cell``. ``tau`` [vehicle s since t0] and ``series`` (len(tau), 3) the descriptors over
    time; ``final`` (3,) the scenario's descriptors when the segment reached the end snapshot
    (else None); ``band`` the predicted band per axis (lo, mid, hi) and ``band_kind``."""

    t0: float
    t1: float
    cell: int
    vehicles: list[int]
    label: str = ""
    tau: np.ndarray = field(default_factory=lambda: np.zeros(0))
    series: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    final: np.ndarray | None = None
    band: np.ndarray | None = None  # (3, 3): per axis (lo, mid, hi)
    band_kind: str = ""
    note: str = ""


@dataclass
class Flight:
    """Everything the report shows."""

    source: Path
    start_unix: float
    duration_s: float
    n_messages: int
    warnings: list[str]
    tracks: dict[int, Track]
    sweeps: list[Sweep]
    events: list[Event]
    swarm_segments: list[SwarmSegment]
    ground: list[int]
    clock_rate: float
    frame: str
    area: tuple[float, float] | None
    audit: list[dict[str, Any]]
    types: Counter
    notes: list[str] = field(default_factory=list)
