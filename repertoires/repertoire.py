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

One module (about 1200 lines, a third of them docstrings) because the file format is one
contract: the ``.npz`` members, the CSV columns, the validation both readers share (the helpers
at the end) and the id's content must change together, and a reader split from its writer is how
they drift apart.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import zipfile
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from mfbase.atomic import atomic_write as _atomic_write
from mfbase.errors import MfswarmError
from mfbase.scenario import Scenario, ScenarioError
from onboard.controller import GENOME_LENGTH

# The file format's constants and the id live in onboard.repfile (the drone reads the same file
# with numpy alone); this module is the full reader/writer built on them. SCHEMA_VERSION: the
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

#: Descriptor names in axis order.
DESCRIPTOR_NAMES = ("exploration", "network", "localization")
#: Genome column names of the CSV, the published CSV's order k1..k8, t1..t8, c1..c8, s1..s8.
GENOME_COLUMNS = tuple(f"{g}{i}" for g in "ktcs" for i in range(1, 9))
#: A label: 1 to 32 characters from letters, digits and ``_ . : + -``.
LABEL_PATTERN = re.compile(r"[A-Za-z0-9_.:+\-]{1,32}")
#: A prediction band (q90 - q10) wider than this fraction of its axis (the archive range) is
#: marked as wide: one flight of that primitive may land almost anywhere on that axis.
WIDE_BAND_FRACTION = 1.0 / 3.0
#: Largest prediction seed + 1 (seeds are 0-d int64 in the file).
PREDICTION_SEED_LIMIT = 2**63

_ARRAY_FIELDS = ARRAY_FIELDS
_REQUIRED_MEMBERS = ("format", "schema_version", "repertoire_id", "scenario_name", "scenario_yaml",
                     "dims", "ranges", *_ARRAY_FIELDS, "label", "provenance")


class RepertoireError(MfswarmError, ValueError):
    """A repertoire file or CSV is unreadable or invalid, or a cell/label does not exist.
    The message names the file, the problem and what to do."""


def software_version() -> str:
    """The installed mfswarm version (``importlib.metadata``), ``"unknown"`` if not installed."""
    try:
        from importlib.metadata import PackageNotFoundError, version

        return version("mfswarm")
    except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
        return "unknown"


# --------------------------------------------------------------------------------------------
# Provenance


