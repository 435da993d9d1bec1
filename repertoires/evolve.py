"""MAP-Elites evolution of a repertoire: ``mfswarm evolve`` (MODEL 7-8).

One run, in ``DIR``:

* generation 0 evaluates ``init`` uniform random genomes and files them; generations
  1..``generations`` each ask the emitters (a ribs :class:`~ribs.schedulers.Scheduler`) for
  ``batch`` offspring of the archive as it stood at the start of the generation, evaluate each
  ``evals`` times (descriptors averaged, fitness 2 / (1 + |k| + |t|)) and file them in order
  into a :class:`~repertoires.archive.ScenarioArchive` (strict improvement);
* with ``--noise`` other than ``plain`` (:mod:`repertoires.noise`: adaptive sampling, Deep-Grid,
  archive sampling) generations also re-evaluate stored genomes, every genome's descriptors are
  the mean of all its simulations, and generations run until the same budget,
  ``(init + batch x generations) x evals`` simulations, is spent exactly (the last generation is
  cut to fit); ``log.csv``'s ``resimulations`` column counts the re-evaluations;
* after every generation ``DIR/checkpoint`` is replaced atomically (the one it replaces is kept
  as ``DIR/checkpoint.prev``, so that a damaged checkpoint costs one generation, not the run)
  and a row is appended to ``DIR/log.csv``; at the end ``DIR/repertoire.npz`` (the repertoire
  file), ``DIR/repertoire.png`` (the flattened-slices figure) and ``DIR/run.json`` (summary and
  timing) are written.

Randomness: ``SeedSequence(seed).spawn(4)`` seeds the initial population, the emitters, the
archive's parent sampling (``plain``) and the robust strategies' parent and mutation draws;
generation ``g`` is simulated with seed :func:`generation_seed` ``(seed, g)`` and genome ``i``
of the batch uses stream ``(that seed, i, e)`` (a robust strategy's later backend calls in a
generation continue the row numbering, so no two simulations of a run share a stream). Nothing
depends on the wall clock, the backend or the number of workers, so a run killed at any moment
(``kill -9`` too) and continued with ``--resume`` from its last checkpoint produces exactly the
repertoire of an uninterrupted run with the same seed.

Checkpoint format (``DIR/checkpoint``, a ``.npz`` zip readable with ``allow_pickle=False``):
``state`` (0-d str, JSON: format tag, version, the run's config, ``next_generation``, the RNG
state of the archive and the emitters, cumulative counters and timings, the log rows, the
``--predict`` to write at the end) and, for ``plain``, ``archive_index, archive_solution,
archive_objective, archive_measures, archive_descriptor_std, archive_n_evals`` (the elites, in
ribs' occupancy order; CMA-ME emitter state is a version-tagged pickle inside the JSON, see
:func:`repertoires.emitters.emitter_state`), for the robust strategies ``deep_*`` (every stored
genome with its simulation sums, :meth:`repertoires.noise.DeepArchive.state`) and their RNG
states in ``state["strategy"]``. Checkpoints written before ``--noise`` existed resume as
``plain`` runs.

Layout: :class:`EvolveOptions` (what a call asks for), :class:`EvolveConfig` (the run's
checkpointed configuration), the checkpoint and log files, and :func:`evolve` in named steps
(:func:`_open_run`, :func:`_start_dir`, :func:`_run_generations`, :func:`_one_generation`,
:func:`_finish`). They stay in one module (about 1000 lines, most of it docstrings) because the
resume guarantee above is a property of all of them together: the checkpoint's content, the
order of its writes and the configuration checks on resume.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from ribs.schedulers import Scheduler

from mfbase.errors import MfswarmError
from onboard.repfile import load_error_text
from repertoires.archive import ScenarioArchive
from repertoires.backends import Backend, BatchResult, make_backend
from repertoires.emitters import (
    EMITTERS,
    MUTATIONS,
    emitter_state,
    make_emitters,
    restore_emitter_state,
    uniform_genomes,
)
from repertoires.noise import (
    Evaluated,
    NoiseError,
    NoiseStrategy,
    PlainStrategy,
    make_strategy,
    resolve_noise_params,
)
from repertoires.repertoire import Provenance, Repertoire, atomic_write, canonical_scenario
from sim import Scenario

CHECKPOINT_FORMAT = "mfswarm-evolve-checkpoint"
CHECKPOINT_VERSION = 1
CHECKPOINT = "checkpoint"
PREVIOUS = "checkpoint.prev"
LOG = "log.csv"
REPERTOIRE = "repertoire.npz"
FIGURE = "repertoire.png"
SUMMARY = "run.json"
PREDICTION_CHECKPOINT = ".predictions.npz"
LOG_COLUMNS = ("generation", "genomes", "simulations", "filled", "coverage_pct", "qd_score",
               "max_fitness", "mean_fitness", "new_cells", "eval_s", "generation_s",
               "sims_per_s", "resimulations")


class EvolveError(MfswarmError):
    """Bad input to ``evolve`` (an existing run, a mismatching resume, a bad checkpoint)."""


class EvolutionInterrupted(KeyboardInterrupt):  # noqa: N818 - it is a KeyboardInterrupt
    """Ctrl-C / SIGTERM: the run stopped; ``DIR/checkpoint`` holds every finished generation.

    Attributes:
        out: the run directory; completed: generations finished (0 = not even the initial
            batch); command: how to resume.
    """

    def __init__(self, out: Path, completed: int) -> None:
        self.out = out
        self.completed = completed
        self.command = f"mfswarm evolve --out {out} --resume"
        super().__init__(f"interrupted after {completed} finished generation(s); the "
                         f"checkpoint in {out} is intact; continue with: {self.command}")


def generation_seed(seed: int, generation: int) -> int:
    """Simulation seed of ``generation`` (0 = initial batch) in a run with master ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(generation)]).generate_state(1)[0])


