"""The repertoire file: a MAP-Elites archive of swarm controllers with everything needed to fly,
re-evaluate and identify it.

A :class:`Repertoire` holds, per elite (one per occupied cell, sorted by flat cell index):

=================  ==========  =======  ====================================================
field              shape       dtype    meaning
=================  ==========  =======  ====================================================
``index``          (E,)        int64    flat cell index, row-major over ``dims``
                                        (``numpy.ravel_multi_index(cell, dims)``)
``cells``          (E, 3)      int64    cell ``(i_exploration, i_network, i_localization)``
``genome``         (E, 32)     float64  ``k[0:8], t[8:16], c[16:24], sigma[24:32]`` as stored
``descriptor``     (E, 3)      float64  descriptor mean over the evaluations (exploration,
                                        network, localization), dimensionless in [0, 1]
``descriptor_std`` (E, 3)      float64  their standard deviation; NaN where unknown
``fitness``        (E,)        float64  2 / (1 + ||k|| + ||t||) (MODEL 6.5), in (0, 2]
``n_evals``        (E,)        int64    simulations the descriptor mean is taken over (>= 1)
``label``          (E,)        str      optional name such as ``HM7``; ``''`` if none
=================  ==========  =======  ====================================================

plus the scenario it was evolved under (its exact YAML text), the archive ``dims`` and descriptor
``ranges`` (copied from the scenario for numpy-only readers) and a :class:`Provenance`.

Optionally (schema 2), a *prediction block* (:class:`Predictions`, all fields or none) says what
**one flight** of each elite does, measured by fresh simulations of its genome that share no
random stream with evolution (:mod:`repertoires.predictions` computes it):

=====================  ==========  =======  ================================================
field                  shape       dtype    meaning
=====================  ==========  =======  ================================================
``prediction_mean``    (E, 3)      float64  descriptor mean over the prediction simulations
``prediction_q10``     (E, 3)      float64  10 % quantile of a single simulation's descriptors
``prediction_q90``     (E, 3)      float64  90 % quantile of a single simulation's descriptors
``prediction_evals``   (E,)        int64    simulations behind them (>= 1; 100 by default)
``prediction_seed``    ()          int64    the prediction seed S in [0, 2**63)
=====================  ==========  =======  ================================================

The stored ``descriptor`` is what evolution filed the elite by (a mean of few simulations, and
the luckiest of many candidates for its cell); the prediction is what the operator should expect
from one flight: the mean, and the band q10-q90 that about 80 % of single flights fall in. The
mean can lie outside the band when a descriptor's distribution is skewed (e.g. 92 % of flights
at 0.2 and 8 % at 0.9), so that is not an inconsistency; q10 > q90 is. A band wider than
:data:`WIDE_BAND_FRACTION` of its axis (the archive range) marks a primitive whose single flights
are hard to predict (:attr:`Prediction.wide`).

File format (``.npz``, schema :data:`SCHEMA_VERSION`): one zip written by ``numpy.savez_compressed``
and readable with ``np.load(path, allow_pickle=False)`` alone. Members: ``format`` (0-d str,
``"mfswarm-repertoire"``), ``schema_version`` (0-d int64), ``repertoire_id`` (0-d int64),
``scenario_name``, ``scenario_yaml`` (0-d str), ``dims`` (3,) int64, ``ranges`` (3, 2) float64,
``index``, ``genome``, ``descriptor_mean``, ``descriptor_std``, ``fitness``, ``n_evals`` as in the
table, ``label`` (E,) fixed-width unicode, ``provenance`` (0-d str, JSON), and the prediction
block's five members when it has one. Saving is atomic. Schema 1 files (no prediction block)
load as repertoires without predictions; files of a newer schema are refused.

Repertoire id: the first 24 bits (big-endian) of the SHA-256 over the *flight-relevant content*
(:func:`onboard.repfile.content_digest`, the one implementation the drone uses too): the
scenario's values (its parsed YAML as canonical JSON, so comments and layout do not count), dims,
ranges and the per-elite arrays ``index, genome, descriptor_mean, descriptor_std, fitness,
n_evals`` in that order (dtype, shape and little-endian bytes of each; NaN canonicalised; elites
sorted by flat index). Labels, provenance and the prediction block are metadata and are *not*
part of the id: the id answers "do the ground station and the drones fly the same genomes in the
same cells?", and naming a primitive or adding predictions on the ground station does not turn
the drones' copy into "another repertoire" (no re-upload to every vehicle; schema 1 files keep
their id). What the operator is *shown* does change with predictions (labels chosen from
prediction means, bands), so the ground station and ``mfswarm repertoire info`` show whether a
file has predictions and with which seed and number of simulations. The id does not depend on
file timestamps or zip metadata: re-saving gives the same id. It is < 2**24, hence exact in a
float32 MAVLink parameter.

Layout (the public names are all importable from here): this module holds the
:class:`Repertoire` class (construction-time validation, queries, the id) and this docstring, the
file format's specification; :mod:`repertoires._repertoire_records` the value types
(:class:`Provenance`, :class:`Elite`, :class:`Elites`, :class:`Prediction`, :class:`Predictions`);
:mod:`repertoires._repertoire_io` the ``.npz`` and CSV reader and writer, each reader next to its
writer so that they change together; :mod:`repertoires._repertoire_checks` the constants, the
error type and the checks that both readers and the constructors share. About 570 lines, over
the ~500 of the others, because the class is one immutable validated type whose constructor,
queries and id read the same private arrays, and the 70-line docstring is the format's
specification, kept with the class that writes it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mfbase.errors import MfswarmError
from mfbase.scenario import Scenario
from onboard.controller import GENOME_LENGTH

# The file format's constants and the id live in onboard.repfile (the drone reads the same file
# with numpy alone); this package's full reader/writer is built on them. SCHEMA_VERSION: the
# layout written by save(); files with a larger one are refused. FORMAT_TAG: the ``format`` member.
from onboard.repfile import (  # noqa: F401  (re-exported)
    ARRAY_FIELDS,
    FORMAT_TAG,
    PREDICTION_FIELDS,
    SCHEMA_VERSION,
    canonical_scenario,
    content_digest,
    load_error_text,
    repertoire_id_of,
)
from repertoires import _repertoire_io
from repertoires._repertoire_checks import (  # noqa: F401  (re-exported)
    DESCRIPTOR_NAMES,
    GENOME_COLUMNS,
    LABEL_PATTERN,
    PREDICTION_SEED_LIMIT,
    WIDE_BAND_FRACTION,
    RepertoireError,
    _as_array,
    _check_labels,
    _first_bad_row,
    _readonly,
    atomic_write,
    check_cells,
    check_descriptor_values,
    check_row_lengths,
    software_version,
)
from repertoires._repertoire_io import (  # noqa: F401  (re-exported)
    CELL_COLUMNS,
    CSV_COLUMNS,
    CSV_PREDICTION_COLUMNS,
    CSV_TAG,
)
from repertoires._repertoire_records import (  # noqa: F401  (re-exported)
    Elite,
    Elites,
    Prediction,
    Predictions,
    Provenance,
)


class Repertoire:
    """A repertoire of elites: immutable, validated at construction.

    Build with :meth:`from_arrays` (cells computed from the descriptors), :meth:`load`,
    :meth:`from_csv`, or the keyword-only constructor when the flat cell indices are known.

    Args:
        scenario: the scenario the elites were evaluated under.
        index: (E,) int flat cell indices, unique, in ``[0, prod(dims))``.
        genome: (E, 32) float64, finite and within ``scenario.genome_bounds``.
        descriptor_mean: (E, 3) float64, finite.
        descriptor_std: (E, 3) float64, >= 0 or NaN (unknown); default all NaN.
        fitness: (E,) float64, finite.
        n_evals: (E,) int >= 1.
        labels: (E,) str, ``''`` for none; non-empty ones unique and matching
            :data:`LABEL_PATTERN`. Default: no labels.
        provenance: default ``Provenance()`` (today, this software version).
        predictions: the single-flight :class:`Predictions` of these elites, rows in the same
            order as the other arrays; default none.

    The elites are stored sorted by flat index, whatever order they are given in.

    Raises:
        RepertoireError: naming the first invalid field.
    """

    def __init__(self, *, scenario: Scenario, index: np.ndarray, genome: np.ndarray,
                 descriptor_mean: np.ndarray, fitness: np.ndarray, n_evals: np.ndarray,
                 descriptor_std: np.ndarray | None = None, labels: Any = None,
                 provenance: Provenance | None = None,
                 predictions: Predictions | None = None) -> None:
        if not isinstance(scenario, Scenario):
            raise RepertoireError("scenario: expected a sim.Scenario, got "
                                  f"{type(scenario).__name__}")
        dims = tuple(int(d) for d in scenario.archive.dims)
        n_cells = int(np.prod(dims))
        idx = _as_array("index", index, np.int64, 1)
        e = idx.shape[0]
        gen = _as_array("genome", genome, np.float64, 2, (e, GENOME_LENGTH))
        mean = _as_array("descriptor_mean", descriptor_mean, np.float64, 2, (e, 3))
        std = (np.full((e, 3), np.nan) if descriptor_std is None
               else _as_array("descriptor_std", descriptor_std, np.float64, 2, (e, 3)))
        fit = _as_array("fitness", fitness, np.float64, 1, (e,))
        nev = _as_array("n_evals", n_evals, np.int64, 1, (e,))
        if labels is None:
            lab = np.full(e, "", dtype="<U1")
        else:
            lab = np.asarray(labels)
            if lab.shape != (e,) or lab.dtype.kind not in "U":
                raise RepertoireError(f"labels: expected ({e},) strings, got shape {lab.shape} "
                                      f"dtype {lab.dtype}")
        # --- value checks
        if e and (idx.min() < 0 or idx.max() >= n_cells):
            bad = int(idx[(idx < 0) | (idx >= n_cells)][0])
            raise RepertoireError(f"index: flat cell index {bad} outside the {dims} grid "
                                  f"(0..{n_cells - 1})")
        order = np.argsort(idx, kind="stable")
        idx, gen, mean, std, fit, nev, lab = (a[order] for a in (idx, gen, mean, std, fit, nev,
                                                                  lab))
        dup = np.flatnonzero(np.diff(idx) == 0)
        if dup.size:
            cell = tuple(int(x) for x in np.unravel_index(idx[dup[0]], dims))
            raise RepertoireError(f"index: two elites in cell {cell} (flat {idx[dup[0]]}); a "
                                  "repertoire holds one elite per cell")
        for name, a in (("genome", gen), ("descriptor_mean", mean), ("fitness", fit)):
            if not np.all(np.isfinite(a)):
                raise RepertoireError(f"{name}: contains NaN or infinite values (elite "
                                      f"{_first_bad_row(~np.isfinite(a))})")
        if np.any(np.isinf(std)) or np.any(std < 0):
            raise RepertoireError("descriptor_std: must be >= 0 or NaN (unknown)")
        if e and nev.min() < 1:
            raise RepertoireError(f"n_evals: must be >= 1, got {int(nev.min())}")
        try:
            scenario.check_genomes(gen, "genome: elite")
        except MfswarmError as exc:
            raise RepertoireError(f"{exc}; wrong scenario?") from None
        _check_labels(lab)
        if predictions is not None:
            if not isinstance(predictions, Predictions):
                raise RepertoireError("predictions: expected a Predictions, got "
                                      f"{type(predictions).__name__}")
            if len(predictions) != e:
                raise RepertoireError(f"prediction_mean: the prediction block has "
                                      f"{len(predictions)} rows for {e} elites; it belongs to "
                                      "another repertoire")
            predictions = predictions.take(order)
        self._scenario = scenario
        self._dims = dims
        self._ranges = tuple((float(a), float(b)) for a, b in scenario.archive.ranges)
        self._provenance = provenance if provenance is not None else Provenance()
        if not isinstance(self._provenance, Provenance):
            raise RepertoireError("provenance: expected a Provenance")
        self._provenance.to_json()  # validates JSON-ability now, not at save time
        cells = np.stack(np.unravel_index(idx, dims), axis=-1).astype(np.int64).reshape(e, 3)
        width = max(1, max((len(s) for s in lab), default=1))
        self._elites = Elites(*(_readonly(np.ascontiguousarray(a)) for a in (
            idx, cells, gen, mean, std, fit, nev, lab.astype(f"<U{width}"))))
        self._by_index = {int(v): i for i, v in enumerate(idx)}
        self._by_label = {str(s): i for i, s in enumerate(lab) if s}
        self._id: int | None = None
        self._digest_cache: bytes | None = None
        self._predictions = predictions
        self._wide: np.ndarray | None = None
        if predictions is not None:
            span = np.array([hi - lo for lo, hi in self._ranges])
            self._wide = _readonly(np.ascontiguousarray(
                (predictions.q90 - predictions.q10) > WIDE_BAND_FRACTION * span))

    # ----------------------------------------------------------------------------- builders
    @classmethod
    def from_arrays(cls, *, scenario: Scenario, genome: np.ndarray, descriptor_mean: np.ndarray,
                    fitness: np.ndarray, n_evals: np.ndarray | int,
                    descriptor_std: np.ndarray | None = None, labels: Any = None,
                    provenance: Provenance | None = None,
                    predictions: Predictions | None = None) -> Repertoire:
        """Build from per-elite arrays, filing each elite by ``scenario.archive.index_of`` of its
        descriptor mean. Elites must fall in distinct cells (this is not a MAP-Elites insert).

        Args:
            genome: (E, 32); descriptor_mean: (E, 3); fitness: (E,); n_evals: (E,) or one int;
            descriptor_std: (E, 3) or None (unknown); labels: (E,) str or None;
            predictions: :class:`Predictions` in the same row order, or None.
        """
        mean = _as_array("descriptor_mean", descriptor_mean, np.float64, 2)
        if mean.shape[1:] != (3,):
            raise RepertoireError(f"descriptor_mean: expected shape (E, 3), got {mean.shape}")
        if not np.all(np.isfinite(mean)):
            raise RepertoireError("descriptor_mean: contains NaN or infinite values (elite "
                                  f"{_first_bad_row(~np.isfinite(mean))})")
        cells = scenario.archive.index_of(mean).reshape(-1, 3)
        idx = scenario.archive.flat_index(cells).astype(np.int64)
        if np.ndim(n_evals) == 0:
            n_evals = np.full(mean.shape[0], int(n_evals), dtype=np.int64)
        return cls(scenario=scenario, index=idx, genome=genome, descriptor_mean=mean,
                   descriptor_std=descriptor_std, fitness=fitness, n_evals=n_evals, labels=labels,
                   provenance=provenance, predictions=predictions)

    def _replace(self, **kw: Any) -> Repertoire:
        e = self._elites
        args = dict(scenario=self._scenario, index=e.index, genome=e.genome,
                    descriptor_mean=e.descriptor, descriptor_std=e.descriptor_std,
                    fitness=e.fitness, n_evals=e.n_evals, labels=e.label,
                    provenance=self._provenance, predictions=self._predictions)
        args.update(kw)
        return Repertoire(**args)

    def with_labels(self, labels: Mapping[str, Any], *, replace_all: bool = False) -> Repertoire:
        """A copy with labels set.

        Args:
            labels: label -> cell ``(i_e, i_n, i_l)`` or flat index (int), or ``None`` to remove
                that label. A label that already exists elsewhere moves to the new elite; an elite
                that already has another label gets the new one instead.
            replace_all: start from no labels instead of the current ones.
        Raises:
            RepertoireError: an invalid label, or a cell without an elite.
        """
        lab = np.full(len(self), "", dtype=object) if replace_all else self._elites.label.astype(
            object)
        for name, where in labels.items():
            if not isinstance(name, str) or not LABEL_PATTERN.fullmatch(name):
                raise RepertoireError(f"label {name!r}: use 1-32 letters, digits or _ . : + -")
            lab[lab == name] = ""
            if where is None:
                continue
            lab[self._row_of(where)] = name
        return self._replace(labels=np.asarray(lab.tolist() or [], dtype=str).reshape(len(self)))

    def with_provenance(self, provenance: Provenance) -> Repertoire:
        """A copy with another provenance (the id does not change)."""
        return self._replace(provenance=provenance)

    def with_predictions(self, predictions: Predictions | None,
                         provenance: Provenance | None = None) -> Repertoire:
        """A copy with this prediction block (rows in flat-index order, as :attr:`elites`), or
        without one for ``None``; optionally with a new provenance. The id does not change.
        Labels are kept (relabel with :func:`repertoires.labels.apply_auto_labels`)."""
        kw: dict[str, Any] = {"predictions": predictions}
        if provenance is not None:
            kw["provenance"] = provenance
        return self._replace(**kw)

    # ----------------------------------------------------------------------------- access
    @property
    def elites(self) -> Elites:
        """All elites as read-only arrays sorted by flat index."""
        return self._elites

    @property
    def scenario(self) -> Scenario:
        """The scenario the elites were evaluated under (parsed from the stored YAML)."""
        return self._scenario

    @property
    def dims(self) -> tuple[int, int, int]:
        """Archive cells per axis (exploration, network, localization)."""
        return self._dims  # type: ignore[return-value]

    @property
    def ranges(self) -> tuple[tuple[float, float], ...]:
        """Archive descriptor ranges per axis, ((lo, hi),) * 3, as the scenario gives them."""
        return self._ranges

    @property
    def provenance(self) -> Provenance:
        return self._provenance

    @property
    def predictions(self) -> Predictions | None:
        """The single-flight prediction block (rows as :attr:`elites`), ``None`` if none."""
        return self._predictions

    @property
    def wide_bands(self) -> np.ndarray | None:
        """(E, 3) bool: the elite's prediction band spans more than
        :data:`WIDE_BAND_FRACTION` of that axis's archive range; ``None`` without predictions."""
        return self._wide

    @property
    def expected_descriptors(self) -> np.ndarray:
        """(E, 3) float64, what one flight of each elite is expected to give: the prediction
        means if the file has them, else the stored (evolution) means. What labels, queries and
        the ground station go by."""
        p = self._predictions
        return p.mean if p is not None else self._elites.descriptor

    @property
    def n_cells(self) -> int:
        """Total number of cells, prod(dims)."""
        return int(np.prod(self._dims))

    @property
    def coverage(self) -> float:
        """Fraction of cells filled, in [0, 1]."""
        return len(self) / self.n_cells

    @property
    def qd_score(self) -> float:
        """QD-score: the sum of the elites' fitness with offset 0 (fitness is in (0, 2], so no
        offset is needed to make every elite count positively)."""
        return float(np.sum(self._elites.fitness))

    @property
    def labels(self) -> dict[str, tuple[int, int, int]]:
        """Label -> cell, in flat index order."""
        return {s: self._cell_tuple(i) for s, i in sorted(self._by_label.items(),
                                                          key=lambda kv: kv[1])}

    @property
    def repertoire_id(self) -> int:
        """First 24 bits of :func:`content_digest`, an int in [0, 2**24)."""
        if self._id is None:
            self._id = repertoire_id_of(self._digest())
        return self._id

    def _digest(self) -> bytes:
        if self._digest_cache is None:
            self._digest_cache = self._compute_digest()
        return self._digest_cache

    def _compute_digest(self) -> bytes:
        e = self._elites
        return content_digest(self._scenario.yaml_text, np.asarray(self._dims, np.int64),
                              np.asarray(self._ranges, np.float64),
                              {"index": e.index, "genome": e.genome,
                               "descriptor_mean": e.descriptor,
                               "descriptor_std": e.descriptor_std, "fitness": e.fitness,
                               "n_evals": e.n_evals})

    def __len__(self) -> int:
        return len(self._elites)

    def __iter__(self) -> Iterator[Elite]:
        return (self._elite(i) for i in range(len(self)))

    def __contains__(self, label: object) -> bool:
        return label in self._by_label

    def __getitem__(self, label: str) -> Elite:
        """The elite with this label. Raises KeyError naming the known labels."""
        try:
            return self._elite(self._by_label[label])
        except (KeyError, TypeError):
            known = ", ".join(self.labels) or "none"
            raise KeyError(f"no elite labelled {label!r} (labels: {known})") from None

    def cell(self, cell: tuple[int, int, int]) -> Elite:
        """The elite in cell ``(i_e, i_n, i_l)``. Raises KeyError if empty or outside the grid."""
        return self._elite(self._row_of(tuple(cell), exc=KeyError))

    def flat(self, index: int) -> Elite:
        """The elite at flat cell index ``index``. Raises KeyError if empty or outside."""
        return self._elite(self._row_of(int(index), exc=KeyError))

    def has_cell(self, where: tuple[int, int, int] | int) -> bool:
        """True if the cell (tuple) or flat index (int) holds an elite."""
        try:
            self._row_of(where, exc=KeyError)
        except KeyError:
            return False
        return True

    def _row_of(self, where: Any, exc: type[Exception] = RepertoireError) -> int:
        if isinstance(where, (int, np.integer)) and not isinstance(where, bool):
            flat = int(where)
            if not 0 <= flat < self.n_cells:
                raise exc(f"flat cell index {flat} outside the {self._dims} grid "
                          f"(0..{self.n_cells - 1})")
            desc = f"flat index {flat} (cell {self._unravel(flat)})"
        else:
            try:
                cell = tuple(int(x) for x in where)
            except (TypeError, ValueError):
                raise exc(f"expected a cell (i_e, i_n, i_l) or a flat index, got {where!r}") \
                    from None
            if len(cell) != 3 or not all(0 <= c < d for c, d in zip(cell, self._dims,
                                                                     strict=True)):
                raise exc(f"cell {cell} outside the {self._dims} grid (axis order exploration, "
                          "network, localization)")
            flat = int(np.ravel_multi_index(cell, self._dims))
            desc = f"cell {cell}"
        try:
            return self._by_index[flat]
        except KeyError:
            raise exc(f"{desc} is empty: no elite there ({len(self)} of {self.n_cells} cells "
                      "are filled)") from None

    def _unravel(self, flat: int) -> tuple[int, int, int]:
        return tuple(int(x) for x in np.unravel_index(flat, self._dims))  # type: ignore[return-value]

    def _cell_tuple(self, i: int) -> tuple[int, int, int]:
        return tuple(int(x) for x in self._elites.cells[i])  # type: ignore[return-value]

    def _elite(self, i: int) -> Elite:
        e = self._elites
        p = self._predictions
        pred = None
        if p is not None:
            pred = Prediction(p.mean[i], p.q10[i], p.q90[i], int(p.evals[i]), p.seed,
                              self._wide[i])  # type: ignore[index]
        return Elite(int(e.index[i]), self._cell_tuple(i), e.genome[i], e.descriptor[i],
                     e.descriptor_std[i], float(e.fitness[i]), int(e.n_evals[i]), str(e.label[i]),
                     pred)

    def __eq__(self, other: object) -> bool:
        """Equal content (id fields, bit-exact with NaN == NaN), labels, provenance and
        predictions."""
        if not isinstance(other, Repertoire):
            return NotImplemented
        same_pred = (other._predictions is None if self._predictions is None
                     else self._predictions.same_as(other._predictions))
        return (self._digest() == other._digest() and same_pred
                and np.array_equal(self._elites.label, other._elites.label)
                and self._provenance.to_json() == other._provenance.to_json())

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        pred = ("" if self._predictions is None
                else f", predictions={int(np.max(self._predictions.evals, initial=0))} sims")
        return (f"Repertoire(id=0x{self.repertoire_id:06x}, scenario={self._scenario.name!r}, "
                f"elites={len(self)}, coverage={100 * self.coverage:.1f}%, "
                f"qd_score={self.qd_score:.1f}{pred})")

    # ----------------------------------------------------------------------------- file I/O
    def _members(self) -> dict[str, np.ndarray]:
        return _repertoire_io.npz_members(self)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the repertoire to ``path`` (``.npz``) atomically: a temporary file in the same
        directory is written, flushed and fsync'ed, then renamed over ``path``. If anything fails
        (or the process dies) before the rename, an existing file at ``path`` is left intact.

        Returns:
            the path written.
        """
        return _repertoire_io.save(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Repertoire:
        """Read a file written by :meth:`save`.

        Raises:
            RepertoireError: missing, truncated, corrupt, not a repertoire, missing a field, of a
                newer schema, or with content that does not match its stored id.
        """
        return _repertoire_io.load(cls, path)

    # ----------------------------------------------------------------------------- CSV
    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write one row per elite (atomically). Floats are written with ``repr`` so every bit
        round-trips; NaN is ``nan``.

        Layout: comment lines starting with ``#`` first (``# mfswarm-repertoire-csv 1``, then
        ``# scenario_name:``, ``# scenario_yaml:`` and ``# provenance:`` each followed by one JSON
        string), then the header ``index,i_e,i_n,i_l,exploration,network,localization,
        exploration_std,network_std,localization_std,fitness,n_evals,label,k1..k8,t1..t8,c1..c8,
        s1..s8``. Columns: flat cell index; cell (exploration, network, localization); descriptor
        means and stds; fitness; evaluations; label (empty if none); the genome as stored. With
        a prediction block, :data:`CSV_PREDICTION_COLUMNS` follow (``pred_mean_exploration`` ..
        ``pred_q10_*``, ``pred_q90_*``, ``pred_evals``, ``pred_seed``: the block's seed on every
        row, so that a CSV stripped of its comment lines still carries it).

        Read with ``pandas.read_csv(path, comment="#", keep_default_na=False,
        na_values=["nan"])``. A pyribs archive::

            df = pandas.read_csv(path, comment="#")
            archive = ribs.archives.GridArchive(solution_dim=32, dims=rep.dims,
                                                ranges=rep.ranges)
            archive.add(df[list(GENOME_COLUMNS)].to_numpy(), df["fitness"].to_numpy(),
                        df[["exploration", "network", "localization"]].to_numpy())

        pyribs bins uniformly over ``ranges``; for both shipped presets this files every elite
        in the same cell as ``scenario.archive.index_of`` (checked in ``tests/test_repertoire.py``).
        """
        return _repertoire_io.to_csv(self, path)

    @classmethod
    def from_csv(cls, path: str | os.PathLike[str],
                 scenario: Scenario | str | None = None) -> Repertoire:
        """Read a CSV written by :meth:`to_csv`, or any CSV with (at least) the columns
        ``exploration, network, localization, fitness, k1..s8``.

        Optional columns: ``index`` and/or ``i_e, i_n, i_l`` (else cells are computed from the
        descriptors), ``*_std`` (default NaN), ``n_evals`` (default 1), ``label``, and the
        prediction block (all of :data:`CSV_PREDICTION_COLUMNS` or none of them; ``pred_seed``
        the same on every row).

        Args:
            scenario: required if the CSV has no ``# scenario_yaml:`` line; overrides it if
                given (a preset name, a path or a :class:`Scenario`).
        """
        return _repertoire_io.from_csv(cls, path, scenario)
