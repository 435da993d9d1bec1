"""The MAP-Elites archive: a ribs :class:`~ribs.archives.GridArchive` binned exactly like the
scenario.

:class:`ScenarioArchive` is a ``GridArchive`` over (exploration, network, localization) with
``solution_dim`` 32 (genomes) whose cell index is computed by the scenario's own
:meth:`mfbase.scenario.Archive.index_of` (``uniform`` bins, or the original's
``trunc(v / (1 / (D - 1)) + 1e-5)`` for ``ffi2020``), so the cell a genome is filed in by the
evolution is, bit for bit, the cell the repertoire file, the ground station and re-evaluation
compute. ribs' own ``index_of`` (``int((dims * (m - lo) + eps) / (hi - lo))``) agrees for uniform
bins on [0, 1] but not for the ``ffi2020`` binning.

Insertion is ribs' (``learning_rate = 1``, ``threshold_min = -inf``: plain MAP-Elites): a
newcomer takes an empty cell, or replaces the elite of an occupied cell only if its fitness is
*strictly* greater; within one :meth:`add` batch the first of several equally fit candidates for
one cell wins. Adding a generation's offspring as one batch is therefore the same as adding them
one at a time in order (MODEL 8).

Besides genome, fitness (``objective``) and descriptor means (``measures``), every elite stores
``descriptor_std`` (3,) and ``n_evals`` (the simulations its mean is taken over).

Checkpointing (:meth:`ScenarioArchive.state` / :meth:`ScenarioArchive.from_state`) stores the
elites in ribs' occupancy order together with the state of the archive's random generator
(used by :meth:`~ribs.archives.GridArchive.sample_elites`), so a restored archive samples parents
exactly as the original would have.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from ribs.archives import GridArchive

from mfbase.scenario import Scenario
from onboard.controller import GENOME_LENGTH

#: Extra per-elite fields stored next to genome, fitness and descriptors.
EXTRA_FIELDS = {"descriptor_std": ((3,), np.float64), "n_evals": ((), np.int64)}


class ScenarioArchive(GridArchive):
    """A ribs ``GridArchive`` with the scenario's dims, ranges and binning.

    Args:
        scenario: its ``archive`` section gives dims (exploration, network, localization),
            descriptor ranges and binning.
        seed: seed of the archive's random generator (parent sampling in
            :meth:`sample_elites`).
    """

    def __init__(self, scenario: Scenario, *, seed: int | None = None) -> None:
        self._scn_archive = scenario.archive
        super().__init__(solution_dim=GENOME_LENGTH, dims=list(scenario.archive.dims),
                         ranges=[tuple(r) for r in scenario.archive.ranges], seed=seed,
                         dtype=np.float64, extra_fields=dict(EXTRA_FIELDS))
        if scenario.archive.binning == "ffi2020":
            # Cell j of a dimension with D cells covers [j, j + 1) / (D - 1) (the last one is
            # open-ended); boundaries are informational (plots), the index is index_of's.
            self._boundaries = [np.arange(d + 1) / (d - 1) for d in scenario.archive.dims]

    def index_of(self, measures: Any) -> np.ndarray:
        """Flat cell indices, row-major over dims, of (batch, 3) descriptor vectors; identical
        to ``scenario.archive.flat_index(scenario.archive.index_of(measures))``."""
        m = np.asarray(measures, dtype=np.float64)
        if m.ndim != 2 or m.shape[1] != 3:
            raise ValueError(f"measures must have shape (batch, 3), got {m.shape}")
        if not np.all(np.isfinite(m)):
            raise ValueError("measures must be finite")
        cells = self._scn_archive.index_of(m).reshape(-1, 3)
        return np.ravel_multi_index(tuple(cells.T), self._scn_archive.dims).astype(np.int32)

    def index_of_single(self, measures: Any) -> np.int32:
        """Flat cell index of one (3,) descriptor vector."""
        return self.index_of(np.asarray(measures, dtype=np.float64)[None])[0]

    # --------------------------------------------------------------------------- snapshots
    def elites_sorted(self) -> dict[str, np.ndarray]:
        """All elites sorted by flat cell index: ``index`` (E,) int64, ``solution`` (E, 32),
        ``objective`` (E,), ``measures`` (E, 3), ``descriptor_std`` (E, 3), ``n_evals`` (E,)."""
        d = self.data(["index", "solution", "objective", "measures", "descriptor_std",
                       "n_evals"])
        order = np.argsort(d["index"], kind="stable")
        out = {k: np.asarray(v)[order] for k, v in d.items()}
        out["index"] = out["index"].astype(np.int64)
        return out

    def state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Checkpoint: (arrays, json-able dict). Arrays hold the elites in ribs' occupancy order
        (the order :meth:`sample_elites` indexes), the dict the archive RNG state."""
        d = self.data(["index", "solution", "objective", "measures", "descriptor_std",
                       "n_evals"])
        arrays = {f"archive_{k}": np.ascontiguousarray(v) for k, v in d.items()}
        return arrays, {"archive_rng": self._rng.bit_generator.state}

    @classmethod
    def from_state(cls, scenario: Scenario, arrays: dict[str, np.ndarray],
                   meta: dict[str, Any]) -> ScenarioArchive:
        """Rebuild an archive saved by :meth:`state`: same elites, same occupancy order, same
        RNG state, hence the same future :meth:`sample_elites` draws."""
        arc = cls(scenario)
        idx = arrays["archive_index"]
        sol, obj = arrays["archive_solution"], arrays["archive_objective"]
        mea, std = arrays["archive_measures"], arrays["archive_descriptor_std"]
        nev = arrays["archive_n_evals"]
        for i in range(idx.shape[0]):  # one at a time: keeps ribs' occupancy order
            arc.add_single(sol[i], obj[i], mea[i], descriptor_std=std[i], n_evals=nev[i])
        got = arc.data("index")
        if not np.array_equal(np.asarray(got, dtype=np.int64), idx.astype(np.int64)):
            raise ValueError("checkpoint archive does not re-file into the same cells; was it "
                             "written under another scenario?")
        arc._rng.bit_generator.state = meta["archive_rng"]
        return arc