@dataclass(frozen=True)
class Provenance:
    """Where a repertoire comes from. Stored in the file as one JSON string.

    Attributes:
        seed: master seed of the evolution run, ``None`` if unknown.
        budget: JSON-able mapping describing the budget, e.g. ``{"init": 200, "batch": 200,
            "generations": 200, "evals": 5}``.
        software_version: version of the software that produced the elites.
        date: ISO 8601 date (or date-time, UTC) of creation.
        source: free text: who made it, how, from what.
        extra: further JSON-able fields, kept verbatim.
    """

    seed: int | None = None
    budget: Mapping[str, Any] = field(default_factory=dict)
    software_version: str = field(default_factory=software_version)
    date: str = field(default_factory=lambda: datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"))
    source: str = ""
    extra: Mapping[str, Any] = field(default_factory=dict)

    def to_json(self) -> str:
        """Canonical JSON text (sorted keys)."""
        d = {"seed": self.seed, "budget": dict(self.budget),
             "software_version": self.software_version, "date": self.date,
             "source": self.source, "extra": dict(self.extra)}
        try:
            return json.dumps(d, sort_keys=True, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise RepertoireError(f"provenance is not JSON-serialisable: {exc}") from None

    @classmethod
    def from_json(cls, text: str, where: str = "provenance") -> Provenance:
        """Parse :meth:`to_json` output; unknown keys go to ``extra``."""
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise RepertoireError(f"{where}: not valid JSON ({exc})") from None
        if not isinstance(d, dict):
            raise RepertoireError(f"{where}: expected a JSON object")
        extra = d.get("extra") or {}
        if not isinstance(extra, dict):
            raise RepertoireError(f"{where}: extra must be a JSON object, got {extra!r}")
        extra = dict(extra)
        extra.update({k: v for k, v in d.items()
                      if k not in ("seed", "budget", "software_version", "date", "source",
                                   "extra")})
        seed = d.get("seed")
        if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
            raise RepertoireError(f"{where}: seed must be an integer or null, got {seed!r}")
        budget = d.get("budget") or {}
        if not isinstance(budget, dict):
            raise RepertoireError(f"{where}: budget must be a JSON object, got {budget!r}")
        return cls(seed=seed, budget=budget, software_version=str(d.get("software_version", "")),
                   date=str(d.get("date", "")), source=str(d.get("source", "")), extra=extra)


# --------------------------------------------------------------------------------------------
# Elites


@dataclass(frozen=True)
class Prediction:
    """One elite's single-flight prediction. Arrays are read-only (3,) float64 views.

    Attributes:
        mean: (3,) descriptor mean over ``evals`` fresh simulations.
        q10, q90: (3,) the 10 % and 90 % quantiles of one simulation's descriptors: the band
            that about 80 % of single flights fall in.
        evals: simulations behind them. seed: the prediction seed.
        wide: (3,) bool, the band spans more than :data:`WIDE_BAND_FRACTION` of that axis.
    """

    mean: np.ndarray
    q10: np.ndarray
    q90: np.ndarray
    evals: int
    seed: int
    wide: np.ndarray


@dataclass(frozen=True)
class Elite:
    """One elite. Arrays are read-only views into the repertoire.

    Attributes:
        index: flat cell index.
        cell: ``(i_exploration, i_network, i_localization)``.
        genome: (32,) float64.
        descriptor: (3,) float64 mean descriptors (as filed by evolution).
        descriptor_std: (3,) float64, NaN where unknown.
        fitness: float.
        n_evals: number of simulations behind ``descriptor``.
        label: ``''`` if none.
        prediction: its single-flight :class:`Prediction`, ``None`` if the file has none.
    """

    index: int
    cell: tuple[int, int, int]
    genome: np.ndarray
    descriptor: np.ndarray
    descriptor_std: np.ndarray
    fitness: float
    n_evals: int
    label: str
    prediction: Prediction | None = None

    @property
    def expected(self) -> np.ndarray:
        """(3,) what one flight is expected to give: the prediction mean if there is one, else
        the stored (evolution) mean."""
        return self.prediction.mean if self.prediction is not None else self.descriptor


@dataclass(frozen=True)
class Elites:
    """All elites as read-only arrays, sorted by flat cell index (shapes: module docstring)."""

    index: np.ndarray
    cells: np.ndarray
    genome: np.ndarray
    descriptor: np.ndarray
    descriptor_std: np.ndarray
    fitness: np.ndarray
    n_evals: np.ndarray
    label: np.ndarray

    def __len__(self) -> int:
        return int(self.index.shape[0])


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


@dataclass(frozen=True, eq=False)
class Predictions:
    """The prediction block of a repertoire: per elite, what one flight (one simulation) of its
    genome does, from ``evals`` fresh simulations (module docstring; computed by
    :func:`repertoires.predictions.predict`).

    Construct with keyword arguments; the arrays are validated, converted to float64/int64 and
    made read-only. Errors name the file field (``prediction_q10`` ...), so a corrupt block in a
    file is reported by the field that is wrong.

    Attributes:
        mean: (E, 3) float64 descriptor means, finite, >= 0.
        q10: (E, 3) float64 10 % quantiles of a single simulation's descriptors, finite, >= 0.
        q90: (E, 3) float64 90 % quantiles, finite, >= q10.
        evals: (E,) int64 simulations per elite, >= 1.
        seed: int in [0, 2**63), the prediction seed (:mod:`repertoires.predictions`).

    Rows are in the order of the arrays given; inside a :class:`Repertoire` they follow its
    elites (sorted by flat index).

    Raises:
        RepertoireError: naming the first invalid field.
    """

    mean: np.ndarray
    q10: np.ndarray
    q90: np.ndarray
    evals: np.ndarray
    seed: int

    def __post_init__(self) -> None:
        mean = _as_array("prediction_mean", self.mean, np.float64, 2)
        e = mean.shape[0]
        if mean.shape != (e, 3):
            raise RepertoireError(f"prediction_mean: expected shape (E, 3), got {mean.shape}")
        q10 = _as_array("prediction_q10", self.q10, np.float64, 2, (e, 3))
        q90 = _as_array("prediction_q90", self.q90, np.float64, 2, (e, 3))
        evals = _as_array("prediction_evals", self.evals, np.int64, 1, (e,))
        for name, a in (("prediction_mean", mean), ("prediction_q10", q10),
                        ("prediction_q90", q90)):
            if not np.all(np.isfinite(a)):
                raise RepertoireError(f"{name}: contains NaN or infinite values (elite "
                                      f"{_first_bad_row(~np.isfinite(a))})")
            if np.any(a < 0):
                r, c = (int(x) for x in np.argwhere(a < 0)[0])
                raise RepertoireError(f"{name}: elite {r} {DESCRIPTOR_NAMES[c]} = "
                                      f"{float(a[r, c])!r} is negative; descriptors are >= 0")
        bad = q10 > q90
        if bad.any():
            r, c = (int(x) for x in np.argwhere(bad)[0])
            raise RepertoireError(
                f"prediction_q10 / prediction_q90: elite {r} {DESCRIPTOR_NAMES[c]}: q10 "
                f"{float(q10[r, c])!r} > q90 {float(q90[r, c])!r}; a 10 % quantile cannot "
                "exceed the 90 % one")
        if e and evals.min() < 1:
            raise RepertoireError(f"prediction_evals: must be >= 1, got {int(evals.min())} "
                                  f"(elite {int(np.argmin(evals))})")
        seed = self.seed
        if isinstance(seed, np.ndarray):
            if seed.shape != () or seed.dtype.kind not in "iu":
                raise RepertoireError(f"prediction_seed: expected a 0-d integer, got shape "
                                      f"{seed.shape} dtype {seed.dtype}")
            seed = int(seed)
        if (not isinstance(seed, int | np.integer) or isinstance(seed, bool)
                or not 0 <= int(seed) < PREDICTION_SEED_LIMIT):
            raise RepertoireError(f"prediction_seed: must be an integer in [0, 2**63), got "
                                  f"{seed!r}")
        for name, a in (("mean", mean), ("q10", q10), ("q90", q90), ("evals", evals)):
            object.__setattr__(self, name, _readonly(np.ascontiguousarray(a)))
        object.__setattr__(self, "seed", int(seed))

    def __len__(self) -> int:
        return int(self.evals.shape[0])

    def take(self, rows: np.ndarray) -> Predictions:
        """The block for ``rows`` (an index array into its rows), e.g. to reorder it."""
        return Predictions(mean=self.mean[rows], q10=self.q10[rows], q90=self.q90[rows],
                           evals=self.evals[rows], seed=self.seed)

    def same_as(self, other: Predictions | None) -> bool:
        """Bit-identical content (used by ``Repertoire.__eq__``)."""
        if other is None:
            return False
        return self.seed == other.seed and all(
            np.array_equal(getattr(self, n), getattr(other, n)) for n in ("mean", "q10", "q90",
                                                                          "evals"))

    def members(self) -> dict[str, np.ndarray]:
        """The five file members (:data:`onboard.repfile.PREDICTION_FIELDS`)."""
        return {"prediction_mean": np.asarray(self.mean), "prediction_q10": np.asarray(self.q10),
                "prediction_q90": np.asarray(self.q90),
                "prediction_evals": np.asarray(self.evals),
                "prediction_seed": np.array(self.seed, dtype=np.int64)}


# --------------------------------------------------------------------------------------------
# The repertoire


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
        e = self._elites
        return {
            "format": np.array(FORMAT_TAG),
            "schema_version": np.array(SCHEMA_VERSION, dtype=np.int64),
            "repertoire_id": np.array(self.repertoire_id, dtype=np.int64),
            "scenario_name": np.array(self._scenario.name),
            "scenario_yaml": np.array(self._scenario.yaml_text),
            "dims": np.asarray(self._dims, dtype=np.int64),
            "ranges": np.asarray(self._ranges, dtype=np.float64),
            "index": np.asarray(e.index), "genome": np.asarray(e.genome),
            "descriptor_mean": np.asarray(e.descriptor),
            "descriptor_std": np.asarray(e.descriptor_std),
            "fitness": np.asarray(e.fitness), "n_evals": np.asarray(e.n_evals),
            "label": np.asarray(e.label),
            "provenance": np.array(self._provenance.to_json()),
            **(self._predictions.members() if self._predictions is not None else {}),
        }

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the repertoire to ``path`` (``.npz``) atomically: a temporary file in the same
        directory is written, flushed and fsync'ed, then renamed over ``path``. If anything fails
        (or the process dies) before the rename, an existing file at ``path`` is left intact.

        Returns:
            the path written.
        """
        path = Path(path)
        members = self._members()
        atomic_write(path, lambda f: np.savez_compressed(f, **members))
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> Repertoire:
        """Read a file written by :meth:`save`.

        Raises:
            RepertoireError: missing, truncated, corrupt, not a repertoire, missing a field, of a
                newer schema, or with content that does not match its stored id.
        """
        path = Path(path)
        where = f"repertoire file {path}"
        try:
            raw = path.read_bytes()
        except FileNotFoundError:
            raise RepertoireError(f"{where}: no such file") from None
        except OSError as exc:
            raise RepertoireError(f"{where}: cannot read it ({exc.strerror})") from None
        if not raw.startswith(b"PK"):
            raise RepertoireError(f"{where}: not a repertoire file (not an .npz archive); give a "
                                  "file written by 'mfswarm evolve' or 'mfswarm repertoire import'")
        redo = "; it is truncated or corrupt: restore it or write it again"
        try:
            with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
                names = set(npz.files)
                if "format" in names and _scalar_str(npz["format"]) != FORMAT_TAG:
                    raise RepertoireError(f"{where}: an .npz file but not an mfswarm repertoire "
                                          f"(format {_scalar_str(npz['format'])!r})")
                if "schema_version" in names:
                    _check_schema(where, npz["schema_version"])
                missing = [m for m in _REQUIRED_MEMBERS if m not in names]
                if missing:
                    hint = ("not an mfswarm repertoire" if "format" not in names
                            else "an incomplete repertoire")
                    raise RepertoireError(f"{where}: {hint}: missing field(s) "
                                          f"{', '.join(missing)}; write it again with "
                                          "'mfswarm repertoire import' or 'mfswarm evolve'")
                m = {k: npz[k] for k in _REQUIRED_MEMBERS}
                present = [k for k in PREDICTION_FIELDS if k in names]
                if present and len(present) < len(PREDICTION_FIELDS):
                    absent = [k for k in PREDICTION_FIELDS if k not in names]
                    raise RepertoireError(
                        f"{where}: incomplete prediction block: has {', '.join(present)} but "
                        f"not {', '.join(absent)}; add the predictions again with 'mfswarm "
                        "repertoire predict'")
                pm = {k: npz[k] for k in present}
        except RepertoireError:
            raise
        except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError) as exc:
            raise RepertoireError(f"{where}: cannot be read ({load_error_text(exc)}){redo}"
                                  ) from None
        try:
            scn = Scenario.from_yaml(_scalar_str(m["scenario_yaml"]), source=f"{path}:scenario")
        except ScenarioError as exc:
            raise RepertoireError(f"{where}: its stored scenario is invalid for this mfswarm "
                                  f"({exc})") from None
        except ValueError as exc:
            raise RepertoireError(f"{where}: field scenario_yaml: {exc}") from None
        if tuple(np.asarray(m["dims"]).tolist()) != tuple(scn.archive.dims):
            raise RepertoireError(f"{where}: field dims {m['dims'].tolist()} does not match its "
                                  f"scenario's archive dims {list(scn.archive.dims)}{redo}")
        try:
            pred = None
            if pm:
                try:
                    pred = Predictions(mean=pm["prediction_mean"], q10=pm["prediction_q10"],
                                       q90=pm["prediction_q90"], evals=pm["prediction_evals"],
                                       seed=pm["prediction_seed"])
                except RepertoireError as exc:
                    raise RepertoireError(f"{exc}; add the predictions again with 'mfswarm "
                                          "repertoire predict'") from None
            rep = cls(scenario=scn, index=m["index"], genome=m["genome"],
                      descriptor_mean=m["descriptor_mean"], descriptor_std=m["descriptor_std"],
                      fitness=m["fitness"], n_evals=m["n_evals"], labels=m["label"],
                      provenance=Provenance.from_json(_scalar_str(m["provenance"]),
                                                      f"{where}: field provenance"),
                      predictions=pred)
        except RepertoireError as exc:
            raise RepertoireError(f"{where}: {exc}") from None
        stored = int(np.asarray(m["repertoire_id"]))
        if stored != rep.repertoire_id:
            raise RepertoireError(f"{where}: its content does not match its stored id "
                                  f"0x{stored:06x} (computed 0x{rep.repertoire_id:06x}): the "
                                  f"file was altered or is corrupt{redo}")
        return rep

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
        path = Path(path)
        e = self._elites
        buf = io.StringIO(newline="")
        buf.write(f"# {CSV_TAG} {SCHEMA_VERSION}\n")
        buf.write(f"# scenario_name: {json.dumps(self._scenario.name)}\n")
        buf.write(f"# scenario_yaml: {json.dumps(self._scenario.yaml_text)}\n")
        buf.write(f"# provenance: {json.dumps(self._provenance.to_json())}\n")
        p = self._predictions
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_COLUMNS + (CSV_PREDICTION_COLUMNS if p is not None else ()))
        for i in range(len(self)):
            pred = [] if p is None else [*(repr(float(x)) for a in (p.mean, p.q10, p.q90)
                                           for x in a[i]), int(p.evals[i]), p.seed]
            w.writerow([int(e.index[i]), *(int(c) for c in e.cells[i]),
                        *(repr(float(x)) for x in e.descriptor[i]),
                        *(repr(float(x)) for x in e.descriptor_std[i]),
                        repr(float(e.fitness[i])), int(e.n_evals[i]), str(e.label[i]),
                        *(repr(float(x)) for x in e.genome[i]), *pred])
        data = buf.getvalue().encode("utf-8")
        atomic_write(path, lambda f: f.write(data))
        return path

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
        path = Path(path)
        where = f"CSV file {path}"
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise RepertoireError(f"{where}: no such file") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise RepertoireError(f"{where}: cannot read it ({exc})") from None
        meta: dict[str, str] = {}
        lines = text.splitlines()
        body_start = 0
        for body_start, line in enumerate(lines):  # noqa: B007
            if not line.startswith("#"):
                break
            key, sep, value = line[1:].strip().partition(":")
            if sep:
                try:
                    meta[key.strip()] = json.loads(value)
                except json.JSONDecodeError:
                    raise RepertoireError(f"{where}: line {body_start + 1}: bad JSON after "
                                          f"'{key.strip()}:'") from None
        else:
            body_start = len(lines)
        rows = list(csv.reader(lines[body_start:]))
        if not rows:
            raise RepertoireError(f"{where}: no header line")
        header, rows = rows[0], [r for r in rows[1:] if r]
        if not rows:
            raise RepertoireError(f"{where}: a header and no data rows; a repertoire needs at "
                                  "least one elite (is the file truncated?)")
        check_row_lengths(rows, len(header), where)
        col = {name.strip(): j for j, name in enumerate(header)}
        need = [*DESCRIPTOR_NAMES, "fitness", *GENOME_COLUMNS]
        missing = [c for c in need if c not in col]
        if missing:
            raise RepertoireError(f"{where}: missing column(s) {', '.join(missing)} (header "
                                  f"must have {', '.join(need[:4])}, k1..k8, t1..t8, c1..c8, "
                                  "s1..s8)")
        if isinstance(scenario, Scenario):
            scn = scenario
        elif scenario is not None:
            try:
                scn = Scenario.load(scenario)
            except ScenarioError as exc:
                raise RepertoireError(str(exc)) from None
        elif "scenario_yaml" in meta:
            try:
                scn = Scenario.from_yaml(str(meta["scenario_yaml"]), source=f"{path}:scenario")
            except ScenarioError as exc:
                raise RepertoireError(f"{where}: its scenario is invalid ({exc})") from None
        else:
            raise RepertoireError(f"{where}: no '# scenario_yaml:' line; name the scenario the "
                                  "elites were evaluated under (e.g. --scenario default)")

        def column(name: str, conv: Any, default: Any = None) -> list[Any]:
            if name not in col:
                return [default] * len(rows)
            j = col[name]
            out = []
            for r_i, r in enumerate(rows):
                try:
                    out.append(conv(r[j].strip()))
                except (ValueError, IndexError):
                    cell = r[j] if j < len(r) else "<missing>"
                    raise RepertoireError(f"{where}: data row {r_i + 1}, column {name}: bad "
                                          f"value {cell!r}") from None
            return out

        genome = np.array([column(c, float) for c in GENOME_COLUMNS], dtype=np.float64).T
        mean = np.array([column(c, float) for c in DESCRIPTOR_NAMES], dtype=np.float64).T
        std = np.array([column(f"{c}_std", float, math.nan) for c in DESCRIPTOR_NAMES],
                       dtype=np.float64).T
        fit = np.array(column("fitness", float), dtype=np.float64)
        nev = np.array(column("n_evals", int, 1), dtype=np.int64)
        lab = np.array(column("label", str, ""), dtype=str).reshape(len(rows))
        e = len(rows)
        genome, mean, std = (a.reshape(e, -1) for a in (genome, mean, std))
        check_descriptor_values(mean, scn, where)
        if "index" in col or all(c in col for c in CELL_COLUMNS):
            if all(c in col for c in CELL_COLUMNS):
                cells = np.array([column(c, int) for c in CELL_COLUMNS], dtype=np.int64).T
                cells = cells.reshape(e, 3)
                bad = ~np.all((cells >= 0) & (cells < np.asarray(scn.archive.dims)), axis=1)
                if bad.any():
                    r = int(np.flatnonzero(bad)[0])
                    raise RepertoireError(f"{where}: data row {r + 1}: cell {cells[r].tolist()} "
                                          f"outside the {scn.archive.dims} grid of scenario "
                                          f"{scn.name!r}")
                idx = scn.archive.flat_index(cells).astype(np.int64).reshape(e)
                if "index" in col:
                    given = np.array(column("index", int), dtype=np.int64)
                    if not np.array_equal(given, idx):
                        r = int(np.flatnonzero(given != idx)[0])
                        raise RepertoireError(f"{where}: data row {r + 1}: index {given[r]} "
                                              f"does not match cell {cells[r].tolist()}")
            else:
                idx = np.array(column("index", int), dtype=np.int64)
            check_cells(mean, idx, scn, where)
        else:
            idx = scn.archive.flat_index(scn.archive.index_of(mean).reshape(e, 3)).reshape(e)
        prov = meta.get("provenance")
        provenance = (Provenance.from_json(str(prov), f"{where}: provenance line")
                      if prov is not None
                      else Provenance(source=f"imported from {path.name}"))
        pcols = [c for c in CSV_PREDICTION_COLUMNS if c in col]
        pred = None
        if pcols:
            absent = [c for c in CSV_PREDICTION_COLUMNS if c not in col]
            if absent:
                raise RepertoireError(f"{where}: incomplete prediction block: missing column(s) "
                                      f"{', '.join(absent)}")
            vals = [np.array(column(c, float), dtype=np.float64) for c in pcols[:9]]
            seeds = set(column("pred_seed", int))
            if len(seeds) > 1:
                raise RepertoireError(f"{where}: column pred_seed: one prediction block has one "
                                      f"seed, found {sorted(seeds)[:5]}")
            try:
                pred = Predictions(mean=np.stack(vals[0:3], axis=-1).reshape(e, 3),
                                   q10=np.stack(vals[3:6], axis=-1).reshape(e, 3),
                                   q90=np.stack(vals[6:9], axis=-1).reshape(e, 3),
                                   evals=np.array(column("pred_evals", int), dtype=np.int64),
                                   seed=seeds.pop() if seeds else 0)
            except RepertoireError as exc:
                raise RepertoireError(f"{where}: {exc}") from None
        try:
            return cls(scenario=scn, index=idx, genome=genome, descriptor_mean=mean,
                       descriptor_std=std, fitness=fit, n_evals=nev, labels=lab,
                       provenance=provenance, predictions=pred)
        except RepertoireError as exc:
            raise RepertoireError(f"{where}: {exc}") from None


CSV_TAG = "mfswarm-repertoire-csv"
CELL_COLUMNS = ("i_e", "i_n", "i_l")
CSV_COLUMNS = ("index", *CELL_COLUMNS, *DESCRIPTOR_NAMES,
               *(f"{d}_std" for d in DESCRIPTOR_NAMES), "fitness", "n_evals", "label",
               *GENOME_COLUMNS)
#: Columns after :data:`CSV_COLUMNS` when the repertoire has a prediction block.
CSV_PREDICTION_COLUMNS = (*(f"pred_{q}_{d}" for q in ("mean", "q10", "q90")
                            for d in DESCRIPTOR_NAMES), "pred_evals", "pred_seed")


# --------------------------------------------------------------------------------------------
# helpers


def check_row_lengths(rows: list[list[str]], width: int, where: str) -> None:
    """Every CSV data row has the header's number of fields (an extra or missing field is a
    shifted or truncated row, never silently ignored)."""
    for r_i, r in enumerate(rows):
        if len(r) != width:
            raise RepertoireError(f"{where}: data row {r_i + 1} has {len(r)} fields, the header "
                                  f"{width}; a shifted or truncated row?")


def check_descriptor_values(mean: np.ndarray, scenario: Scenario, where: str) -> None:
    """Descriptor means an imported file may hold: finite, not below the archive's range (no
    descriptor is negative), network and localization at most 1 (both are capped at 1, MODEL 6).
    Exploration is not capped (MODEL 6.2): above the range it files in the top cell.

    Args:
        mean: (E, 3) float64 in the order exploration, network, localization.
    """
    lo = np.array([r[0] for r in scenario.archive.ranges])
    for r_i, row in enumerate(np.asarray(mean, dtype=np.float64)):
        for j, v in enumerate(row):
            name = DESCRIPTOR_NAMES[j]
            if not math.isfinite(v) or v < lo[j] or (j > 0 and v > 1.0):
                expect = f">= {lo[j]:g}" if j == 0 else f"in {lo[j]:g} .. 1"
                raise RepertoireError(f"{where}: data row {r_i + 1}: {name} = {v!r} is not a "
                                      f"descriptor value (expected {expect})")


def check_cells(mean: np.ndarray, index: np.ndarray, scenario: Scenario, where: str) -> None:
    """Each elite's stored cell is the cell its descriptor mean bins to under ``scenario``
    (the rule MAP-Elites filed it by), so a file cannot put an elite in another cell.

    Args:
        mean: (E, 3) float64; index: (E,) int64 flat cell indices.
    """
    binned = scenario.archive.flat_index(scenario.archive.index_of(mean).reshape(-1, 3))
    bad = np.flatnonzero(np.asarray(binned).reshape(-1) != np.asarray(index).reshape(-1))
    if bad.size:
        r = int(bad[0])
        dims = scenario.archive.dims
        stored = [int(x) for x in np.unravel_index(int(index[r]), dims)] \
            if 0 <= int(index[r]) < int(np.prod(dims)) else int(index[r])
        raise RepertoireError(
            f"{where}: data row {r + 1}: descriptors {np.asarray(mean[r]).tolist()} bin to cell "
            f"{scenario.archive.index_of(mean[r]).tolist()} under scenario {scenario.name!r}, "
            f"not the row's cell {stored}; wrong scenario, or an edited file?")


def atomic_write(path: Path, write: Any) -> None:
    """Write a file atomically (:func:`mfbase.atomic.atomic_write`: temp file in the same
    directory, fsync'ed, the mode of a normal file, renamed over ``path``, directory fsync'ed; an
    existing ``path`` is untouched on any error). A file that cannot be created is a
    :class:`RepertoireError` naming it."""
    try:
        _atomic_write(path, write)
    except RepertoireError:
        raise
    except MfswarmError as exc:  # the temporary file could not be created
        raise RepertoireError(str(exc)) from None


def _as_array(name: str, value: Any, dtype: Any, ndim: int,
              shape: tuple[int, ...] | None = None) -> np.ndarray:
    try:
        a = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise RepertoireError(f"{name}: not an array ({exc})") from None
    if np.issubdtype(dtype, np.integer):
        if a.size and a.dtype.kind not in "iu":
            raise RepertoireError(f"{name}: expected integers, got dtype {a.dtype}")
        a = a.astype(np.int64)
    else:
        if a.size and a.dtype.kind not in "iuf":
            raise RepertoireError(f"{name}: expected numbers, got dtype {a.dtype}")
        a = a.astype(np.float64)
    if a.ndim != ndim and not (a.size == 0 and ndim == 2 and shape is not None):
        raise RepertoireError(f"{name}: expected {ndim}-D array, got shape {a.shape}")
    if shape is not None:
        if a.size == 0 and shape[0] == 0:
            a = a.reshape(shape)
        if a.shape != shape:
            raise RepertoireError(f"{name}: expected shape {shape}, got {a.shape}")
    return a


def _first_bad_row(mask: np.ndarray) -> int:
    return int(np.argwhere(mask)[0][0])


def _check_labels(lab: np.ndarray) -> None:
    seen: set[str] = set()
    for s in lab.tolist():
        if not s:
            continue
        if not LABEL_PATTERN.fullmatch(s):
            raise RepertoireError(f"label {s!r}: use 1-32 letters, digits or _ . : + -")
        if s in seen:
            raise RepertoireError(f"label {s!r} is used twice; labels must be unique")
        seen.add(s)


def _scalar_str(a: np.ndarray) -> str:
    a = np.asarray(a)
    if a.shape != () or a.dtype.kind != "U":
        raise ValueError(f"expected a text scalar, got shape {a.shape} dtype {a.dtype}")
    return str(a[()])


def _check_schema(where: str, value: np.ndarray) -> None:
    v = np.asarray(value)
    if v.shape != () or v.dtype.kind not in "iu":
        raise RepertoireError(f"{where}: field schema_version is not an integer")
    n = int(v)
    if n > SCHEMA_VERSION:
        raise RepertoireError(f"{where}: written by a newer mfswarm (schema {n}; this version "
                              f"reads up to {SCHEMA_VERSION}): upgrade mfswarm to read it")
    if n < 1:
        raise RepertoireError(f"{where}: unknown schema version {n}")
