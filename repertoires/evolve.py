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

Layout (every name below imports from here): :mod:`repertoires._evolve_config` holds what a run
is (:class:`EvolveOptions`, :class:`EvolveConfig`, :func:`make_config`, :class:`RunTotals`,
:class:`EvolveResult`, the errors, :func:`generation_seed`); :mod:`repertoires._evolve_files`
the checkpoint and log files, the progress bar and the interrupt guard; this module the driver:
:func:`evolve` in named steps (:func:`_open_run`, :func:`_start_dir`, :func:`_run_generations`,
:func:`_one_generation`, :func:`_finish`), the strategy it builds and the one evaluation path.
The resume guarantee above is a property of them together (the checkpoint's content, the order
of its writes, the configuration checks on resume): the driver is the one place that orders them.
"""

from __future__ import annotations

import contextlib
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from ribs.schedulers import Scheduler

from repertoires._evolve_config import (  # noqa: F401  (re-exported)
    EvolutionInterrupted,
    EvolveConfig,
    EvolveError,
    EvolveOptions,
    EvolveResult,
    RunTotals,
    _resolve_resume,
    generation_seed,
    make_config,
)
from repertoires._evolve_files import (  # noqa: F401  (re-exported)
    CHECKPOINT,
    CHECKPOINT_FORMAT,
    CHECKPOINT_VERSION,
    FIGURE,
    LOG,
    LOG_COLUMNS,
    PREDICTION_CHECKPOINT,
    PREVIOUS,
    REPERTOIRE,
    SUMMARY,
    Progress,
    _InterruptGuard,
    append_log,
    read_checkpoint,
    read_resume_checkpoint,
    rewrite_log,
    write_checkpoint,
)
from repertoires.archive import ScenarioArchive
from repertoires.backends import Backend, BatchResult, make_backend
from repertoires.emitters import make_emitters, restore_emitter_state, uniform_genomes
from repertoires.noise import Evaluated, NoiseStrategy, PlainStrategy, make_strategy
from repertoires.repertoire import Provenance, Repertoire, atomic_write
from sim import Scenario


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
                             budget=cfg.simulations // cfg.evals, variation=cfg.emitter)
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