@dataclass(frozen=True)
class EvolveConfig:
    """Everything that determines a run's result.

    Attributes:
        scenario_yaml: the scenario's YAML text. scenario_name: its name.
        init: initial random genomes. batch: offspring per generation.
        generations: generations after the initial batch. evals: simulations per genome.
        seed: master seed. emitter: ``paper`` | ``iso_line`` | ``cma_me``.
        mutation: ``ffi2020`` | ``uniform`` (``paper`` emitter only).
        disabled_inputs: controller inputs switched off in every simulation (the ablation
            study; 0-5 neighbours, 6 least-visited cell, 7 emitter estimate).
        noise: the noise-handling strategy (:data:`repertoires.noise.NOISE_STRATEGIES`);
            noise_params: its parameters (all of them, defaults filled in by
            :func:`make_config`). For every strategy but ``plain``, ``generations`` only sets
            the budget (:attr:`simulations`): generations run until it is spent.
    """

    scenario_yaml: str
    scenario_name: str
    init: int
    batch: int
    generations: int
    evals: int
    seed: int
    emitter: str
    mutation: str
    disabled_inputs: tuple[int, ...] = ()
    noise: str = "plain"
    noise_params: dict[str, Any] = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:  # JSON (checkpoint) gives a list
        object.__setattr__(self, "disabled_inputs",
                           tuple(sorted({int(i) for i in self.disabled_inputs})))
        object.__setattr__(self, "noise_params", dict(self.noise_params or {}))

    def validate(self) -> None:
        """Raise :class:`EvolveError` naming the first bad setting."""
        for key in ("init", "batch", "evals"):
            v = getattr(self, key)
            if not isinstance(v, int) or v < 1:
                raise EvolveError(f"--{key} must be a positive integer, got {v!r}")
        if not isinstance(self.generations, int) or self.generations < 0:
            raise EvolveError(f"--generations must be >= 0, got {self.generations!r}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise EvolveError(f"--seed must be a non-negative integer, got {self.seed!r}")
        if self.emitter not in EMITTERS:
            raise EvolveError(f"--emitter must be one of {', '.join(EMITTERS)}, "
                              f"got {self.emitter!r}")
        if self.mutation not in MUTATIONS:
            raise EvolveError(f"--mutation must be one of {', '.join(MUTATIONS)}, "
                              f"got {self.mutation!r}")
        bad = [i for i in self.disabled_inputs if not 0 <= i <= 7]
        if bad:
            raise EvolveError(f"--disable-inputs: input {bad[0]} out of range 0..7 (0-5 "
                              "neighbours, 6 least-visited cell, 7 emitter estimate)")
        try:
            full = resolve_noise_params(self.noise, self.noise_params)
        except NoiseError as exc:
            raise EvolveError(str(exc)) from None
        if full != self.noise_params:
            missing = sorted(set(full) - set(self.noise_params))
            raise EvolveError(f"--noise {self.noise}: parameters {missing} missing (use "
                              "make_config, which fills in the defaults)")
        if self.noise != "plain" and self.emitter != "paper":
            raise EvolveError(f"--noise {self.noise} breeds with the paper's operator; "
                              f"--emitter {self.emitter} works with --noise plain only")

    @property
    def simulations(self) -> int:
        """Total simulations of the run: for ``plain`` what its generations cost, for every
        other strategy the budget it spends (re-evaluations included)."""
        return (self.init + self.batch * self.generations) * self.evals

    @property
    def noise_flags(self) -> str:
        """The strategy as command-line flags (``''`` for plain)."""
        if self.noise == "plain":
            return ""
        params = "".join(f" --{k.replace('_', '-')} {v}"
                         for k, v in sorted(self.noise_params.items()))
        return f" --noise {self.noise}{params}"

    def mismatch(self, other: EvolveConfig) -> list[str]:
        """Settings in which ``other`` differs from this (``generations`` may differ: a run can
        be extended; the scenario is compared by content, not by comments or layout)."""
        out = []
        if canonical_scenario(self.scenario_yaml) != canonical_scenario(other.scenario_yaml):
            out.append(f"scenario ({self.scenario_name!r} in the checkpoint, "
                       f"{other.scenario_name!r} given, with different contents)")
        for key in ("init", "batch", "evals", "seed", "emitter", "mutation", "disabled_inputs",
                    "noise"):
            a, b = getattr(self, key), getattr(other, key)
            if a != b:
                out.append(f"--{key} ({a} in the checkpoint, {b} given)")
        for key in sorted(set(self.noise_params) | set(other.noise_params)):
            a, b = self.noise_params.get(key), other.noise_params.get(key)
            if a != b:
                out.append(f"--{key.replace('_', '-')} ({a} in the checkpoint, {b} given)")
        return out


@dataclass
class RunTotals:
    """Cumulative counters, persisted in the checkpoint (seconds are wall-clock)."""

    genomes: int = 0
    simulations: int = 0
    eval_s: float = 0.0
    wall_s: float = 0.0
    resimulations: int = 0  # of ``simulations``: re-evaluations of genomes simulated before


@dataclass
class EvolveResult:
    """What :func:`evolve` returns.

    Attributes:
        repertoire: the final repertoire (also in ``out/repertoire.npz``).
        out: the run directory. config: the run's config.
        totals: counters over the whole run (across resumes).
        session_wall_s / session_eval_s: wall time of this call and the part spent evaluating.
        log: the log rows (dicts with :data:`LOG_COLUMNS`).
    """

    repertoire: Repertoire
    out: Path
    config: EvolveConfig
    totals: RunTotals
    session_wall_s: float
    session_eval_s: float
    log: list[dict[str, Any]] = field(default_factory=list)


# ------------------------------------------------------------------------------ checkpoint
def write_checkpoint(path: Path, config: EvolveConfig, next_generation: int,
                     strategy: NoiseStrategy, totals: RunTotals,
                     log: list[dict[str, Any]], predict: int | None = None) -> None:
    """Replace ``path`` atomically (temp file, fsync, rename) with the run's state.

    ``plain`` runs store the ribs archive (``archive_*`` arrays, its RNG in ``archive``) and the
    emitters; the robust strategies their deep archive (``deep_*`` arrays) and RNGs
    (``strategy``). ``predict``: the ``--predict`` of the run (what the end of the run writes;
    not part of the evolution's configuration), remembered for ``--resume``."""
    arrays, meta = strategy.state()
    state = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION,
             "config": asdict(config), "next_generation": int(next_generation),
             "totals": asdict(totals), "log": log, "predict": predict}
    if isinstance(strategy, PlainStrategy):
        state["archive"] = meta
        state["emitters"] = emitter_state(strategy.scheduler.emitters)
    else:
        state["strategy"] = meta
    members = dict(arrays)
    members["state"] = np.array(json.dumps(state))

    def write(f: Any) -> None:
        np.savez(f, **members)

    if path.exists():
        _keep_previous(path)
    atomic_write(path, write)


