"""Reading a repertoire file on the drone, with numpy alone.

The file format and the repertoire id are defined by :mod:`repertoires.repertoire` (which builds
on this module): a ``.npz`` with, among others, ``format``, ``schema_version``,
``repertoire_id``, ``scenario_yaml``, ``dims``, ``ranges``, ``index`` (E,) flat cell indices,
``genome`` (E, 32) and ``label`` (E,). The drone needs only the genomes by cell, the labels, the
scenario and the id, and checks the id against the content so that a corrupt copy is refused
before it flies.

Schema 2 added the optional single-flight prediction block (:data:`PREDICTION_FIELDS`). It is not
flight-relevant, so it is not part of the id (:func:`content_digest`) and this reader ignores it:
a schema-1 file and the same file with predictions added have the same id, and a drone holding
either flies exactly the same genomes.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mfbase.errors import MfswarmError
from mfbase.scenario import Scenario, ScenarioError, load_yaml

FORMAT_TAG = "mfswarm-repertoire"
#: 1: the original layout; 2: adds the optional prediction block (readers of 2 read 1 as well).
SCHEMA_VERSION = 2
ID_DOMAIN = b"mfswarm-repertoire-id/1\x00"
ARRAY_FIELDS = ("index", "genome", "descriptor_mean", "descriptor_std", "fitness", "n_evals")
#: The optional prediction block (schema >= 2): all present or all absent. Not part of the id.
PREDICTION_FIELDS = ("prediction_mean", "prediction_q10", "prediction_q90", "prediction_evals",
                     "prediction_seed")
#: Flat-index value meaning "no primitive" (HEARTBEAT custom_mode of an idle node).
NO_PRIMITIVE = 0xFFFFFFFF


def _canonical_bytes(a: np.ndarray) -> bytes:
    a = np.ascontiguousarray(a)
    if a.dtype.kind == "f":
        a = np.where(np.isnan(a), np.float64(np.nan), a).astype("<f8")
    elif a.dtype.kind in "iu":
        a = a.astype("<i8")
    return a.tobytes()


def load_error_text(exc: BaseException) -> str:
    """What went wrong reading an ``.npz``/``.npy`` file, for a user: numpy's own message, except
    that a file holding Python objects is called that (numpy says "Object arrays cannot be loaded
    when allow_pickle=False", an option mfswarm never sets: a pickle in a data file can run
    code)."""
    text = str(exc) or "no detail"
    if "allow_pickle" in text:
        return "it holds Python objects (pickled data), which mfswarm never loads"
    return f"{type(exc).__name__}: {text}"


#: The repertoires shipped in the source tree (data of the ``repertoires`` package, read as
#: files: the drone loads them with numpy alone).
REPERTOIRE_DIR = Path(__file__).resolve().parents[1] / "repertoires"
#: The repertoire evolved under the ``default`` scenario, when shipped.
DEFAULT_REPERTOIRE = REPERTOIRE_DIR / "default.npz"
#: The published repertoire of Engebraaten et al. (2020), converted (always shipped).
PUBLISHED_REPERTOIRE = REPERTOIRE_DIR / "frontiers2020-published.npz"


def default_repertoire() -> tuple[Path, str]:
    """The repertoire a command flies or shows without ``--repertoire``: (path, notice).

    ``repertoires/default.npz`` if shipped (notice ""), else the published repertoire with a
    notice saying so. The one lookup, for the onboard node, the ground station, the demo and
    the report.

    Raises:
        MfswarmError: neither file exists (give --repertoire FILE).
    """
    if DEFAULT_REPERTOIRE.exists():
        return DEFAULT_REPERTOIRE, ""
    if PUBLISHED_REPERTOIRE.exists():
        return PUBLISHED_REPERTOIRE, (f"{DEFAULT_REPERTOIRE.name} is not there yet: showing "
                                      f"the published repertoire {PUBLISHED_REPERTOIRE.name}")
    raise MfswarmError(f"no repertoire: {DEFAULT_REPERTOIRE} does not exist; give "
                       "--repertoire FILE")

def canonical_scenario(yaml_text: str) -> str:
    """The scenario's values as canonical JSON (sorted keys, floats by repr): comments and
    formatting of the YAML do not change a repertoire's id, every value does."""
    try:
        # bounded (a hostile file's alias bomb stops here); YAML 1.1 as ever: ids must not change
        data = load_yaml(yaml_text, yaml11=True)
        return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=True)
    except (TypeError, ValueError):  # ScenarioError is a ValueError
        return "raw:" + yaml_text


def content_digest(scenario_yaml: str, dims: np.ndarray, ranges: np.ndarray,
                   arrays: Mapping[str, np.ndarray]) -> bytes:
    """SHA-256 over the flight-relevant content of a repertoire: the scenario's values, dims
    (3,), ranges (3, 2) and the per-elite arrays named in :data:`ARRAY_FIELDS`, sorted by flat
    index (dtype-normalised little-endian bytes, NaN canonicalised). Labels, provenance and the
    prediction block are metadata about the same genomes and do not count."""
    h = hashlib.sha256(ID_DOMAIN)

    def put(name: str, payload: bytes) -> None:
        h.update(name.encode() + b"\x00" + len(payload).to_bytes(8, "little") + payload)

    put("scenario", canonical_scenario(scenario_yaml).encode("utf-8"))
    for name, a in (("dims", np.asarray(dims)), ("ranges", np.asarray(ranges)),
                    *((n, np.asarray(arrays[n])) for n in ARRAY_FIELDS)):
        put(name, repr(a.shape).encode() + _canonical_bytes(a))
    return h.digest()


