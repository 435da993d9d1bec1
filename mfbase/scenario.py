"""Scenarios: every constant of the multi-function swarm model, loaded from YAML and validated.

The schema lives in the base layer because every package needs the same constants and must
validate them the same way: the simulator, a drone (the controller's constants, the coverage grid,
the localisation schedule, the area and its geodetic origin), the repertoires (a file stores the
scenario it was evolved under) and the ground station. ``sim`` re-exports :class:`Scenario` (``from
sim import Scenario``). The preset files ship next to it as package data (``mfbase/scenarios/``,
read, not imported), found by :func:`preset_path`; this file stays one module because the schema
is declared once, each field next to its check, and splitting it would split that declaration.

A scenario is a YAML file (see ``mfbase/scenarios/*.yaml``). Two presets ship:

* ``frontiers2020`` reproduces the published model of Engebraaten et al. (2020) faithfully, quirks
  included (network grouping bug, 64-gon discs, 3.14, stall-check aliasing, 11 x 101 x 11 archive
  with the original binning, the mutation gene-index bug).
* ``default`` is the same world and controller with the evaluation bugs fixed.

Every difference between the two is a named key, never a code path chosen by the preset's name.
Unknown or missing keys, wrong types and impossible values raise :class:`ScenarioError` with the
dotted name of the key, e.g. ``time.duration_s: must be > 0, got -5``.
"""

from __future__ import annotations

import math
import re
import reprlib
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from mfbase.errors import MfswarmError

SCHEMA_VERSION = 1
#: Where the preset YAML files ship (package data); use :func:`preset_path` and
#: :meth:`Scenario.presets` rather than this path.
_PRESET_DIR = Path(__file__).resolve().parent / "scenarios"

#: Genome bounds as the authors' code (and every published elite) uses them.
BOUNDS_CODE = {"k": (-5.0, 5.0), "t": (-0.5, 0.5), "c": (0.0, 1000.0), "sigma": (0.0, 100.0)}
#: Genome bounds as the paper's text gives them (k in [-2, 2]).
BOUNDS_PAPER_TEXT = {"k": (-2.0, 2.0), "t": (-0.5, 0.5), "c": (0.0, 1000.0), "sigma": (0.0, 100.0)}
NAMED_BOUNDS = {"code": BOUNDS_CODE, "paper_text": BOUNDS_PAPER_TEXT}
#: Gene names in genome order.
GENE_NAMES = tuple(f"{g}{i}" for g in "ktcs" for i in range(1, 9))


class ScenarioError(MfswarmError, ValueError):
    """A scenario file is unreadable or invalid. The message names the offending key."""


def preset_path(name: str) -> Path:
    """The YAML file of the shipped preset ``name`` (``"default"``, ``"frontiers2020"``).

    The one place that knows where the presets live (``mfbase/scenarios/``, package data), so
    callers name a preset instead of building a path. Raises :class:`ScenarioError` listing the
    presets when there is none of that name.
    """
    path = _PRESET_DIR / f"{name}.yaml"
    if not path.is_file():
        names = ", ".join(sorted(x.stem for x in _PRESET_DIR.glob("*.yaml")))
        raise ScenarioError(f"unknown scenario {name!r}: give a preset name ({names}) or the "
                            "path of a YAML file")
    return path


# --------------------------------------------------------------------------------------------
# Limits. No real scenario comes near them (the presets are 3 kB, nested 3 deep, no aliases, 900
# physics steps); they stop a hostile or broken file before it costs unbounded memory or time.
# Documented in docs/limits.md.

#: A scenario YAML file: at most this many bytes, ...
YAML_MAX_BYTES = 1_000_000
#: ... collections nested at most this deep, ...
YAML_MAX_DEPTH = 32
#: ... and at most this many YAML nodes once every alias is expanded (an "alias bomb" of nested
#: anchors is refused here instead of growing without bound in memory).
YAML_MAX_NODES = 100_000
#: Simulated time of one simulation [s] (24 h) ...
MAX_DURATION_S = 86_400.0
#: ... and its physics steps (duration / physics_dt) ...
MAX_STEPS = 1_000_000
#: ... controller updates per physics step ...
MAX_TICKS_PER_STEP = 1_000
#: ... and descriptor snapshots.
MAX_SNAPSHOTS = 10_000
#: Cells of the shared coverage grid, of the MAP-Elites archive, and the prediction history.
MAX_GRID_CELLS = 1_000_000
MAX_ARCHIVE_CELLS = 1_000_000
MAX_HISTORY = 10_000
#: One line for --help texts.
LIMITS_HELP = (f"scenario YAML files are bounded: <= {YAML_MAX_BYTES // 1000} kB, nesting <= "
               f"{YAML_MAX_DEPTH}, <= {YAML_MAX_NODES:,} nodes after aliases; duration <= "
               f"{MAX_DURATION_S:g} s and <= {MAX_STEPS:,} physics steps (docs/limits.md)")

