"""Scenarios: every constant of the multi-function swarm model, loaded from YAML and validated.

The schema lives in the base layer because every package needs the same constants and must
validate them the same way: the simulator, a drone (the controller's constants, the coverage grid,
the localisation schedule, the area and its geodetic origin), the repertoires (a file stores the
scenario it was evolved under) and the ground station. ``sim`` re-exports :class:`Scenario` (``from
sim import Scenario``). The preset files ship next to it as package data (``mfbase/scenarios/``,
read, not imported), found by :func:`preset_path`. The typed sections and the :class:`Scenario`
that assembles and cross-checks them stay in this module (about 540 lines), each field next to
its check, so that the schema is declared once, in one place; :mod:`mfbase._scenario_limits`
holds the limits, the bounded YAML reader and :class:`ScenarioError`, and
:mod:`mfbase._scenario_keys` the check functions and the machinery that derives the validation
and the loader from the sections' fields (every public name imports from here).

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
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from mfbase._scenario_keys import (  # noqa: F401  (re-exported)
    _NUM,
    MAX_EXPONENT_CLIP,
    _build,
    _check_value,
    _choice,
    _exponent_clip,
    _int_range,
    _key,
    _nonneg,
    _pos,
    _schema_of,
    _section,
    _validate_tree,
    _within,
)
from mfbase._scenario_limits import (  # noqa: F401  (re-exported)
    LIMITS_HELP,
    MAX_ARCHIVE_CELLS,
    MAX_DURATION_S,
    MAX_GRID_CELLS,
    MAX_HISTORY,
    MAX_SNAPSHOTS,
    MAX_STEPS,
    MAX_TICKS_PER_STEP,
    YAML_MAX_BYTES,
    YAML_MAX_DEPTH,
    YAML_MAX_NODES,
    ScenarioError,
    _decode_utf8,
    load_yaml,
    short_repr,
)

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

    @property
    def end_snapshot_s(self) -> float:
        """Time of the last snapshot [s]: when a flight's descriptors are final (800 s in the
        shipped presets)."""
        return (self.n_snapshots - 1) * self.snapshot_period_s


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