def repertoire_id_of(digest: bytes) -> int:
    """The repertoire id: the first 24 bits (big-endian) of the digest; exact in a float32."""
    return int.from_bytes(digest[:3], "big")


@dataclass(frozen=True)
class FlightRepertoire:
    """What a drone needs of a repertoire.

    Attributes:
        repertoire_id: int < 2**24. dims: (3,) archive dims.
        index: (E,) int64 flat cell indices. genome: (E, 32) float64. label: (E,) str.
        scenario_yaml: the scenario the repertoire was evolved under.
    """

    path: str
    repertoire_id: int
    dims: tuple[int, int, int]
    index: np.ndarray
    genome: np.ndarray
    label: np.ndarray
    scenario_yaml: str

    def genome_of(self, flat_index: int) -> np.ndarray | None:
        """The (32,) genome of cell ``flat_index``, or None if that cell is empty."""
        i = int(np.searchsorted(self.index, flat_index))
        if i < len(self.index) and self.index[i] == flat_index:
            return self.genome[i]
        return None

    def elite_name(self, row: int) -> str:
        """Row ``row`` as an operator knows it: ``'HHH' (cell 4,60,7, flat 4667)``."""
        flat = int(self.index[row])
        cell = ",".join(str(int(x)) for x in np.unravel_index(flat, self.dims))
        label = str(self.label[row])
        return (f"{label!r} " if label else "") + f"(cell {cell}, flat {flat})"

    def check_genomes(self, scenario: Scenario) -> None:
        """Refuse to fly this repertoire under ``scenario`` when an elite's genome lies outside
        that scenario's genome bounds (:meth:`Scenario.check_genomes`, the one bounds check).
        A repertoire is checked against its own scenario when it is saved; a drone may be
        given another one (``mfswarm onboard --scenario``), e.g. one with the paper text's
        k in [-2, 2], and must not fly genes that scenario forbids.

        Raises:
            ScenarioError: one line naming the file, the first offending elite (label, cell),
                the gene, its value and the bounds.
        """
        try:
            scenario.check_genomes(self.genome, f"repertoire file {self.path}: elite",
                                   self.elite_name)
        except ScenarioError as exc:
            own = Scenario.from_yaml(self.scenario_yaml, source=f"{self.path}:scenario").name
            raise ScenarioError(f"{exc}; the repertoire was evolved under scenario {own!r}: "
                                "fly it under that one (no --scenario) or under one whose "
                                "genome bounds hold it") from None

    def resolve(self, primitive: str) -> int:
        """Flat index of a primitive given as a label, 'I,J,K' or a flat index number."""
        p = primitive.strip()
        hits = np.flatnonzero(self.label == p)
        if len(hits):
            return int(self.index[hits[0]])
        parts = p.replace(" ", "").split(",")
        try:
            if len(parts) == 3:
                flat = int(np.ravel_multi_index(tuple(int(x) for x in parts), self.dims))
            elif len(parts) == 1:
                flat = int(parts[0])
            else:
                raise ValueError
        except ValueError:
            raise MfswarmError(f"--primitive {primitive!r}: not a label of {self.path} nor a "
                               "cell 'I,J,K' or flat index") from None
        if self.genome_of(flat) is None:
            raise MfswarmError(f"--primitive {primitive!r}: cell {flat} of {self.path} is empty")
        return flat


def read_flight_repertoire(path: str | Path) -> FlightRepertoire:
    """Load and verify a repertoire file; MfswarmError naming the file and the problem."""
    where = f"repertoire file {path}"
    redo = "; copy the file again from the ground station or re-export it"
    try:
        raw = Path(path).read_bytes()
    except OSError as exc:
        raise MfswarmError(f"{where}: cannot read it ({exc.strerror})") from None
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as z:
            if "format" not in z.files or str(z["format"][()]) != FORMAT_TAG:
                raise MfswarmError(f"{where}: not an mfswarm repertoire file")
            version = int(z["schema_version"])
            if version > SCHEMA_VERSION:
                raise MfswarmError(f"{where}: schema version {version} is newer than this "
                                   f"mfswarm reads ({SCHEMA_VERSION}); upgrade mfswarm")
            m = {k: z[k] for k in ("repertoire_id", "scenario_yaml", "dims", "ranges", "label",
                                   *ARRAY_FIELDS)}
    except MfswarmError:
        raise
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError) as exc:
        raise MfswarmError(f"{where}: cannot be read ({load_error_text(exc)}){redo}") from None
    text = str(m["scenario_yaml"][()])
    rid = repertoire_id_of(content_digest(text, m["dims"], m["ranges"], m))
    if rid != int(m["repertoire_id"]):
        raise MfswarmError(f"{where}: content does not match its id (stored "
                           f"0x{int(m['repertoire_id']):06x}, computed 0x{rid:06x}){redo}")
    index = np.asarray(m["index"], dtype=np.int64)
    genome = np.asarray(m["genome"], dtype=np.float64)
    if genome.ndim != 2 or genome.shape != (len(index), 32) or not np.isfinite(genome).all():
        raise MfswarmError(f"{where}: genomes are malformed{redo}")
    order = np.argsort(index, kind="stable")
    return FlightRepertoire(str(path), rid, tuple(int(d) for d in m["dims"]), index[order],
                            genome[order], np.asarray(m["label"]).astype(str)[order], text)
