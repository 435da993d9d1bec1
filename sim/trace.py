"""Full traces of single simulations, for figures, the GCS replay and the transitions study."""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mfbase.atomic import atomic_write
from mfbase.errors import MfswarmError
from mfbase.scenario import Scenario
from onboard.controller import enabled_mask, validate_genomes
from onboard.repfile import load_error_text
from onboard.rng import rng_from_seed
from sim.kernel import kernel_params, simulate_one


@dataclass(frozen=True)
class Trace:
    """One simulation, step by step, t = 0 .. T-1 [s] (one physics step apart); T is the
    scenario's steps, or fewer if the stall rule halted the run.

    Attributes:
        positions: (T, n, 2) float64 [m], area frame (x east, y north).
        predictions: (T, n, 2) float64 [m], each agent's latest emitter prediction.
        counts: (T, nx, ny) int64, coverage entry counts.
        emitter: (2,) float64 [m], the true emitter position.
        descriptors: (3,) float64, exploration, network, localization of this run (computed at
            the scenario's snapshots, as ``evaluate`` does).
        snapshots: snapshots reached (fewer than the scenario's: stalled).
        dt_s: physics step [s]; comm_radius_m and cell_size_m for drawing.
    """

    positions: np.ndarray
    predictions: np.ndarray
    counts: np.ndarray
    emitter: np.ndarray
    descriptors: np.ndarray
    snapshots: int
    dt_s: float
    comm_radius_m: float
    cell_size_m: float
    area_m: tuple[float, float]

    def save(self, path: str | Path) -> None:
        """Write an ``.npz`` (numpy only, no pickle) atomically."""
        arrays = dict(positions=self.positions, predictions=self.predictions,
                      counts=self.counts, emitter=self.emitter, descriptors=self.descriptors,
                      snapshots=np.int64(self.snapshots), dt_s=np.float64(self.dt_s),
                      comm_radius_m=np.float64(self.comm_radius_m),
                      cell_size_m=np.float64(self.cell_size_m),
                      area_m=np.asarray(self.area_m, dtype=np.float64))
        atomic_write(path, lambda f: np.savez_compressed(f, **arrays))

    @classmethod
    def load(cls, path: str | Path) -> Trace:
        """Read a trace written by :meth:`save`."""
        try:
            with np.load(path, allow_pickle=False) as z:
                return cls(z["positions"], z["predictions"], z["counts"], z["emitter"],
                           z["descriptors"], int(z["snapshots"]), float(z["dt_s"]),
                           float(z["comm_radius_m"]), float(z["cell_size_m"]),
                           tuple(z["area_m"].tolist()))
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
            raise MfswarmError(f"{path}: not a readable mfswarm trace ({load_error_text(exc)})"
                               ) from None


#: Largest trace :func:`simulate_trace` records [bytes] (positions, predictions and cell counts
#: of every physics step).
MAX_TRACE_BYTES = 2e9


def trace_bytes(scn: Scenario) -> int:
    """Memory of one trace of ``scn`` [bytes]: per step (agents, 2) positions and predictions
    and the (nx, ny) count grid, float64/int64."""
    nx, ny = scn.grid_shape
    return scn.time.steps * (2 * scn.agents * 2 + nx * ny) * 8


def simulate_trace(genome: np.ndarray, scenario: Scenario | str = "default", *, seed: int = 0,
                   emitter_index: int = 0, genome_after: np.ndarray | None = None,
                   switch_s: float | None = None,
                   disabled_inputs: tuple[int, ...] = ()) -> Trace:
    """Simulate one run of ``genome`` for the scenario's whole duration and record everything.

    Args:
        genome: (32,) float64. emitter_index: which of the scenario's emitters (mod count).
        seed: random stream (seed, 0, emitter_index), the one ``evaluate(..., seed)`` gives the
            first genome's evaluation ``emitter_index`` — so the trace reproduces that run.
        genome_after, switch_s: fly ``genome_after`` from time ``switch_s`` [s] on (a behaviour
            transition, as in the paper's Figure 9).
    """
    scn = scenario if isinstance(scenario, Scenario) else Scenario.load(scenario)
    try:
        g = validate_genomes(genome)[0]
        g2 = g if genome_after is None else validate_genomes(genome_after)[0]
        mask = enabled_mask(disabled_inputs)
    except ValueError as exc:
        raise MfswarmError(str(exc)) from None
    scn.check_genomes(g)
    if genome_after is not None:
        scn.check_genomes(g2, "genome_after")
    need = trace_bytes(scn)
    if need > MAX_TRACE_BYTES:
        raise MfswarmError(
            f"a trace of scenario {scn.name!r} needs {need / 1e9:.1f} GB ({scn.time.steps:,} "
            f"steps x {scn.agents} agents and {np.prod(scn.grid_shape):,} grid cells); at most "
            f"{MAX_TRACE_BYTES / 1e9:g} GB: shorten time.duration_s, raise time.physics_dt_s "
            "or coarsen coverage.cell_size_m")
    P, ctrl = kernel_params(scn)
    switch_step = -1 if switch_s is None else int(round(switch_s / scn.time.physics_dt_s))
    steps = scn.time.steps
    n = scn.agents
    nx, ny = scn.grid_shape
    pos = np.zeros((steps, n, 2))
    pred = np.zeros((steps, n, 2))
    counts = np.zeros((steps, nx, ny), dtype=np.int64)
    e = int(emitter_index)
    ex, ey = scn.emitters[e % len(scn.emitters)]
    rng = rng_from_seed(seed, 0, e)
    x, y, z, k, recorded = simulate_one(g, g2, switch_step, mask, ex, ey, P, ctrl, rng, True,
                                        True, pos, pred, counts)
    return Trace(pos[:recorded], pred[:recorded], counts[:recorded], np.array([ex, ey]),
                 np.array([x, y, z]), int(k), scn.time.physics_dt_s, scn.comm_radius_m,
                 scn.cell_size_m,
                 (scn.area.width_m, scn.area.height_m))