_short = reprlib.Repr()
_short.maxlevel, _short.maxlist, _short.maxdict, _short.maxstring, _short.maxother = 2, 4, 4, 40, 40


def short_repr(value: Any) -> str:
    """``repr`` cut to a few dozen characters: error messages quote user values, and a hostile
    value (a huge or alias-shared structure) must not make the message itself huge."""
    return _short.repr(value)


class _Yaml11Loader(yaml.SafeLoader):
    """PyYAML's safe loader (YAML 1.1 scalars) with the limits above enforced while composing,
    before any Python object is built."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._sizes: dict[int, int] = {}  # id(node) -> nodes in its full expansion

    def compose_node(self, parent: Any, index: Any) -> Any:
        alias = self.check_event(yaml.AliasEvent)
        self._depth += 1
        try:
            if self._depth > YAML_MAX_DEPTH:
                raise _YamlLimit(f"nested deeper than {YAML_MAX_DEPTH} levels")
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if alias:
            if id(node) not in self._sizes:
                raise _YamlLimit("an alias refers to its own anchor (a recursive structure)")
            return node
        if isinstance(node, yaml.SequenceNode):
            size = 1 + sum(self._sizes[id(c)] for c in node.value)
        elif isinstance(node, yaml.MappingNode):
            size = 1 + sum(self._sizes[id(k)] + self._sizes[id(v)] for k, v in node.value)
        else:
            size = 1
        if size > YAML_MAX_NODES:
            raise _YamlLimit(f"more than {YAML_MAX_NODES:,} values once its aliases are "
                             "expanded (nested anchors: an alias bomb?)")
        self._sizes[id(node)] = size
        return node


class _BoundedLoader(_Yaml11Loader):
    """The bounded loader with YAML 1.2 floats: ``1e-9`` is a number, as in every other YAML
    and JSON reader (YAML 1.1 needs ``1.0e-9``)."""


_FLOAT_12 = re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X)
_BoundedLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12,
                                     list("-+0123456789."))


class _YamlLimit(Exception):
    pass


def load_yaml(text: str | bytes, source: str = "<string>", *, yaml11: bool = False) -> Any:
    """Parse untrusted YAML with the limits above: the one YAML reader for scenario text.

    Args:
        text: the document (bytes must be UTF-8).
        source: named in error messages (a path, or ``FILE:scenario``).
        yaml11: PyYAML's YAML 1.1 scalars (``1e-9`` stays a string); default YAML 1.2 floats.
    Raises:
        ScenarioError: one line naming ``source`` and the problem (not UTF-8, too large, too
            deep, an alias bomb, a YAML syntax error with its line and column).
    """
    if isinstance(text, bytes | bytearray):
        text = _decode_utf8(bytes(text), source)
    if len(text) > YAML_MAX_BYTES:
        raise ScenarioError(f"{source}: {len(text):,} characters, more than a scenario's "
                            f"{YAML_MAX_BYTES:,}; is it the right file?")
    try:
        return yaml.load(text, Loader=_Yaml11Loader if yaml11 else _BoundedLoader)  # noqa: S506
    except _YamlLimit as exc:
        raise ScenarioError(f"{source}: refused: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: refused: nested too deeply") from None
    except yaml.YAMLError as exc:
        where = ""
        mark = getattr(exc, "problem_mark", None)
        if mark is not None:
            where = f" at line {mark.line + 1}, column {mark.column + 1}"
        problem = getattr(exc, "problem", None) or str(exc)
        raise ScenarioError(f"{source}: not valid YAML{where}: {' '.join(problem.split())}"
                            ) from None


def _decode_utf8(raw: bytes, source: str) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{source}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                            f"{exc.start}); a scenario is a YAML text file") from None


# --------------------------------------------------------------------------------------------
# The schema: section -> key -> (type, check). A check returns an error string or None.


def _pos(v: float) -> str | None:
    return None if v > 0 else f"must be > 0, got {v}"


#: Largest controller exponent clip: the Sigmoid-Well's exps run on [-clip, clip] through
#: :func:`onboard.fastmath.fast_exp_bounded`, which needs |x| <= 708.
MAX_EXPONENT_CLIP = 700.0


def _exponent_clip(v: float) -> str | None:
    return None if 0 < v <= MAX_EXPONENT_CLIP else (
        f"must be in (0, {MAX_EXPONENT_CLIP:g}] (e^-clip must stay a normal float64; the model "
        f"uses 8), got {v}")


def _nonneg(v: float) -> str | None:
    return None if v >= 0 else f"must be >= 0, got {v}"


def _within(v: float, lo: float, hi: float) -> str | None:
    return None if lo <= v <= hi else f"must be in [{lo}, {hi}], got {v}"


def _choice(*options: str):
    def check(v: str) -> str | None:
        return None if v in options else f"must be one of {', '.join(options)}; got {v!r}"

    return check


def _int_range(lo: int, hi: int):
    def check(v: int) -> str | None:
        return None if lo <= v <= hi else f"must be in {lo}..{hi}, got {v}"

    return check


_NUM = (int, float)

def _key(typ: Any, check: Callable[[Any], str | None] | None = None, *,
         path: tuple[str, ...] | None = None) -> Any:
    """A dataclass field read from the scenario key of the same name (or at ``path`` from the
    top, for a :class:`Scenario` field): its type(s) and check, from which the validation
    (:func:`_schema`, one message naming the key) and the loader (:func:`_build`) derive.
    ``typ`` is a type or a tuple; ``_NUM`` loads as float, bool as bool, anything else as
    given (fields with a tuple of types or a container are parsed by hand)."""
    meta: dict[str, Any] = {"yaml": (typ, check)}
    if path is not None:
        meta["path"] = path
    return field(metadata=meta)


def _section(cls: type) -> Any:
    """A :class:`Scenario` field holding the YAML section of the same name, typed ``cls``."""
    return field(metadata={"section": cls})


def _schema_of(cls: type) -> dict[str, Any]:
    """{key: (type, check)} of a section dataclass, in field order."""
    return {f.name: f.metadata["yaml"] for f in fields(cls) if "yaml" in f.metadata}


def _build(cls: type, data: dict[str, Any], **given: Any) -> Any:
    """An instance of section ``cls`` from its validated YAML mapping; ``given`` supplies the
    fields parsed by hand."""
    kw = {}
    for f in fields(cls):
        if "yaml" not in f.metadata or f.name in given:
            continue
        typ = f.metadata["yaml"][0]
        v = data[f.name]
        kw[f.name] = float(v) if typ is _NUM else bool(v) if typ is bool else v
    return cls(**kw, **given)




def _type_name(t: Any) -> str:
    if isinstance(t, tuple):
        names = sorted({"number" if x in (int, float) else x.__name__ for x in t})
        return " or ".join(names)
    return {int: "integer", float: "number", str: "string", bool: "true/false", list: "list",
            dict: "mapping"}.get(t, t.__name__)


def _check_value(key: str, value: Any, spec: tuple) -> None:
    typ, check = spec
    allowed = typ if isinstance(typ, tuple) else (typ,)
    ok = isinstance(value, allowed) and not (isinstance(value, bool) and bool not in allowed)
    if not ok:
        raise ScenarioError(f"{key}: expected {_type_name(typ)}, "
                            f"got {type(value).__name__} {short_repr(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ScenarioError(f"{key}: must be finite, got {value}")
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 1e300:
        raise ScenarioError(f"{key}: must be finite, got an integer of {len(str(value))} digits")
    if check is not None:
        msg = check(value)
        if msg:
            raise ScenarioError(f"{key}: {msg}")


def _validate_tree(data: Any, schema: dict, prefix: str = "") -> None:
    if data is None and prefix:  # an empty section: report its first missing key
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(f"{prefix.rstrip('.') or 'scenario'}: expected a mapping, got "
                            f"{type(data).__name__}")
    unknown = sorted(set(data) - set(schema))
    if unknown:
        import difflib

        key = unknown[0]
        near = difflib.get_close_matches(str(key), list(schema), n=1)
        hint = f" (did you mean {prefix}{near[0]}?)" if near else ""
        raise ScenarioError(f"{prefix}{key}: unknown key{hint}")
    missing = [k for k in schema if k not in data and k != "description"]
    if missing:
        raise ScenarioError(f"{prefix}{missing[0]}: missing key")
    for key, spec in schema.items():
        if key not in data:
            continue
        if isinstance(spec, dict):
            _validate_tree(data[key], spec, f"{prefix}{key}.")
        else:
            _check_value(f"{prefix}{key}", data[key], spec)


# --------------------------------------------------------------------------------------------
# Typed sections


@dataclass(frozen=True)
class Area:
    """The flight area: x east in [0, width_m], y north in [0, height_m], metres from the
    south-west corner, which sits at (origin_lat_deg, origin_lon_deg, origin_alt_m AMSL)."""

    width_m: float = _key(_NUM, _pos)
    height_m: float = _key(_NUM, _pos)
    origin_lat_deg: float = _key(_NUM, lambda v: _within(v, -90, 90))
    origin_lon_deg: float = _key(_NUM, lambda v: _within(v, -180, 180))
    origin_alt_m: float = _key(_NUM)


@dataclass(frozen=True)
class Time:
    """Simulation timing, seconds. Controller updates run ``physics_dt_s / controller_period_s``
    times per physics step (an integer); snapshots every ``snapshot_period_s``."""

    duration_s: float = _key(_NUM, _pos)
    physics_dt_s: float = _key(_NUM, _pos)
    controller_period_s: float = _key(_NUM, _pos)
    snapshot_period_s: float = _key(_NUM, _pos)
    stop_after_last_snapshot: bool = _key(bool)

    @property
    def steps(self) -> int:
        """Number of physics steps in ``duration_s``."""
        return int(round(self.duration_s / self.physics_dt_s))

    @property
    def ticks_per_step(self) -> int:
        """Controller updates per physics step."""
        return int(round(self.physics_dt_s / self.controller_period_s))

    @property
    def snapshot_every(self) -> int:
        """Physics steps between snapshots."""
        return int(round(self.snapshot_period_s / self.physics_dt_s))

    @property
    def n_snapshots(self) -> int:
        """Snapshots taken at t = 0, P, 2P, ... strictly before ``duration_s`` (MODEL 1.3)."""
        return (self.steps - 1) // self.snapshot_every + 1


@dataclass(frozen=True)
class Vehicle:
    """Point-mass limits: speed in m/s, horizontal acceleration in m/s^2."""

    max_speed_mps: float = _key(_NUM, _pos)
    max_accel_mps2: float = _key(_NUM, _pos)


@dataclass(frozen=True)
class RF:
    """Log-distance path loss [dB]: P = tx_power_db - 10 alpha log10(d) + N(0, noise_std_db^2)."""

    tx_power_db: float = _key(_NUM)
    path_loss_exponent: float = _key(_NUM, _pos)
    noise_std_db: float = _key(_NUM, _nonneg)


@dataclass(frozen=True)
class Localization:
    """PDOA geolocation: every ``prediction_period_steps`` physics steps each agent takes the RSS
    of every agent, uses ``samples_per_prediction`` of them, keeps the best of ``candidates``
    uniform points; the last ``history`` predictions form the localization descriptor."""

    prediction_period_steps: int = _key(int, _int_range(1, 10**6))
    samples_per_prediction: int = _key(int, _int_range(2, 250))
    candidates: int = _key(int, _int_range(1, 10**6))
    history: int = _key(int, _int_range(1, 10**6))


@dataclass(frozen=True)
class Controller:
    """Constants of the Sigmoid-Well controller (MODEL 5); identical in every shipped preset."""

    neighbours: int = _key(int, _int_range(0, 6))
    setpoint_gain_mps: float = _key(_NUM, _pos)
    input_divisor: float = _key(_NUM, _pos)
    exponent_clip: float = _key(_NUM, _exponent_clip)
    min_spread_m: float = _key(_NUM, _pos)
    least_visited_min_weight: float = _key(_NUM)


@dataclass(frozen=True)
class Stall:
    """Early stop: every ``period_s`` the summed displacement is compared to
    ``min_displacement_m``; ``reference`` is ``ffi2020_aliased`` (MODEL 1.5 quirk) or
    ``position`` (the real displacement since the previous check)."""

    period_s: float = _key(_NUM, _pos)
    min_displacement_m: float = _key(_NUM, _nonneg)
    reference: str = _key(str, _choice("ffi2020_aliased", "position"))


@dataclass(frozen=True)
class Descriptors:
    """How the three behaviour descriptors are computed (MODEL 6)."""

    exploration_normaliser: float = _key((str, int, float))  # 'auto' or a number: by hand
    network_grouping: str = _key(str, _choice("ffi2020", "components"))
    network_disc: str = _key(str, _choice("polygon64", "exact"))
    network_pi: float = _key(_NUM, _pos)
    localization_normaliser_m: float = _key(_NUM, _pos)


@dataclass(frozen=True)
class Archive:
    """The MAP-Elites grid: ``dims`` cells per descriptor in the order (exploration, network,
    localization), over ``ranges``; ``binning`` is ``uniform`` (width = range / dims) or
    ``ffi2020`` (idx = trunc(v / (1 / (D - 1)) + 1e-5), clipped; MODEL 8)."""

    dims: tuple[int, int, int] = _key(list)  # parsed by hand (_parse_archive)
    ranges: tuple[tuple[float, float], ...] = _key(list)
    binning: str = _key(str, _choice("ffi2020", "uniform"))

    def index_of(self, descriptors: np.ndarray) -> np.ndarray:
        """Cell indices of descriptor vectors.

        Args:
            descriptors: (B, 3) float64, or (3,).
        Returns:
            (B, 3) int64 (or (3,)) cell index per dimension.
        """
        d = np.asarray(descriptors, dtype=np.float64)
        single = d.ndim == 1
        d = np.atleast_2d(d)
        dims = np.asarray(self.dims)
        if self.binning == "ffi2020":
            width = np.array([1.0 / (n - 1) for n in self.dims])
            idx = np.trunc(d / width + 1e-5)
        else:
            lo = np.array([r[0] for r in self.ranges])
            hi = np.array([r[1] for r in self.ranges])
            idx = np.floor(dims * (d - lo) / (hi - lo) + 1e-6)
        idx = np.clip(idx, 0, dims - 1).astype(np.int64)
        return idx[0] if single else idx

    def flat_index(self, cells: np.ndarray) -> np.ndarray:
        """Row-major flat index of (..., 3) cell indices (``numpy.ravel_multi_index``)."""
        c = np.asarray(cells, dtype=np.int64)
        return np.ravel_multi_index(tuple(np.moveaxis(c, -1, 0)), self.dims)

    @property
    def n_cells(self) -> int:
        return int(np.prod(self.dims))


@dataclass(frozen=True)
class Evolution:
    """MAP-Elites defaults (MODEL 7-8): budget and the mutation operator."""

    mutation: str = _key(str, _choice("ffi2020", "uniform"))
    mutation_sigma: dict[str, float] = _key(dict)  # k, t, c, sigma: checked by hand
    init: int = _key(int, _int_range(1, 10**7))
    batch: int = _key(int, _int_range(1, 10**7))
    generations: int = _key(int, _int_range(0, 10**7))
    evals: int = _key(int, _int_range(1, 10**5))


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Build with :meth:`load` or :meth:`from_yaml`; never mutate.

    ``yaml_text`` is the exact source text, kept so a repertoire can record the world it was
    evolved in.
    """

    name: str = _key(str)
    description: str = _key(str)  # the one optional key
    agents: int = _key(int, _int_range(1, 250))
    area: Area = _section(Area)
    start_positions: str = _key(str, _choice("integer_uniform", "uniform"),
                                path=("start", "positions"))
    time: Time = _section(Time)
    vehicle: Vehicle = _section(Vehicle)
    cell_size_m: float = _key(_NUM, _pos, path=("coverage", "cell_size_m"))
    comm_radius_m: float = _key(_NUM, _pos, path=("comm", "radius_m"))
    rf: RF = _section(RF)
    emitters: tuple[tuple[float, float], ...] = _key(list)  # parsed by hand (_parse_points)
    localization: Localization = _section(Localization)
    controller: Controller = _section(Controller)
    stall: Stall = _section(Stall)
    descriptors: Descriptors = _section(Descriptors)
    genome_bounds: dict[str, tuple[float, float]] = _key((str, dict), path=("genome", "bounds"))
    archive: Archive = _section(Archive)
    evolution: Evolution = _section(Evolution)
    yaml_text: str = field(repr=False, compare=False)
    source: str = field(default="<string>", compare=False)

    # ----------------------------------------------------------------------------- loading
    @classmethod
    def load(cls, name_or_path: str | Path) -> Scenario:
        """Load a preset by name (``frontiers2020``, ``default``) or a YAML file by path."""
        p = Path(name_or_path)
        if not p.suffix and not p.exists():
            p = preset_path(str(name_or_path))
        try:
            size = p.stat().st_size
            if size > YAML_MAX_BYTES:
                raise ScenarioError(f"{p}: {size:,} bytes, more than a scenario's "
                                    f"{YAML_MAX_BYTES:,}; is it the right file?")
            raw = p.read_bytes()
        except OSError as exc:
            raise ScenarioError(f"cannot read scenario file {p}: {exc.strerror}") from None
        return cls.from_yaml(_decode_utf8(raw, str(p)), source=str(p))

    @classmethod
    def presets(cls) -> list[str]:
        """Names of the shipped presets."""
        return sorted(x.stem for x in _PRESET_DIR.glob("*.yaml"))

    @classmethod
    def from_yaml(cls, text: str, source: str = "<string>") -> Scenario:
        """Parse and validate YAML text. Raises :class:`ScenarioError` naming the bad key."""
        data = load_yaml(text, source)
        try:
            return cls._from_dict(data, text, source)
        except ScenarioError as exc:
            raise ScenarioError(f"{source}: {exc}") from None

    @classmethod
    def _from_dict(cls, d: Any, text: str, source: str) -> Scenario:
        _validate_tree(d, _SCHEMA)
        time = _build(Time, d["time"])
        ratio = time.physics_dt_s / time.controller_period_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ScenarioError("time.controller_period_s: must divide time.physics_dt_s "
                                f"(got {time.controller_period_s} and {time.physics_dt_s})")
        for key in ("duration_s", "snapshot_period_s"):
            v = getattr(time, key) / time.physics_dt_s
            if abs(v - round(v)) > 1e-9:
                raise ScenarioError(f"time.{key}: must be a multiple of time.physics_dt_s")
        _check_time_limits(time)
        area = _build(Area, d["area"])
        emitters = _parse_points("emitters", d["emitters"], area)
        if not emitters:
            raise ScenarioError("emitters: needs at least one emitter position")
        agents = d["agents"]
        loc = _build(Localization, d["localization"])
        if loc.samples_per_prediction > agents:
            raise ScenarioError(f"localization.samples_per_prediction: must be <= agents "
                                f"({agents}), got {loc.samples_per_prediction}")
        controller = _build(Controller, d["controller"])
        stall = _build(Stall, d["stall"])
        v = stall.period_s / time.physics_dt_s
        if abs(v - round(v)) > 1e-9:
            raise ScenarioError("stall.period_s: must be a multiple of time.physics_dt_s")
        vehicle = _build(Vehicle, d["vehicle"])
        cell = float(d["coverage"]["cell_size_m"])
        for axis, size in (("width_m", area.width_m), ("height_m", area.height_m)):
            n = size / cell
            if abs(n - round(n)) > 1e-9:
                raise ScenarioError(f"coverage.cell_size_m: must divide area.{axis} ({size})")
        n_grid = round(area.width_m / cell) * round(area.height_m / cell)
        if n_grid > MAX_GRID_CELLS:
            raise ScenarioError(f"coverage.cell_size_m: {cell:g} m makes a grid of {n_grid:,} "
                                f"cells; at most {MAX_GRID_CELLS:,}")
        if loc.history > MAX_HISTORY:
            raise ScenarioError(f"localization.history: at most {MAX_HISTORY:,}, got "
                                f"{loc.history:,}")
        de = d["descriptors"]
        norm = de["exploration_normaliser"]
        if isinstance(norm, str):
            if norm != "auto":
                raise ScenarioError("descriptors.exploration_normaliser: must be 'auto' or a "
                                    f"positive number, got {short_repr(norm)}")
            # Expected entries per cell: agents * v_max * duration / cell size / cells (MODEL 6.2).
            n_cells = round(area.width_m / cell) * round(area.height_m / cell)
            norm = agents * vehicle.max_speed_mps * time.duration_s / cell / n_cells
        elif not norm > 0:
            raise ScenarioError(f"descriptors.exploration_normaliser: must be > 0, got {norm}")
        descriptors = _build(Descriptors, de, exploration_normaliser=float(norm))
        bounds = _parse_bounds(d["genome"]["bounds"])
        archive = _parse_archive(d["archive"])
        ev = d["evolution"]
        sig = ev["mutation_sigma"]
        for key in ("k", "t", "c", "sigma"):
            if key not in sig:
                raise ScenarioError(f"evolution.mutation_sigma.{key}: missing key")
            _check_value(f"evolution.mutation_sigma.{key}", sig[key], (_NUM, _pos))
        extra = sorted(set(sig) - {"k", "t", "c", "sigma"})
        if extra:
            raise ScenarioError(f"evolution.mutation_sigma.{extra[0]}: unknown key")
        evolution = _build(Evolution, ev,
                           mutation_sigma={k: float(sig[k]) for k in ("k", "t", "c", "sigma")})
        return cls(
            name=d["name"], description=d.get("description", ""), agents=agents, area=area,
            start_positions=d["start"]["positions"], time=time, vehicle=vehicle,
            cell_size_m=cell, comm_radius_m=float(d["comm"]["radius_m"]),
            rf=_build(RF, d["rf"]),
            emitters=emitters, localization=loc, controller=controller, stall=stall,
            descriptors=descriptors, genome_bounds=bounds, archive=archive, evolution=evolution,
            yaml_text=text, source=source,
        )

    # ----------------------------------------------------------------------------- derived
    @property
    def grid_shape(self) -> tuple[int, int]:
        """Coverage grid (nx, ny) = (columns east, rows north)."""
        return (round(self.area.width_m / self.cell_size_m),
                round(self.area.height_m / self.cell_size_m))

    def check_genomes(self, genomes: np.ndarray, what: str = "genome",
                      row_name: Callable[[int], str] | None = None) -> None:
        """Refuse genes outside :attr:`genome_bounds`: the one bounds check for every genome
        that enters a simulation, a repertoire or a drone (files, the command line, the API,
        the onboard node's repertoire).

        Args:
            genomes: (B, 32) or (32,) float64.
            what: names the genome in the message; for B > 1 the row is added: its number, or
                ``row_name(row)`` (e.g. an elite's label and cell).
        Raises:
            ScenarioError: the first gene that is not finite or lies outside its bounds.
        """
        g = np.asarray(genomes, dtype=np.float64)
        rows = np.atleast_2d(g)
        lo, hi = self.bounds_arrays()
        out = ~((rows >= lo) & (rows <= hi))  # NaN is outside too
        if out.any():
            r, c = (int(x) for x in np.argwhere(out)[0])
            row = "" if g.ndim != 2 else f" {row_name(r)}" if row_name else f" {r}"
            raise ScenarioError(f"{what}{row}: gene {GENE_NAMES[c]} = {float(rows[r, c])!r} lies "
                                f"outside the scenario {self.name!r} bounds [{lo[c]:g}, "
                                f"{hi[c]:g}]")

    def bounds_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Genome lower and upper bounds, each (32,) float64 in genome order k, t, c, sigma."""
        blocks = ("k", "t", "c", "sigma")
        lo = np.concatenate([np.full(8, self.genome_bounds[g][0]) for g in blocks])
        hi = np.concatenate([np.full(8, self.genome_bounds[g][1]) for g in blocks])
        return lo, hi


def _scenario_schema() -> dict[str, Any]:
    """The validation tree, derived from the dataclasses' fields: {key: (type, check) or
    {sub-key: ...}}, in the order the keys are checked (and the first missing one named)."""
    tree: dict[str, Any] = {
        "schema": (int, lambda v: None if v == SCHEMA_VERSION else f"unsupported version {v}")}
    for f in fields(Scenario):
        m = f.metadata
        if "section" in m:
            tree[f.name] = _schema_of(m["section"])
        elif "yaml" in m:
            *parents, last = m.get("path", (f.name,))
            node = tree
            for p in parents:
                node = node.setdefault(p, {})
            node[last] = m["yaml"]
    return tree


#: The scenario schema, derived once from the typed sections below.
_SCHEMA = _scenario_schema()


def _check_time_limits(time: Time) -> None:
    """The simulated-time limits above (what the kernels can hold and finish)."""
    if time.duration_s > MAX_DURATION_S:
        raise ScenarioError(f"time.duration_s: at most {MAX_DURATION_S:g} s (24 h), got "
                            f"{time.duration_s:g}")
    if time.steps > MAX_STEPS:
        raise ScenarioError(f"time.physics_dt_s: {time.duration_s:g} s in steps of "
                            f"{time.physics_dt_s:g} s is {time.steps:,} physics steps; at most "
                            f"{MAX_STEPS:,}")
    if time.ticks_per_step > MAX_TICKS_PER_STEP:
        raise ScenarioError(f"time.controller_period_s: {time.ticks_per_step:,} controller "
                            f"updates per physics step; at most {MAX_TICKS_PER_STEP:,}")
    if time.snapshot_period_s > time.duration_s:
        raise ScenarioError(f"time.snapshot_period_s: must be <= time.duration_s "
                            f"({time.duration_s:g}), got {time.snapshot_period_s:g}")
    if time.n_snapshots > MAX_SNAPSHOTS:
        raise ScenarioError(f"time.snapshot_period_s: {time.n_snapshots:,} snapshots; at most "
                            f"{MAX_SNAPSHOTS:,}")


def _parse_points(key: str, value: Any, area: Area) -> tuple[tuple[float, float], ...]:
    out = []
    for i, p in enumerate(value):
        if (not isinstance(p, list) or len(p) != 2
                or not all(_finite_number(x) for x in p)):
            raise ScenarioError(f"{key}[{i}]: expected [x_m, y_m], got {short_repr(p)}")
        x, y = float(p[0]), float(p[1])
        if not (0 <= x <= area.width_m and 0 <= y <= area.height_m):
            raise ScenarioError(f"{key}[{i}]: ({x}, {y}) lies outside the area "
                                f"[0, {area.width_m}] x [0, {area.height_m}]")
        out.append((x, y))
    return tuple(out)


def _parse_bounds(value: Any) -> dict[str, tuple[float, float]]:
    if isinstance(value, str):
        if value not in NAMED_BOUNDS:
            raise ScenarioError(f"genome.bounds: must be one of {', '.join(NAMED_BOUNDS)} or a "
                                f"mapping k/t/c/sigma -> [lo, hi]; got {value!r}")
        return dict(NAMED_BOUNDS[value])
    out = {}
    for g in ("k", "t", "c", "sigma"):
        if g not in value:
            raise ScenarioError(f"genome.bounds.{g}: missing key")
        b = value[g]
        if (not isinstance(b, list) or len(b) != 2
                or not all(_finite_number(x) for x in b) or not b[0] < b[1]):
            raise ScenarioError(f"genome.bounds.{g}: expected [lo, hi] with lo < hi, got "
                                f"{short_repr(b)}")
        out[g] = (float(b[0]), float(b[1]))
    extra = sorted(set(value) - set(out))
    if extra:
        raise ScenarioError(f"genome.bounds.{extra[0]}: unknown key")
    return out


def _finite_number(x: Any) -> bool:
    if isinstance(x, bool) or not isinstance(x, _NUM):
        return False
    try:
        return math.isfinite(float(x))
    except OverflowError:
        return False


def _parse_archive(a: dict) -> Archive:
    dims = a["dims"]
    if (len(dims) != 3 or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 2
                                  for x in dims)):
        raise ScenarioError(f"archive.dims: expected three integers >= 2, got "
                            f"{short_repr(dims)}")
    n_cells = math.prod(dims)
    if n_cells > MAX_ARCHIVE_CELLS:
        raise ScenarioError(f"archive.dims: {n_cells:,} cells; at most {MAX_ARCHIVE_CELLS:,}")
    ranges = a["ranges"]
    if len(ranges) != 3 or not all(
            isinstance(r, list) and len(r) == 2 and all(_finite_number(x) for x in r)
            and r[0] < r[1] for r in ranges):
        raise ScenarioError(f"archive.ranges: expected three [lo, hi] pairs, got "
                            f"{short_repr(ranges)}")
    return Archive(tuple(dims), tuple((float(r[0]), float(r[1])) for r in ranges), a["binning"])
