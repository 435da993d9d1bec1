"""The repertoire's value types: :class:`Provenance` (where a file comes from), :class:`Elite`
and :class:`Elites` (one elite, all elites as arrays), :class:`Prediction` and the prediction
block :class:`Predictions` (schema 2; shapes and meaning in :mod:`repertoires.repertoire`).
Private: import them from :mod:`repertoires.repertoire`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np

from repertoires._repertoire_checks import (
    DESCRIPTOR_NAMES,
    PREDICTION_SEED_LIMIT,
    RepertoireError,
    _as_array,
    _first_bad_row,
    _readonly,
    software_version,
)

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

