"""The repertoire file's shared validation: constants, the error type and the checks both
readers (``.npz`` and CSV, :mod:`repertoires._repertoire_io`) and the constructors
(:class:`repertoires.repertoire.Repertoire`, :class:`repertoires._repertoire_records.Predictions`)
apply, so that a file, a CSV and an in-memory build are held to the same rules with the same
messages. Private: import the public names from :mod:`repertoires.repertoire`.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np

from mfbase.atomic import atomic_write as _atomic_write
from mfbase.errors import MfswarmError
from mfbase.scenario import Scenario
from mfbase.version import software_version  # noqa: F401  (re-exported: repertoire.py, records)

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


class RepertoireError(MfswarmError, ValueError):
    """A repertoire file or CSV is unreadable or invalid, or a cell/label does not exist.
    The message names the file, the problem and what to do."""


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



def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v