def _keep_previous(path: Path) -> None:
    """``path`` -> ``path.prev``, atomically, leaving ``path`` in place (a hard link, or a copy
    where the file system has none): at every moment a complete checkpoint is at ``path``."""
    prev = path.with_name(PREVIOUS)
    tmp = path.with_name(f".{PREVIOUS}.{os.getpid()}.tmp")  # cleaned up like checkpoint temps
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    try:
        os.link(path, tmp)
    except OSError:
        import shutil

        shutil.copy2(path, tmp)
    os.replace(tmp, prev)


def read_resume_checkpoint(out: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The checkpoint to resume ``out`` from: ``out/checkpoint``, or, if that one is missing or
    damaged, ``out/checkpoint.prev`` (one generation older; a note on stderr says so, and the
    damaged file is kept as ``checkpoint.damaged``)."""
    path = out / CHECKPOINT
    try:
        return read_checkpoint(path)
    except EvolveError as exc:
        prev = out / PREVIOUS
        if not prev.exists():
            raise
        state, arrays = read_checkpoint(prev)
        if path.exists():  # not to be kept as the next "previous" one
            os.replace(path, out / "checkpoint.damaged")
        print(f"mfswarm evolve: {exc}; resuming from the previous checkpoint {prev} "
              f"(at generation {int(state['next_generation'])})", file=sys.stderr, flush=True)
        return state, arrays


def read_checkpoint(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(state dict, archive arrays) of a checkpoint; :class:`EvolveError` if unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            members = {k: z[k] for k in z.files}
        state = json.loads(str(members.pop("state")))
    except FileNotFoundError:
        raise EvolveError(f"no checkpoint at {path}: nothing to resume; start the run "
                          "without --resume") from None
    except Exception as exc:  # zipfile.BadZipFile, KeyError, ValueError, JSONDecodeError
        raise EvolveError(f"checkpoint {path} is unreadable ({load_error_text(exc)}); "
                          "delete the run directory and start again") from None
    if state.get("format") != CHECKPOINT_FORMAT:
        raise EvolveError(f"{path} is not an mfswarm evolve checkpoint")
    if state.get("version") != CHECKPOINT_VERSION:
        raise EvolveError(f"checkpoint {path} has version {state.get('version')}, this mfswarm "
                          f"reads version {CHECKPOINT_VERSION}; resume it with the mfswarm "
                          "that wrote it")
    return state, members


# ------------------------------------------------------------------------------ logging
def _row_text(row: dict[str, Any]) -> list[str]:
    out = []
    for k in LOG_COLUMNS:
        v = row.get(k, 0)  # rows of runs written before a column existed
        out.append(repr(float(v)) if isinstance(v, float) else str(v))
    return out


def rewrite_log(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write ``log.csv`` (header + rows) atomically."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(LOG_COLUMNS)
    for r in rows:
        w.writerow(_row_text(r))
    data = buf.getvalue().encode()
    atomic_write(path, lambda f: f.write(data))


def append_log(path: Path, row: dict[str, Any]) -> None:
    """Append one row to ``log.csv`` (write, flush, fsync)."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(_row_text(row))
    with open(path, "a", encoding="utf-8") as f:
        f.write(buf.getvalue())
        f.flush()
        os.fsync(f.fileno())


# ------------------------------------------------------------------------------ progress
def _fmt_time(s: float) -> str:
    if not math.isfinite(s) or s < 0:
        return "--:--"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m:02d}:{sec:02d}"


