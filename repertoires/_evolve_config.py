"""What an evolution run is: :class:`EvolveOptions` (what a call of
:func:`repertoires.evolve.evolve` asks for), :class:`EvolveConfig` (the run's checkpointed
configuration, its validation and the resume comparison), :func:`make_config`, the counters
(:class:`RunTotals`), the result (:class:`EvolveResult`), the errors and the generation seeds.
Private: import the names from :mod:`repertoires.evolve`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mfbase.errors import MfswarmError
from repertoires.backends import Backend
from repertoires.emitters import EMITTERS, MUTATIONS
from repertoires.noise import ROBUST_VARIATIONS, NoiseError, resolve_noise_params
from repertoires.repertoire import Repertoire, canonical_scenario
from sim import Scenario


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
        if self.noise != "plain" and self.emitter not in ROBUST_VARIATIONS:
            raise EvolveError(f"--noise {self.noise} breeds with --emitter "
                              f"{' or '.join(ROBUST_VARIATIONS)}; --emitter {self.emitter} works "
                              "with --noise plain only")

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

