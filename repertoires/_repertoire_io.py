"""The repertoire file's reader and writer: the ``.npz`` members (:func:`npz_members`, :func:`save`,
:func:`load`) and the CSV (:func:`to_csv`, :func:`from_csv`), for
:meth:`repertoires.repertoire.Repertoire.save` / ``load`` / ``to_csv`` / ``from_csv``, which
document them (layout: :mod:`repertoires.repertoire`). Reader and writer of each format stay side
by side, on the checks of :mod:`repertoires._repertoire_checks`, so that they change together.
The readers take the class to build (``cls``) so that this module does not import the
repertoire's. Private: use the :class:`~repertoires.repertoire.Repertoire` methods.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import zipfile
import zlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mfbase.scenario import Scenario, ScenarioError
from onboard.repfile import (
    ARRAY_FIELDS,
    FORMAT_TAG,
    PREDICTION_FIELDS,
    SCHEMA_VERSION,
    load_error_text,
)
from repertoires._repertoire_checks import (
    DESCRIPTOR_NAMES,
    GENOME_COLUMNS,
    RepertoireError,
    atomic_write,
    check_cells,
    check_descriptor_values,
    check_row_lengths,
)
from repertoires._repertoire_records import Predictions, Provenance

if TYPE_CHECKING:
    from repertoires.repertoire import Repertoire

_ARRAY_FIELDS = ARRAY_FIELDS
_REQUIRED_MEMBERS = ("format", "schema_version", "repertoire_id", "scenario_name", "scenario_yaml",
                     "dims", "ranges", *_ARRAY_FIELDS, "label", "provenance")

CSV_TAG = "mfswarm-repertoire-csv"
CELL_COLUMNS = ("i_e", "i_n", "i_l")
CSV_COLUMNS = ("index", *CELL_COLUMNS, *DESCRIPTOR_NAMES,
               *(f"{d}_std" for d in DESCRIPTOR_NAMES), "fitness", "n_evals", "label",
               *GENOME_COLUMNS)
#: Columns after :data:`CSV_COLUMNS` when the repertoire has a prediction block.
CSV_PREDICTION_COLUMNS = (*(f"pred_{q}_{d}" for q in ("mean", "q10", "q90")
                            for d in DESCRIPTOR_NAMES), "pred_evals", "pred_seed")


def npz_members(rep: Repertoire) -> dict[str, np.ndarray]:
    """The ``.npz`` members of ``rep`` (file format: :mod:`repertoires.repertoire`)."""
    e = rep.elites
    return {
        "format": np.array(FORMAT_TAG),
        "schema_version": np.array(SCHEMA_VERSION, dtype=np.int64),
        "repertoire_id": np.array(rep.repertoire_id, dtype=np.int64),
        "scenario_name": np.array(rep.scenario.name),
        "scenario_yaml": np.array(rep.scenario.yaml_text),
        "dims": np.asarray(rep.dims, dtype=np.int64),
        "ranges": np.asarray(rep.ranges, dtype=np.float64),
        "index": np.asarray(e.index), "genome": np.asarray(e.genome),
        "descriptor_mean": np.asarray(e.descriptor),
        "descriptor_std": np.asarray(e.descriptor_std),
        "fitness": np.asarray(e.fitness), "n_evals": np.asarray(e.n_evals),
        "label": np.asarray(e.label),
        "provenance": np.array(rep.provenance.to_json()),
        **(rep.predictions.members() if rep.predictions is not None else {}),
    }


def save(rep: Repertoire, path: str | os.PathLike[str]) -> Path:
    """:meth:`Repertoire.save <repertoires.repertoire.Repertoire.save>`: ``.npz``, atomically."""
    path = Path(path)
    members = npz_members(rep)
    atomic_write(path, lambda f: np.savez_compressed(f, **members))
    return path


def load(cls: type[Repertoire], path: str | os.PathLike[str]) -> Repertoire:
    """:meth:`Repertoire.load <repertoires.repertoire.Repertoire.load>`: read and check a file,
    building it with ``cls``."""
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


def to_csv(rep: Repertoire, path: str | os.PathLike[str]) -> Path:
    """:meth:`Repertoire.to_csv <repertoires.repertoire.Repertoire.to_csv>` (layout there)."""
    path = Path(path)
    e = rep.elites
    buf = io.StringIO(newline="")
    buf.write(f"# {CSV_TAG} {SCHEMA_VERSION}\n")
    buf.write(f"# scenario_name: {json.dumps(rep.scenario.name)}\n")
    buf.write(f"# scenario_yaml: {json.dumps(rep.scenario.yaml_text)}\n")
    buf.write(f"# provenance: {json.dumps(rep.provenance.to_json())}\n")
    p = rep.predictions
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS + (CSV_PREDICTION_COLUMNS if p is not None else ()))
    for i in range(len(rep)):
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


def from_csv(cls: type[Repertoire], path: str | os.PathLike[str],
             scenario: Scenario | str | None = None) -> Repertoire:
    """:meth:`Repertoire.from_csv <repertoires.repertoire.Repertoire.from_csv>`, building the
    repertoire with ``cls``."""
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
