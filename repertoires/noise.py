"""Noise-handling strategies of ``mfswarm evolve --noise`` (which genomes are simulated, how often,
and which ones the repertoire keeps).

A controller's descriptors are noisy: one 900 s flight of the same genome varies by a single-run
std of 0.05-0.17 per descriptor (median 0.1 on the network axis, whose bins are 0.01 wide), while
its fitness 2 / (1 + |k| + |t|) depends on the genome alone. Plain MAP-Elites files a genome by
the mean of ``evals`` flights and never looks again, so the archive keeps lucky draws: a genome
whose mean happened to land in a cell it does not belong to takes that cell, and the re-filing
of the paper's Table 1 (100 fresh flights per elite) loses most of them. The strategies here
spend part of the same simulation budget on deciding cells correctly.

Every strategy simulates in units of one *sample* = ``evals`` simulations of one genome
(evaluation ``e`` flies emitter case ``e mod len(emitters)``, so with ``evals`` a multiple of the
number of emitter cases every sample flies each case equally often and a genome's accumulated mean
is never biased towards one emitter position). A genome's descriptor estimate is the mean of all
its simulations (explicit averaging), its ``descriptor_std`` their std and ``n_evals`` their count.
Every simulation, including re-evaluations of stored genomes, is counted against one budget,
``(init + batch x generations) x evals`` simulations: the plain run's. The robust strategies run
generations until it is spent exactly.

* ``plain`` (:class:`PlainStrategy`): the paper's method (MODEL 7-8), a ribs
  :class:`~repertoires.archive.ScenarioArchive` and :class:`~ribs.schedulers.Scheduler` with any
  ``--emitter``. Each genome one sample; filed once, never re-evaluated.
* ``adaptive`` (:class:`AdaptiveSampling`): adaptive sampling after Justesen, Risi & Mouret,
  "MAP-Elites for noisy domains by adaptive sampling" (GECCO 2019 companion). New genomes start
  with one sample. One elite per cell. A newcomer that would take an occupied cell (it is
  fitter than the elite there) *challenges* it: the elite gets one more sample, and the challenger
  gets samples until it has as many as the elite (at most ``max_samples``) before it may replace
  it; both are re-filed by their new means after every round (an elite whose mean left its cell is
  moved and competes in its new cell by the same rules). Samples are thus spent where they decide
  cells, and an elite's sample count grows with how contested its cell is. A newcomer reaching an
  empty cell enters with the samples it has.
* ``deep-grid`` (:class:`DeepGrid`): Deep-Grid MAP-Elites after Flageat & Cully, "Fast and stable
  MAP-Elites in noisy domains using deep grids" (ALIFE 2020). Each cell keeps up to ``depth``
  genomes (the fittest that landed there). Parents: a cell uniformly among the occupied ones, then
  a genome of that cell with probability proportional to fitness; every parent chosen is
  re-evaluated (one sample) and re-filed by its new mean, so genomes that do not belong to a cell
  drift out of it, and the genomes below them in the cell's depth take over. The repertoire is the
  fittest genome of each cell. Deviation: where the original replaces a genome's descriptor by its
  latest evaluation, ours averages all of its samples (explicit averaging, which the comparison of
  Flageat, Grillotti & Cully 2023 found to matter), so a genome's stored mean only gets better.
* ``archive-sampling`` (:class:`ArchiveSampling`): re-evaluation of the archive with explicit
  averaging, after the Archive-Sampling baseline of Flageat, Grillotti & Cully, "Uncertain
  Quality-Diversity: Evaluation methodology and new methods for Quality-Diversity in Uncertain
  Domains" (IEEE TEVC 2023), which re-evaluates every stored genome every generation and averages
  its evaluations, in a deep archive. At this budget re-evaluating every elite every generation
  would leave nothing for new genomes, so ours spends a share ``reeval_share`` of every
  generation's samples on the elites (the fittest genome of each cell, ``depth`` kept per cell)
  that have the *fewest* samples, one sample each, and re-files them; the rest are offspring of
  the paper's operator (parents uniformly among the elites). A lucky newcomer that takes a cell
  has one sample, so it is among the first re-evaluated; when it moves out, the genome below it
  in the cell takes over.

Variation: the robust strategies breed with the paper's operator (one gene, a Gaussian step) or,
with ``--emitter iso_line``, with ribs' Iso+LineDD operator (Vassiliades & Mouret 2018: an
isotropic Gaussian step plus a step along the line to a second elite drawn uniformly; the same
operator and parameters as ``--noise plain --emitter iso_line``), whichever parents the strategy
picks. CMA-ME stays with ``plain``.

Randomness: each strategy draws parents and mutations from one ``numpy`` Generator seeded from
the run's seed, and is checkpointed with it (:meth:`NoiseStrategy.state` /
:meth:`NoiseStrategy.restore`); every decision is made in a canonical order (batch order, then
storage order), so a resumed run, any backend and any thread count give the same result.

Layout: the shared store :class:`DeepArchive` is in :mod:`repertoires._deep_archive` (imported
from here); this module keeps the interface, the four strategies and :func:`make_strategy`. The
strategies stay together (about 500 lines, half of them docstrings) because they are one
interface (:class:`NoiseStrategy`) over one store and one budget rule: comparing them, which is
the module's purpose, is reading them side by side.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from mfbase.errors import MfswarmError
from repertoires._deep_archive import DeepArchive

if TYPE_CHECKING:  # the CLI imports this module for its choices: keep ribs and numba out
    from mfbase.scenario import Scenario
    from repertoires.archive import ScenarioArchive

#: The ``--noise`` choices.
NOISE_STRATEGIES = ("plain", "adaptive", "deep-grid", "archive-sampling")
#: Each strategy's parameters and their defaults (``--max-samples``, ``--depth``,
#: ``--reeval-share``); a parameter given to a strategy that has no such parameter is refused.
NOISE_DEFAULTS: dict[str, dict[str, Any]] = {
    "plain": {},
    "adaptive": {"max_samples": 10},
    "deep-grid": {"depth": 10},
    "archive-sampling": {"depth": 4, "reeval_share": 0.5, "final_share": 0.0},
}


#: The variation operators (``--emitter``) the robust strategies breed with: the paper's, and
#: ribs' Iso+LineDD. CMA-ME (``cma_me``) ranks its offspring by archive improvement and adapts to
#: it, which these strategies' re-filings would feed with noise: plain only.
ROBUST_VARIATIONS = ("paper", "iso_line")


class NoiseError(MfswarmError):
    """A bad ``--noise`` strategy or parameter."""


def resolve_noise_params(noise: str, params: dict[str, Any] | None) -> dict[str, Any]:
    """The full parameter dict of strategy ``noise``: its defaults overridden by ``params``.

    Raises:
        NoiseError: unknown strategy, a parameter the strategy does not have, or a bad value.
    """
    if noise not in NOISE_DEFAULTS:
        raise NoiseError(f"--noise must be one of {', '.join(NOISE_STRATEGIES)}, got {noise!r}")
    out = dict(NOISE_DEFAULTS[noise])
    for key, value in (params or {}).items():
        if value is None:
            continue
        if key not in out:
            have = ", ".join(f"--{k.replace('_', '-')}" for k in out) or "no parameters"
            raise NoiseError(f"--{key.replace('_', '-')} does not apply to --noise {noise} "
                             f"(it takes {have})")
        out[key] = value
    for key in ("max_samples", "depth"):
        if key in out:
            v = out[key]
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise NoiseError(f"--{key.replace('_', '-')} must be a positive integer, "
                                 f"got {v!r}")
            out[key] = int(v)
    for key in ("reeval_share", "final_share"):
        if key in out:
            v = out[key]
            if isinstance(v, bool) or not isinstance(v, int | float) or not 0 <= float(v) < 1:
                raise NoiseError(f"--{key.replace('_', '-')} must be a number in [0, 1), "
                                 f"got {v!r}")
            out[key] = float(v)
    return out


# ------------------------------------------------------------------------------ evaluation
@dataclass(frozen=True)
class Evaluated:
    """One backend call's simulations, as a strategy sees them.

    Attributes:
        per_eval: (R, evals, 3) float64, every simulation's descriptors, row r = one sample.
        fitness: (R,) float64, 2 / (1 + |k| + |t|) of each row's genome.
        descriptors, descriptor_std: (R, 3) float64, each row's mean and std over its ``evals``.
    """

    per_eval: np.ndarray
    fitness: np.ndarray
    descriptors: np.ndarray
    descriptor_std: np.ndarray


#: ``evaluate(genomes (R, 32), new)`` simulates one sample of each row and counts it against the
#: budget; ``new`` says how many of the leading rows are genomes never simulated before (the rest
#: are re-evaluations).
EvaluateFn = Callable[[np.ndarray, int], Evaluated]


class NoiseStrategy(ABC):
    """What every strategy provides to :func:`repertoires.evolve.evolve`.

    ``run_generation`` simulates through ``evaluate`` (never more than ``budget_samples``
    samples) and updates the archive; the rest read the archive.
    """

    name: str = ""

    @abstractmethod
    def run_generation(self, generation: int, evaluate: EvaluateFn,
                       budget_samples: int | None) -> None:
        """Generation 0: the initial random genomes; later ones: offspring (and
        re-evaluations). ``budget_samples``: samples left (``None``: unlimited, plain)."""

    @abstractmethod
    def elites_sorted(self) -> dict[str, np.ndarray]:
        """The repertoire: ``index`` (E,) int64, ``solution`` (E, 32), ``objective`` (E,),
        ``measures`` (E, 3), ``descriptor_std`` (E, 3), ``n_evals`` (E,) int64, sorted by
        flat cell index."""

    def stats(self) -> tuple[int, float, float, float]:
        """(elites, QD-score, max fitness, mean fitness) of the repertoire."""
        obj = self.elites_sorted()["objective"]
        if not obj.size:
            return 0, 0.0, 0.0, 0.0
        return int(obj.size), float(np.sum(obj)), float(np.max(obj)), float(np.mean(obj))

    @abstractmethod
    def state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Checkpoint: (arrays, JSON-able dict)."""

    @abstractmethod
    def restore(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        """Put :meth:`state` back into a freshly made strategy (same config)."""


# ------------------------------------------------------------------------------ plain
class PlainStrategy(NoiseStrategy):
    """The paper's method: a ribs archive and scheduler; each genome one sample, filed once.

    Args:
        archive: the run's :class:`ScenarioArchive`. scheduler: a ribs ``Scheduler`` over it.
        init_genomes: callable returning the (init, 32) initial population.
        evals: simulations per sample (``n_evals`` of every elite).
    """

    name = "plain"

    def __init__(self, *, archive: ScenarioArchive, scheduler: Any,
                 init_genomes: Callable[[], np.ndarray], evals: int) -> None:
        self.archive = archive
        self.scheduler = scheduler
        self._init_genomes = init_genomes
        self._evals = int(evals)

    def run_generation(self, generation: int, evaluate: EvaluateFn,
                       budget_samples: int | None) -> None:
        genomes = self._init_genomes() if generation == 0 else self.scheduler.ask()
        res = evaluate(genomes, genomes.shape[0])
        nev = np.full(genomes.shape[0], self._evals, dtype=np.int64)
        if generation == 0:
            self.archive.add(genomes, res.fitness, res.descriptors,
                             descriptor_std=res.descriptor_std, n_evals=nev)
        else:
            self.scheduler.tell(res.fitness, res.descriptors,
                                descriptor_std=res.descriptor_std, n_evals=nev)

    def elites_sorted(self) -> dict[str, np.ndarray]:
        return self.archive.elites_sorted()

    def stats(self) -> tuple[int, float, float, float]:
        n = len(self.archive)
        if not n:
            return 0, 0.0, 0.0, 0.0
        obj = self.archive.data("objective")
        return n, float(np.sum(obj)), float(np.max(obj)), float(np.mean(obj))

    def state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        return self.archive.state()

    def restore(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        # evolve() rebuilds a plain run from the ribs archive and emitters it checkpoints and
        # returns before restoring a strategy; reaching this is a bug in evolve(), not input
        raise RuntimeError("internal error: a plain run is restored by evolve() from its ribs "
                           "archive and emitters, not by PlainStrategy.restore")



# ------------------------------------------------------------------------------ robust base
class _RobustStrategy(NoiseStrategy):
    """Shared parts: the deep archive, the paper's mutation, parent choice, budget split.

    Args:
        scenario: bounds, sigmas, binning. batch: offspring per generation. init: initial
            random genomes. evals: simulations per sample. mutation: ``ffi2020`` | ``uniform``.
        rng: parent choice and mutation. init_rng: the initial population (the plain run's
            stream, so generation 0 flies the same genomes).
        depth: genomes kept per cell.
        budget: the run's whole budget in samples (None: unknown; strategies that plan their
            spending over the run need it).
    """

    def __init__(self, *, scenario: Scenario, batch: int, init: int, evals: int, mutation: str,
                 rng: np.random.Generator, init_rng: np.random.Generator, depth: int,
                 budget: int | None = None, variation: str = "paper") -> None:
        from repertoires.emitters import gene_sigmas

        self._scn = scenario
        self._batch = int(batch)
        self._init = int(init)
        self._evals = int(evals)
        self._mutation = mutation
        self._lo, self._hi = scenario.bounds_arrays()
        self._sigmas = gene_sigmas(scenario.evolution.mutation_sigma)
        self.rng = rng
        self._init_rng = init_rng
        self.budget = budget
        self.archive = DeepArchive(scenario, depth=depth)
        if variation not in ROBUST_VARIATIONS:
            raise NoiseError(f"--noise {self.name} breeds with {' or '.join(ROBUST_VARIATIONS)}"
                             f" (--emitter), got {variation!r}")
        self._variation = variation

    def _initial(self, budget_samples: int | None) -> np.ndarray:
        from repertoires.emitters import uniform_genomes

        n = self._init if budget_samples is None else min(self._init, budget_samples)
        return np.minimum(uniform_genomes(self._init_rng, self._lo, self._hi, n), self._hi)

    def _mutate(self, parents: np.ndarray) -> np.ndarray:
        """(B, 32) offspring of ``parents`` (B, 32): the paper's one-gene mutation, or with
        ``--emitter iso_line`` ribs' Iso+LineDD towards elites drawn uniformly (as ribs'
        ``IsoLineEmitter`` picks its second parents)."""
        from repertoires.emitters import iso_line, mutate

        if self._variation == "iso_line":
            others = self.archive.genome[self._uniform_elite_parents(parents.shape[0])]
            return iso_line(parents, others, self.rng, self._lo, self._hi)
        return mutate(parents, self.rng, self._mutation, self._sigmas, self._lo, self._hi)[0]

    def _uniform_elite_parents(self, n: int) -> np.ndarray:
        """(n,) slots: cells uniformly among the occupied ones, each cell's elite."""
        elites = self.archive.elite_slots()
        return elites[self.rng.integers(0, elites.size, size=n)]

    def _new(self, genomes: np.ndarray, evaluate: EvaluateFn) -> np.ndarray:
        """Simulate one sample of each new genome; returns their slots."""
        res = evaluate(genomes, genomes.shape[0])
        slots = self.archive.new(genomes, res.fitness)
        self.archive.accumulate(slots, res.per_eval)
        return slots

    def _resample(self, slots: list[int] | np.ndarray, evaluate: EvaluateFn) -> None:
        """One more sample of each slot (a slot may repeat)."""
        s = np.asarray(slots, dtype=np.int64)
        if not s.size:
            return
        res = evaluate(self.archive.genome[s], 0)
        self.archive.accumulate(s, res.per_eval)

    def elites_sorted(self) -> dict[str, np.ndarray]:
        return self.archive.elites_sorted()

    def state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        return self.archive.state(), {"rng": self.rng.bit_generator.state,
                                      "init_rng": self._init_rng.bit_generator.state}

    def restore(self, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
        self.archive = DeepArchive.from_state(self._scn, self.archive.depth, arrays)
        self.rng.bit_generator.state = meta["rng"]
        self._init_rng.bit_generator.state = meta["init_rng"]


# ------------------------------------------------------------------------------ adaptive
class AdaptiveSampling(_RobustStrategy):
    """Adaptive sampling (Justesen, Risi & Mouret 2019), batched by generation (module
    docstring). ``max_samples``: the most samples a genome gets (challenger and elite)."""

    name = "adaptive"

    def __init__(self, *, max_samples: int = 10, **kw: Any) -> None:
        super().__init__(depth=1, **kw)
        self._max = int(max_samples)

    def run_generation(self, generation: int, evaluate: EvaluateFn,
                       budget_samples: int | None) -> None:
        left = math.inf if budget_samples is None else budget_samples
        if generation == 0:
            genomes = self._initial(budget_samples)
        else:
            n = int(min(self._batch, left))
            genomes = self._mutate(self.archive.genome[self._uniform_elite_parents(n)])
        if not genomes.shape[0]:
            return
        pending = [int(s) for s in self._new(genomes, evaluate)]
        left -= len(pending)
        self._resolve(pending, evaluate, left)

    def _resolve(self, pending: list[int], evaluate: EvaluateFn, left: float) -> None:
        """File candidates (unplaced genomes with samples) in order, sampling challengers and
        challenged elites in rounds until every candidate is placed or dropped."""
        arc, ev = self.archive, self._evals
        challenged: dict[int, tuple[int, int]] = {}  # candidate -> (cell, elite) last challenged
        exhausted = False
        while pending:
            requests: list[int] = []
            waiting: list[int] = []
            sampled_elites: set[int] = set()
            cells = arc.cell_of(pending)
            for s, c in zip(pending, cells, strict=True):
                c = int(c)
                inc = arc.elite(c)
                if inc is None:
                    arc.place(s)
                    continue
                if arc.fitness[s] <= arc.fitness[inc]:
                    continue  # dropped: it cannot win this cell
                n_s, n_inc = arc.samples(s, ev), arc.samples(inc, ev)
                if inc in sampled_elites:
                    n_inc += 1  # already getting its sample of this round
                elif (challenged.get(s) != (c, inc) and n_s <= n_inc < self._max
                      and not exhausted):
                    sampled_elites.add(inc)  # challenged: the elite gets one more sample
                    requests.append(inc)
                    n_inc += 1
                challenged[s] = (c, inc)
                need = min(n_inc, self._max) - n_s
                if need <= 0:
                    arc.unplace(inc)  # replaced: one genome per cell
                    arc.place(s)
                elif not exhausted:
                    requests.extend([s] * need)
                    waiting.append(s)
                # else: no budget left to decide; the challenger is dropped
            if not requests:
                return
            if len(requests) > left:  # the run's last round: what the budget affords
                requests = requests[:int(left)]
                exhausted = True
            left -= len(requests)
            self._resample(requests, evaluate)
            moved = []
            for inc in sorted(sampled_elites):
                if arc.cell[inc] >= 0 and int(arc.cell_of([inc])[0]) != int(arc.cell[inc]):
                    arc.unplace(inc)
                    moved.append(inc)  # competes in its new cell by the same rules
            pending = waiting + moved


# ------------------------------------------------------------------------------ deep grid
class DeepGrid(_RobustStrategy):
    """Deep-Grid MAP-Elites (Flageat & Cully 2020) with explicit averaging (module
    docstring). ``depth``: genomes kept per cell."""

    name = "deep-grid"

    def __init__(self, *, depth: int = 10, **kw: Any) -> None:
        super().__init__(depth=depth, **kw)

    def _deep_parents(self, n: int) -> np.ndarray:
        """(n,) slots: a cell uniformly among the occupied ones, then a genome of it with
        probability proportional to fitness."""
        cells = self.archive.occupied()
        pick = cells[self.rng.integers(0, cells.size, size=n)]
        u = self.rng.random(n)
        out = np.empty(n, dtype=np.int64)
        for i, (c, x) in enumerate(zip(pick, u, strict=True)):
            m = self.archive.members(int(c))
            cum = np.cumsum(self.archive.fitness[m])
            out[i] = m[min(int(np.searchsorted(cum, x * cum[-1], side="right")), len(m) - 1)]
        return out

    def run_generation(self, generation: int, evaluate: EvaluateFn,
                       budget_samples: int | None) -> None:
        arc = self.archive
        left = math.inf if budget_samples is None else budget_samples
        if generation == 0:
            slots = self._new(self._initial(budget_samples), evaluate)
            for s in slots:
                arc.place(int(s))
            return
        n = int(min(self._batch, left))
        if n < 1:
            return
        parents = self._deep_parents(n)
        children = self._mutate(arc.genome[parents])
        reeval = np.unique(parents)[:max(0, int(min(left - n, n)))]
        self._resample(reeval, evaluate)
        for s in reeval:  # re-filed by their new means
            arc.refile(int(s))
        for s in self._new(children, evaluate):
            arc.place(int(s))


# ------------------------------------------------------------------------------ archive sampling
class ArchiveSampling(_RobustStrategy):
    """Budgeted archive re-evaluation with explicit averaging, in a deep archive (module
    docstring).

    Args:
        depth: genomes kept per cell.
        reeval_share: share of each generation's samples spent re-evaluating elites.
        final_share: share of the whole budget kept for the end: once no more than that is
            left, generations only re-evaluate (as many samples as a generation had before),
            so the repertoire's elites are the best-sampled genomes of the run.
    Re-evaluation goes to the elites with the fewest samples, one sample at a time (a
    generation's samples are handed out like water filling the lowest counts; ties by cell).
    """

    name = "archive-sampling"

    def __init__(self, *, depth: int = 4, reeval_share: float = 0.5, final_share: float = 0.0,
                 **kw: Any) -> None:
        super().__init__(depth=depth, **kw)
        self._share = float(reeval_share)
        self._final = float(final_share)

    def _least_sampled(self, n: int) -> np.ndarray:
        """(n',) slots for n' = min(n, ...) samples: repeatedly the elite with the fewest
        samples (counting those already handed out), ties by cell; a slot may repeat."""
        import heapq

        arc = self.archive
        elites = arc.elite_slots()
        if not elites.size or n < 1:
            return np.zeros(0, dtype=np.int64)
        heap = [(int(c), i) for i, c in enumerate(arc.count[elites])]
        heapq.heapify(heap)
        out = []
        for _ in range(int(n)):
            c, i = heapq.heappop(heap)
            out.append(int(elites[i]))
            heapq.heappush(heap, (c + self._evals, i))
        return np.array(out, dtype=np.int64)

    def run_generation(self, generation: int, evaluate: EvaluateFn,
                       budget_samples: int | None) -> None:
        arc = self.archive
        left = math.inf if budget_samples is None else budget_samples
        if generation == 0:
            for s in self._new(self._initial(budget_samples), evaluate):
                arc.place(int(s))
            return
        n_re = int(round(self._batch * self._share / (1.0 - self._share)))
        final = (budget_samples is not None and self.budget is not None
                 and left <= self._final * self.budget)
        n_off = 0 if final else int(min(self._batch, left))
        n_re = int(min(self._batch + n_re if final else n_re, left - n_off))
        if n_off + n_re < 1:
            return
        reeval = self._least_sampled(n_re)
        children = (self._mutate(arc.genome[self._uniform_elite_parents(n_off)])
                    if n_off else None)
        self._resample(reeval, evaluate)
        for s in np.unique(reeval):
            arc.refile(int(s))
        if children is not None:
            for s in self._new(children, evaluate):
                arc.place(int(s))


def make_strategy(noise: str, params: dict[str, Any], **kw: Any) -> _RobustStrategy:
    """A robust strategy (not ``plain``) with the shared keyword arguments of
    :class:`_RobustStrategy` and its own ``params``."""
    cls = {"adaptive": AdaptiveSampling, "deep-grid": DeepGrid,
           "archive-sampling": ArchiveSampling}.get(noise)
    if cls is None:
        raise NoiseError(f"no robust strategy {noise!r}")
    return cls(**params, **kw)