class Progress:
    """A one-line progress bar on a stream (stderr), redrawn with carriage returns.

    Args:
        total_generations: generations including the initial batch (``generations + 1``).
        stream: where to draw; enabled: draw at all (off for ``--quiet`` or a non-TTY).
    """

    def __init__(self, total_generations: int, stream: TextIO | None = None,
                 enabled: bool | None = None) -> None:
        self._stream = stream if stream is not None else sys.stderr
        if enabled is None:
            enabled = bool(getattr(self._stream, "isatty", lambda: False)())
        self.enabled = enabled
        self._total = total_generations
        self._width = 0

    def update(self, done: int, genomes: int, filled: int, qd: float, max_fit: float,
               rate: float, eta_s: float, fraction: float | None = None) -> None:
        """Redraw: ``done`` of ``total_generations`` generations finished, or (robust
        strategies, whose generation count follows from the budget) ``fraction`` of the
        simulation budget spent."""
        if not self.enabled:
            return
        if fraction is None:
            frac = done / self._total if self._total else 1.0
            gen = f"gen {max(done - 1, 0)}/{self._total - 1}"
        else:
            frac = min(max(fraction, 0.0), 1.0)
            gen = f"gen {max(done - 1, 0)}  budget {100 * frac:.0f} %"
        n = 20
        bar = "#" * int(frac * n) + "-" * (n - int(frac * n))
        line = (f"[{bar}] {gen}  evals {genomes}  "
                f"cells {filled}  QD {qd:.2f}  max {max_fit:.3f}  {rate:.0f} sims/s  "
                f"ETA {_fmt_time(eta_s)}")
        pad = max(0, self._width - len(line))
        self._stream.write("\r" + line + " " * pad)
        self._stream.flush()
        self._width = len(line)

    def close(self) -> None:
        """End the line."""
        if self.enabled and self._width:
            self._stream.write("\n")
            self._stream.flush()


# ------------------------------------------------------------------------------ signals
class _InterruptGuard:
    """SIGINT/SIGTERM raise KeyboardInterrupt, except inside :meth:`critical` (checkpoint +
    log writing), where they are deferred to its end."""

    def __init__(self) -> None:
        self._critical = False
        self._pending = False
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self._critical:
            self._pending = True
        else:
            raise KeyboardInterrupt

    def __enter__(self) -> _InterruptGuard:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)

    @contextlib.contextmanager
    def critical(self) -> Iterator[None]:
        self._critical = True
        try:
            yield
        finally:
            self._critical = False
        if self._pending:
            self._pending = False
            raise KeyboardInterrupt


# ------------------------------------------------------------------------------ the run
def _check_out(out: Path, resume: bool) -> None:
    if resume:
        if not (out / CHECKPOINT).exists() and not (out / PREVIOUS).exists():
            raise EvolveError(f"--resume: no checkpoint in {out}; nothing to resume (start a "
                              "new run without --resume)")
        return
    if out.exists() and not out.is_dir():
        raise EvolveError(f"--out {out} exists and is not a directory; choose another --out")
    if out.is_dir():
        ours = [p for p in (CHECKPOINT, LOG, REPERTOIRE) if (out / p).exists()]
        if ours:
            raise EvolveError(f"{out} already holds a run ({', '.join(ours)}); continue it with "
                              "--resume, or choose another --out (nothing was overwritten)")


def _noise_config(noise: str, params: dict[str, Any] | None) -> dict[str, Any]:
    try:
        return resolve_noise_params(noise, params)
    except NoiseError as exc:
        raise EvolveError(str(exc)) from None


def _check_samples(cfg: EvolveConfig, scenario: Scenario) -> None:
    """Robust strategies average samples of ``evals`` simulations: each must fly every emitter
    case equally often, or a genome's mean leans towards some emitter positions."""
    cases = len(scenario.emitters)
    if cfg.noise != "plain" and cfg.evals % cases:
        raise EvolveError(f"--noise {cfg.noise} averages samples of --evals simulations, and "
                          f"evaluation e flies emitter case e mod {cases}: --evals must be a "
                          f"multiple of the scenario's {cases} emitter cases, got {cfg.evals}")


def make_config(scenario: Scenario, *, init: int | None = None, batch: int | None = None,
                generations: int | None = None, evals: int | None = None, seed: int = 0,
                emitter: str = "paper", mutation: str | None = None,
                disabled_inputs: tuple[int, ...] | None = None, noise: str = "plain",
                noise_params: dict[str, Any] | None = None) -> EvolveConfig:
    """A config with the scenario's ``evolution`` defaults for every setting left ``None``
    (and the strategy's defaults for every ``noise_params`` entry not given)."""
    ev = scenario.evolution

    def _int(v: Any) -> Any:  # numpy integers -> int (JSON); anything else is validated below
        return int(v) if isinstance(v, np.integer) else v

    init, batch, generations, evals, seed = (_int(v) for v in (init, batch, generations, evals,
                                                               seed))
    cfg = EvolveConfig(scenario_yaml=scenario.yaml_text, scenario_name=scenario.name,
                       init=ev.init if init is None else init,
                       batch=ev.batch if batch is None else batch,
                       generations=ev.generations if generations is None else generations,
                       evals=ev.evals if evals is None else evals, seed=seed, emitter=emitter,
                       mutation=ev.mutation if mutation is None else mutation,
                       disabled_inputs=tuple(disabled_inputs or ()), noise=noise,
                       noise_params=_noise_config(noise, noise_params))
    cfg.validate()
    _check_samples(cfg, scenario)
    return cfg


