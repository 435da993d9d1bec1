"""Live behaviour descriptors of the flying swarm, comparable with the repertoire's (MODEL 6).

Computed on the ground from what the GCS hears (positions from ``GLOBAL_POSITION_INT``, emitter
predictions from the onboard nodes' ``DEBUG_VECT`` ``EMIT``), each in [0, 1] like the archive:

* **exploration** (MODEL 4.1, 6.2): a shared count grid of ``cell_size`` cells, incremented when a
  vehicle enters a cell (its first position counts). The descriptor is the upper median of the
  counts divided by the scenario's normaliser scaled to the time elapsed since the count started
  (``N v_max t / cell_size / n_cells``), i.e. the rate that reaches the repertoire's value if it
  holds until the end of an evaluation.
* **network** (MODEL 6.3, with true connected components): the area of the union of discs of
  radius ``comm_radius`` around the members of the largest group of vehicles linked at distance
  < ``comm_radius``, over ``N pi r^2 / 2``, capped at 1 (a raster estimate, 5 m resolution).
* **localization** (MODEL 6.4): the mean distance of the latest (up to 20 per vehicle) emitter
  predictions from their mean, over the scenario's normaliser (500 m), capped at 1.

The live panel sets them beside what the repertoire says one flight of the active primitive
gives (:class:`Band`, :func:`bands_of`): the single-flight band q10-q90 and mean where the file
has predictions (``mfswarm repertoire predict``), else the stored evolution mean, marked as such.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from repertoires.repertoire import Elite

HISTORY = 120  # samples kept for the sparklines
AXES = ("exploration", "network", "localization")


@dataclass(frozen=True)
class Band:
    """What the repertoire says one flight of a primitive gives on one descriptor: the
    single-flight prediction (mean and q10-q90) if the file has one, else the stored evolution
    mean and its std (which is the spread of a mean of few simulations, not of one flight).

    Attributes:
        mean: predicted (or stored) mean. lo, hi: q10 and q90, None without a prediction.
        std: the stored std (NaN if unknown). wide: the band spans > 1/3 of the axis.
        predicted: True if from a prediction block.
    """

    mean: float
    lo: float | None = None
    hi: float | None = None
    std: float = math.nan
    wide: bool = False
    predicted: bool = False

    def where(self, x: float | None) -> str:
        """``"lo"`` / ``"in"`` / ``"hi"``: a live value against the band; ``""`` without a band
        or a value."""
        if x is None or self.lo is None or self.hi is None:
            return ""
        return "lo" if x < self.lo else "hi" if x > self.hi else "in"

    def text(self) -> str:
        """``.25-.47 mean .36 !`` (the single-flight band q10-q90 and mean; ``!``: a wide
        band), or ``filed 0.53±0.01`` (no prediction: the stored mean and the std of its few
        simulations)."""
        if self.predicted and self.lo is not None and self.hi is not None:
            return (f"{compact(self.lo)}-{compact(self.hi)} mean {compact(self.mean)}"
                    + (" !" if self.wide else ""))
        sd = f"±{self.std:.2f}" if math.isfinite(self.std) else ""
        return f"filed {self.mean:.2f}{sd}"


def compact(x: float) -> str:
    """A descriptor in three characters: 0.364 -> '.36', 0.999 -> '1.0', 1.234 -> '1.2'."""
    v = round(float(x), 2)
    if 0 <= v < 1:
        return f"{v:.2f}"[1:]
    return f"{v:.1f}" if abs(v) < 10 else f"{v:.0f}"


def bands_of(el: Elite) -> dict[str, Band]:
    """Per descriptor name, the :class:`Band` of an elite."""
    p = el.prediction
    if p is None:
        return {n: Band(float(el.descriptor[k]), std=float(el.descriptor_std[k]))
                for k, n in enumerate(AXES)}
    return {n: Band(float(p.mean[k]), float(p.q10[k]), float(p.q90[k]),
                    float(el.descriptor_std[k]), bool(p.wide[k]), True)
            for k, n in enumerate(AXES)}


@dataclass
class LiveDescriptors:
    """Rolling live descriptors.

    Args:
        width_m, height_m: the area [m].
        cell_size_m: coverage cell [m].
        comm_radius_m: link radius [m].
        v_max_mps: the scenario's maximum speed [m/s].
        loc_norm_m: the localization normaliser [m].
    """

    width_m: float = 1000.0
    height_m: float = 1000.0
    cell_size_m: float = 100.0
    comm_radius_m: float = 200.0
    v_max_mps: float = 10.0
    loc_norm_m: float = 500.0
    exploration: deque = field(default_factory=lambda: deque(maxlen=HISTORY))
    network: deque = field(default_factory=lambda: deque(maxlen=HISTORY))
    localization: deque = field(default_factory=lambda: deque(maxlen=HISTORY))

    def __post_init__(self) -> None:
        self.nx = max(1, int(math.ceil(self.width_m / self.cell_size_m)))
        self.ny = max(1, int(math.ceil(self.height_m / self.cell_size_m)))
        self.reset()

    def reset(self, t0: float | None = None) -> None:
        """Restart the coverage count (e.g. when a primitive is engaged); ``t0`` [s]."""
        self.counts = np.zeros((self.nx, self.ny), dtype=np.int64)
        self.prev_cell: dict[int, tuple[int, int]] = {}
        self.t0 = t0
        self.exploration.clear()
        self.network.clear()
        self.localization.clear()

    def cell_of(self, x: float, y: float) -> tuple[int, int]:
        i = min(max(int(x // self.cell_size_m), 0), self.nx - 1)
        j = min(max(int(y // self.cell_size_m), 0), self.ny - 1)
        return i, j

    def observe(self, sysid: int, x: float, y: float) -> None:
        """A position report of vehicle ``sysid`` (area frame, m)."""
        c = self.cell_of(x, y)
        if self.prev_cell.get(sysid) != c:
            self.prev_cell[sysid] = c
            self.counts[c] += 1

    def sample(self, t: float, positions: np.ndarray, predictions: np.ndarray) -> tuple[
            float, float, float | None]:
        """Compute the three descriptors now and append them to the histories.

        Args:
            t: time [s] (the count's clock).
            positions: (N, 2) area-frame positions [m] of the live vehicles.
            predictions: (P, 2) emitter predictions [m] (P may be 0).
        Returns:
            (exploration, network, localization or None without predictions).
        """
        if self.t0 is None:
            self.t0 = t
        e = self.exploration_now(t, len(positions))
        n = network_coverage(positions, self.comm_radius_m)
        loc = localization_spread(predictions, self.loc_norm_m)
        self.exploration.append(e)
        self.network.append(n)
        if loc is not None:
            self.localization.append(loc)
        return e, n, loc

    def exploration_now(self, t: float, n_agents: int) -> float:
        elapsed = t - (self.t0 if self.t0 is not None else t)
        if n_agents <= 0 or elapsed <= 0:
            return 0.0
        flat = np.sort(self.counts.ravel())
        median = float(flat[len(flat) // 2])
        norm = n_agents * self.v_max_mps * elapsed / self.cell_size_m / flat.size
        return median / norm if norm > 0 else 0.0


def components(positions: np.ndarray, radius: float) -> list[list[int]]:
    """Connected components of the graph 'distance < radius', largest first (ties: lowest
    index first)."""
    n = len(positions)
    if n == 0:
        return []
    d = np.hypot(positions[:, None, 0] - positions[None, :, 0],
                 positions[:, None, 1] - positions[None, :, 1])
    adj = d < radius
    seen = np.zeros(n, dtype=bool)
    comps: list[list[int]] = []
    for s in range(n):
        if seen[s]:
            continue
        stack = [s]
        seen[s] = True
        comp = []
        while stack:
            a = stack.pop()
            comp.append(a)
            nb = np.flatnonzero(adj[a] & ~seen)
            seen[nb] = True
            stack.extend(nb.tolist())
        comps.append(sorted(comp))
    comps.sort(key=lambda c: (-len(c), c[0]))
    return comps


def network_coverage(positions: np.ndarray, radius: float, res_m: float = 5.0) -> float:
    """Union-of-discs area of the largest linked group over N pi r^2 / 2, capped at 1."""
    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    n = len(pos)
    if n == 0 or radius <= 0:
        return 0.0
    group = pos[components(pos, radius)[0]]
    lo = group.min(axis=0) - radius
    hi = group.max(axis=0) + radius
    xs = np.arange(lo[0] + res_m / 2, hi[0], res_m)
    ys = np.arange(lo[1] + res_m / 2, hi[1], res_m)
    covered = np.zeros((len(xs), len(ys)), dtype=bool)
    r2 = radius * radius
    for gx, gy in group:
        ix0, ix1 = np.searchsorted(xs, [gx - radius, gx + radius])
        iy0, iy1 = np.searchsorted(ys, [gy - radius, gy + radius])
        dx = (xs[ix0:ix1] - gx)[:, None]
        dy = (ys[iy0:iy1] - gy)[None, :]
        covered[ix0:ix1, iy0:iy1] |= dx * dx + dy * dy <= r2
    area = covered.sum() * res_m * res_m
    return float(min(1.0, area / (n * math.pi * r2 / 2.0)))


def localization_spread(predictions: np.ndarray, norm_m: float) -> float | None:
    """Mean distance of the predictions from their mean over ``norm_m``, capped at 1; None if
    there are none."""
    p = np.asarray(predictions, dtype=float).reshape(-1, 2)
    if len(p) == 0:
        return None
    mu = p.mean(axis=0)
    return float(min(1.0, np.mean(np.hypot(p[:, 0] - mu[0], p[:, 1] - mu[1])) / norm_m))