def _resolve_resume(state: dict[str, Any], scenario: Scenario | None,
                    overrides: dict[str, Any]) -> EvolveConfig:
    saved = EvolveConfig(**state["config"])
    given = dict(asdict(saved))
    if scenario is not None:
        given["scenario_yaml"] = scenario.yaml_text
        given["scenario_name"] = scenario.name
    params = overrides.pop("noise_params", None) or {}
    for k, v in overrides.items():
        if v is not None:
            given[k] = v
    if given["noise"] != saved.noise:
        raise EvolveError(f"--resume with a different configuration: --noise ({saved.noise} "
                          f"in the checkpoint, {given['noise']} given). Resume with the "
                          "original settings or start a new run in another --out")
    given["noise_params"] = dict(saved.noise_params)
    for k, v in params.items():
        if v is not None:
            given["noise_params"][k] = v
    given["noise_params"] = _noise_config(given["noise"], given["noise_params"])
    cfg = EvolveConfig(**given)
    cfg.validate()
    diff = saved.mismatch(cfg)
    if diff:
        raise EvolveError("--resume with a different configuration: " + "; ".join(diff)
                          + ". Resume with the original settings (omitted flags are taken from "
                          "the checkpoint) or start a new run in another --out")
    return cfg


def build_repertoire(strategy: NoiseStrategy, scenario: Scenario, config: EvolveConfig,
                     totals: RunTotals, generations_done: int,
                     extra: dict[str, Any] | None = None) -> Repertoire:
    """The strategy's archive as a :class:`Repertoire` with the run's provenance."""
    e = strategy.elites_sorted()
    budget = {"init": config.init, "batch": config.batch, "generations": generations_done,
              "evals": config.evals, "simulations": totals.simulations}
    ablation = (f" --disable-inputs {','.join(map(str, config.disabled_inputs))}"
                if config.disabled_inputs else "")
    noise = ({"noise": config.noise, "noise_params": dict(config.noise_params),
              "budget_simulations": config.simulations,
              "resimulations": totals.resimulations}
             if config.noise != "plain" else {})
    prov = Provenance(seed=config.seed, budget=budget,
                      source=f"mfswarm evolve --scenario {config.scenario_name} --emitter "
                             f"{config.emitter} --mutation {config.mutation}{ablation}"
                             f"{config.noise_flags}",
                      extra={"emitter": config.emitter, "mutation": config.mutation,
                             "disabled_inputs": list(config.disabled_inputs), **noise,
                             **(extra or {})})
    return Repertoire(scenario=scenario, index=e["index"], genome=e["solution"],
                      descriptor_mean=e["measures"], descriptor_std=e["descriptor_std"],
                      fitness=e["objective"], n_evals=e["n_evals"], provenance=prov)


def _make_strategy(cfg: EvolveConfig, scn: Scenario, state: dict[str, Any] | None,
                   arrays: dict[str, np.ndarray] | None) -> NoiseStrategy:
    """The run's strategy, fresh or restored from a checkpoint.

    Seeds: ``SeedSequence(seed).spawn(4)``: the initial population, the ribs emitters, the ribs
    archive (``plain``; these three are the seeds of every run before ``--noise`` existed, so
    plain runs are unchanged) and the robust strategies' parent/mutation generator.
    """
    init_ss, emit_ss, arch_ss, noise_ss = np.random.SeedSequence(cfg.seed).spawn(4)
    lo, hi = scn.bounds_arrays()
    if cfg.noise == "plain":
        emitter_seed = int(emit_ss.generate_state(1)[0])
        init_rng = np.random.default_rng(init_ss)
        if state is None:
            archive = ScenarioArchive(scn, seed=int(arch_ss.generate_state(1)[0]))
            emitters = make_emitters(cfg.emitter, archive, scn, mutation=cfg.mutation,
                                     batch=cfg.batch, init=cfg.init, seed=emitter_seed)
        else:
            archive = ScenarioArchive.from_state(scn, arrays, state["archive"])
            emitters = make_emitters(cfg.emitter, archive, scn, mutation=cfg.mutation,
                                     batch=cfg.batch, init=cfg.init, seed=emitter_seed)
            emitters = restore_emitter_state(emitters, state["emitters"], archive)

        def initial() -> np.ndarray:  # drawn once, in generation 0
            return np.minimum(uniform_genomes(init_rng, lo, hi, cfg.init), hi)

        return PlainStrategy(archive=archive, scheduler=Scheduler(archive, emitters),
                             init_genomes=initial, evals=cfg.evals)
    strategy = make_strategy(cfg.noise, cfg.noise_params, scenario=scn, batch=cfg.batch,
                             init=cfg.init, evals=cfg.evals, mutation=cfg.mutation,
                             rng=np.random.default_rng(noise_ss),
                             init_rng=np.random.default_rng(init_ss),
                             budget=cfg.simulations // cfg.evals)
    if state is not None:
        strategy.restore(arrays, state["strategy"])
    return strategy


class _Evaluator:
    """The one evaluation path of a run: every backend call goes through it, so every
    simulation is counted (``totals``) and draws from a stream no other simulation of the run
    uses (generation ``g``'s seed, rows numbered across the generation's calls)."""

    def __init__(self, backend: Backend, cfg: EvolveConfig, totals: RunTotals) -> None:
        self._backend = backend
        self._cfg = cfg
        self._totals = totals
        self._seed = 0
        self._row = 0
        self.eval_s = 0.0
        self.sims = 0
        self.resims = 0
        self.genomes = 0

    def begin(self, generation: int) -> None:
        """Start generation ``generation``: its seed, row 0, zero counters."""
        self._seed = generation_seed(self._cfg.seed, generation)
        self._row = 0
        self.eval_s = 0.0
        self.sims = self.resims = self.genomes = 0

    def __call__(self, genomes: np.ndarray, new: int) -> Evaluated:
        te = time.perf_counter()
        res: BatchResult = self._backend.evaluate(genomes, self._cfg.evals, self._seed,
                                                  first_index=self._row)
        self.eval_s += time.perf_counter() - te
        b = genomes.shape[0]
        self._row += b
        self.sims += b * self._cfg.evals
        self.resims += (b - new) * self._cfg.evals
        self.genomes += new
        return Evaluated(per_eval=res.per_eval, fitness=res.fitness,
                         descriptors=res.descriptors, descriptor_std=res.descriptor_std)

    def commit(self) -> None:
        """Add this generation's counters to the run totals."""
        t = self._totals
        t.genomes += self.genomes
        t.simulations += self.sims
        t.resimulations += self.resims
        t.eval_s += self.eval_s


@dataclass(frozen=True, kw_only=True)
class EvolveOptions:
    """What :func:`evolve` is asked to do, keyword-only (pyribs style): the run's settings
    (``None``: the scenario's ``evolution`` section for a new run, the checkpoint's on resume)
    and how to run it. Validated by :func:`evolve` (:meth:`EvolveConfig.validate`).

    Attributes:
        init, batch, generations, evals, mutation: default to the scenario's ``evolution``
            section (new run) or to the checkpoint (resume; ``generations`` may be raised).
        seed: master seed (default 0). emitter: ``paper`` (default), ``iso_line``, ``cma_me``.
        disabled_inputs: controller inputs switched off in every simulation (the ablation
            study); part of the run's configuration.
        noise: ``plain`` (default, the paper's method), ``adaptive``, ``deep-grid`` or
            ``archive-sampling`` (:mod:`repertoires.noise`). noise_params: its parameters
            (``max_samples``, ``depth``, ``reeval_share``; defaults in
            :data:`repertoires.noise.NOISE_DEFAULTS`). Every strategy spends
            ``(init + batch x generations) x evals`` simulations.
        resume: continue from ``out/checkpoint``.
        dask, workers: evaluation backend (:func:`repertoires.backends.make_backend`);
            ``backend`` overrides both (it is not closed).
        progress: live progress bar on stderr (default: when stderr is a TTY).
        figure: write ``repertoire.png`` at the end.
        stop_after: stop (as if interrupted, raising :class:`EvolutionInterrupted`) once this
            many generations in total are finished; for tests and staged runs.
        predict: at the end, add single-flight predictions from this many fresh simulations
            per elite (:func:`repertoires.predictions.add_predictions`, prediction seed 0,
            streams no evolution simulation uses; 0 = none) to ``repertoire.npz``. They are not
            part of the evolution budget (``run.json`` reports them apart). Interrupted, they
            continue on ``--resume`` from ``DIR/.predictions.npz``; on resume the checkpoint's
            value is used unless given.
    """

    init: int | None = None
    batch: int | None = None
    generations: int | None = None
    evals: int | None = None
    seed: int | None = None
    emitter: str | None = None
    mutation: str | None = None
    disabled_inputs: tuple[int, ...] | None = None
    noise: str | None = None
    noise_params: dict[str, Any] | None = None
    resume: bool = False
    dask: str | None = None
    workers: int | None = None
    backend: Backend | None = None
    progress: bool | None = None
    figure: bool = True
    stop_after: int | None = None
    predict: int | None = None

    def settings(self) -> dict[str, Any]:
        """The run-configuration settings given (``None``: not given)."""
        return {"init": self.init, "batch": self.batch, "generations": self.generations,
                "evals": self.evals, "seed": self.seed, "emitter": self.emitter,
                "mutation": self.mutation, "disabled_inputs": self.disabled_inputs,
                "noise": self.noise, "noise_params": self.noise_params}


@dataclass
class _Run:
    """The state of a run between :func:`evolve`'s steps."""

    out: Path
    scn: Scenario
    cfg: EvolveConfig
    strategy: NoiseStrategy
    totals: RunTotals
    log: list[dict[str, Any]]
    next_gen: int
    predict: int | None
    backend: Backend
    own_backend: bool
    t_session: float = 0.0
    session_eval: float = 0.0
    session_sims: int = 0

    @property
    def plain(self) -> bool:
        return self.cfg.noise == "plain"

    def unfinished(self) -> bool:
        """Another generation fits in the budget."""
        if self.plain:
            return self.next_gen <= self.cfg.generations
        return self.totals.simulations + self.cfg.evals <= self.cfg.simulations


def evolve(out: str | os.PathLike[str], scenario: Scenario | str | None = None, *,
           options: EvolveOptions | None = None, **settings: Any) -> EvolveResult:
    """Run (or continue) a MAP-Elites evolution into directory ``out``.

    Args:
        out: run directory (created). Refused if it already holds a run and not resuming.
        scenario: a :class:`Scenario`, preset name or path; required for a new run, optional on
            resume (taken from the checkpoint; if given it must match).
        options: an :class:`EvolveOptions`; or its fields as keyword arguments
            (``evolve(out, "default", generations=10, seed=3)``), not both.
    Returns:
        An :class:`EvolveResult`.
    Raises:
        EvolveError: bad settings, an existing run without ``resume``, a mismatching resume.
        EvolutionInterrupted: Ctrl-C / SIGTERM (after the last checkpoint is safely written).

    The steps: :func:`_open_run` (configuration, strategy, backend), :func:`_start_dir`,
    :func:`_run_generations` (each one :func:`_one_generation`, checkpointed), :func:`_finish`
    (repertoire, predictions, figure, ``run.json``).
    """
    if options is None:
        try:
            options = EvolveOptions(**settings)
        except TypeError as exc:
            raise TypeError(f"evolve(): {exc}") from None
    elif settings:
        raise TypeError(f"evolve(): give options= or keyword settings, not both "
                        f"({', '.join(sorted(settings))})")
    run = _open_run(Path(out), scenario, options)
    try:
        _start_dir(run, options.resume)
        bar = _run_generations(run, options)
        return _finish(run, options, bar)
    finally:
        if run.own_backend:
            run.backend.close()


def _open_run(out: Path, scenario: Scenario | str | None, opts: EvolveOptions) -> _Run:
    """Check ``out``, resolve the configuration (new run, or the checkpoint's on resume), restore
    or create the strategy and make the backend, before anything is written."""
    _check_out(out, opts.resume)
    scn = None
    if scenario is not None:
        scn = scenario if isinstance(scenario, Scenario) else Scenario.load(scenario)
    if opts.resume:
        state, arrays = read_resume_checkpoint(out)
        cfg = _resolve_resume(state, scn, opts.settings())
        _check_resume_budget(out, cfg, state)
        if scn is None:
            scn = Scenario.from_yaml(cfg.scenario_yaml, source=f"{out / CHECKPOINT}")
    else:
        if scn is None:
            raise EvolveError("--scenario is required for a new run (a preset name such as "
                              "default or frontiers2020, or a YAML path)")
        cfg = make_config(scn, init=opts.init, batch=opts.batch, generations=opts.generations,
                          evals=opts.evals, seed=0 if opts.seed is None else opts.seed,
                          emitter=opts.emitter or "paper", mutation=opts.mutation,
                          disabled_inputs=opts.disabled_inputs, noise=opts.noise or "plain",
                          noise_params=opts.noise_params)
        state, arrays = None, None
    try:
        strategy = _make_strategy(cfg, scn, state, arrays)
    except (KeyError, ValueError, TypeError) as exc:
        raise EvolveError(f"checkpoint {out / CHECKPOINT} cannot be restored: {exc}") from None
    predict = opts.predict
    if state is None:
        next_gen = 0
        totals = RunTotals()
        log: list[dict[str, Any]] = []
    else:
        next_gen = int(state["next_generation"])
        totals = RunTotals(**state["totals"])
        log = list(state["log"])
        if predict is None:
            predict = state.get("predict")
    if predict is not None and (isinstance(predict, bool) or not isinstance(predict, int)
                                or predict < 0):
        raise EvolveError(f"--predict must be a non-negative integer, got {predict!r}")
    backend = opts.backend
    own_backend = backend is None
    if backend is None:  # before touching DIR: an unreachable cluster leaves nothing behind
        backend = make_backend(scn, dask=opts.dask, workers=opts.workers,
                               disabled_inputs=cfg.disabled_inputs)
    elif tuple(getattr(backend, "disabled_inputs", ())) != cfg.disabled_inputs:
        raise EvolveError(f"the given backend evaluates with inputs "
                          f"{tuple(getattr(backend, 'disabled_inputs', ()))} disabled, the run "
                          f"with {cfg.disabled_inputs}")
    return _Run(out=out, scn=scn, cfg=cfg, strategy=strategy, totals=totals, log=log,
                next_gen=next_gen, predict=predict, backend=backend, own_backend=own_backend)


def _check_resume_budget(out: Path, cfg: EvolveConfig, state: dict[str, Any]) -> None:
    """A resume continues or extends a run, never shortens it below what it has done."""
    done = int(state["next_generation"]) - 1  # generations after the initial batch
    spent = int(state["totals"]["simulations"])
    if cfg.noise == "plain" and cfg.generations < done:
        raise EvolveError(
            f"--generations {cfg.generations}: the run in {out} has already done {done} "
            f"generations (budget {state['config']['generations']}); --resume continues or "
            f"extends a run and never rewrites its history: give --generations {done} or "
            "more, or start a new run in another --out (nothing was changed)")
    if cfg.noise != "plain" and cfg.simulations < spent:
        raise EvolveError(
            f"--generations {cfg.generations}: a budget of {cfg.simulations} simulations, "
            f"but the run in {out} has already spent {spent} (budget "
            f"{state['config']['generations']} generations); --resume continues or "
            "extends a run and never rewrites its history: give --generations "
            f"{state['config']['generations']} or more, or start a new run in another "
            "--out (nothing was changed)")


def _start_dir(run: _Run, resume: bool) -> None:
    """Create the run directory, drop temp files a kill -9 left, write the first checkpoint of
    a new run and the log as the checkpoint has it."""
    out = run.out
    out.mkdir(parents=True, exist_ok=True)
    for stale in out.glob(f".{CHECKPOINT}.*.tmp"):  # left by a kill -9 during a write
        with contextlib.suppress(OSError):
            stale.unlink()
    if not resume:  # generation "-1": a run killed during the initial batch can resume
        write_checkpoint(out / CHECKPOINT, run.cfg, 0, run.strategy, run.totals, run.log,
                         run.predict)
    rewrite_log(out / LOG, run.log)  # on resume: drops a row appended after the checkpoint


def _run_generations(run: _Run, opts: EvolveOptions) -> Progress:
    """Run generations until the budget is spent, each checkpointed; Ctrl-C / SIGTERM (or
    ``stop_after``) raise :class:`EvolutionInterrupted` after the last checkpoint."""
    cfg, totals = run.cfg, run.totals
    bar = Progress(cfg.generations + 1, enabled=opts.progress)
    run.t_session = time.perf_counter()
    ev = _Evaluator(run.backend, cfg, totals)
    with _InterruptGuard() as guard:
        try:
            while run.unfinished():
                if opts.stop_after is not None and run.next_gen >= opts.stop_after:
                    raise KeyboardInterrupt
                filled, qd, mx = _one_generation(run, ev, guard)
                el = time.perf_counter() - run.t_session
                rate = run.session_sims / run.session_eval if run.session_eval > 0 else 0.0
                left_sims = (cfg.batch * cfg.evals * (cfg.generations + 1 - run.next_gen)
                             if run.plain else cfg.simulations - totals.simulations)
                eta = left_sims * (el / run.session_sims) if run.session_sims else float("nan")
                bar.update(run.next_gen, totals.genomes, filled, qd, mx, rate, eta,
                           fraction=None if run.plain else totals.simulations / cfg.simulations)
        except KeyboardInterrupt:
            bar.close()
            raise EvolutionInterrupted(run.out, run.next_gen) from None
    bar.close()
    return bar


def _one_generation(run: _Run, ev: _Evaluator, guard: _InterruptGuard) -> tuple[int, float,
                                                                                  float]:
    """One generation: the strategy's evaluations, then (not interruptible) the counters, the
    log row and the checkpoint. Returns (filled cells, QD score, max fitness)."""
    cfg, totals, strategy = run.cfg, run.totals, run.strategy
    t0 = time.perf_counter()
    n_before = strategy.stats()[0]
    ev.begin(run.next_gen)
    left = None if run.plain else (cfg.simulations - totals.simulations) // cfg.evals
    strategy.run_generation(run.next_gen, ev, left)
    with guard.critical():
        dt_gen = time.perf_counter() - t0
        ev.commit()
        totals.wall_s += dt_gen
        run.session_eval += ev.eval_s
        run.session_sims += ev.sims
        filled, qd, mx, mean = strategy.stats()
        row = {"generation": run.next_gen, "genomes": totals.genomes,
               "simulations": totals.simulations, "filled": filled,
               "coverage_pct": 100.0 * filled / run.scn.archive.n_cells,
               "qd_score": qd, "max_fitness": mx, "mean_fitness": mean,
               "new_cells": filled - n_before, "eval_s": round(ev.eval_s, 4),
               "generation_s": round(dt_gen, 4),
               "sims_per_s": round(ev.sims / ev.eval_s, 2) if ev.eval_s > 0 else 0.0,
               "resimulations": totals.resimulations}
        run.log.append(row)
        run.next_gen += 1
        tc = time.perf_counter()
        write_checkpoint(run.out / CHECKPOINT, cfg, run.next_gen, strategy, totals, run.log,
                         run.predict)
        append_log(run.out / LOG, row)
        # counted in the next checkpoint (and in the result)
        totals.wall_s += time.perf_counter() - tc
    return filled, qd, mx


def _finish(run: _Run, opts: EvolveOptions, bar: Progress) -> EvolveResult:
    """The repertoire of the finished run (with predictions if asked), its figure and
    ``run.json``."""
    cfg, totals, scn, out, backend = run.cfg, run.totals, run.scn, run.out, run.backend
    done = cfg.generations if run.plain else max(run.next_gen - 1, 0)
    rep = build_repertoire(run.strategy, scn, cfg, totals, done,
                           extra={"backend": backend.description,
                                  "wall_s": round(totals.wall_s, 3),
                                  "eval_s": round(totals.eval_s, 3)})
    predict = run.predict
    prediction_s = 0.0
    if predict:
        from repertoires.predictions import add_predictions

        tp = time.perf_counter()
        try:
            rep = add_predictions(rep, evals=int(predict), seed=0, backend=backend,
                                  progress=bool(bar.enabled),
                                  checkpoint=out / PREDICTION_CHECKPOINT)
        except KeyboardInterrupt:
            raise EvolutionInterrupted(out, run.next_gen) from None
        prediction_s = time.perf_counter() - tp
    rep.save(out / REPERTOIRE)
    if opts.figure:
        from repertoires.figures import save_repertoire_figure

        save_repertoire_figure(rep, out / FIGURE,
                               title=f"{scn.name}: {len(rep)} elites "
                                     f"({100 * rep.coverage:.1f} %), QD {rep.qd_score:.1f}")
    session_wall = time.perf_counter() - run.t_session
    summary = {"config": {k: v for k, v in asdict(cfg).items() if k != "scenario_yaml"},
               "totals": asdict(totals), "elites": len(rep),
               "coverage_pct": 100 * rep.coverage, "qd_score": rep.qd_score,
               "repertoire_id": rep.repertoire_id, "backend": backend.description,
               "budget_simulations": cfg.simulations, "generations_run": run.next_gen - 1,
               "predictions": ({"evals": int(predict), "seed": 0,
                                "simulations": int(predict) * len(rep),
                                "wall_s": round(prediction_s, 3)} if predict else None)}
    text = json.dumps(summary, indent=2, sort_keys=True).encode()
    atomic_write(out / SUMMARY, lambda f: f.write(text))
    return EvolveResult(repertoire=rep, out=out, config=cfg, totals=totals,
                        session_wall_s=session_wall, session_eval_s=run.session_eval,
                        log=run.log)
