"""The analysis budgets: how much simulation each ``mfswarm analyze`` experiment spends.

One place for every number. ``quick`` is the test suite's budget (each analysis in <= ~15 s on
2 cores), ``small`` takes minutes, ``medium`` a few hours in total on a 2-core machine and
``paper`` is the budget of Engebraaten et al. (2020): 1000 runs per distribution / transition,
200 generations x 200 genomes, 8 runs per ablation condition, re-evaluation with 20/50/100.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

from mfbase.errors import MfswarmError


@dataclass(frozen=True)
class EvolutionBudget:
    """One MAP-Elites run: ``init`` random genomes, then ``generations`` x ``batch`` offspring,
    each simulated ``evals`` times."""

    init: int
    batch: int
    generations: int
    evals: int

    @property
    def simulations(self) -> int:
        """Simulations of one run."""
        return (self.init + self.batch * self.generations) * self.evals


@dataclass(frozen=True)
class Budget:
    """Everything an analysis needs to know about its size.

    Attributes:
        name: quick | small | medium | paper.
        uncertainty_runs: single simulations per primitive for the descriptor distributions.
        transition_runs: runs averaged per transition pair.
        transition_sample_s: sampling period of the transition curves [s].
        evolution: the run behind the repertoire figures (and its progression).
        progression: generations at which the progression figure shows the repertoire
            (0 = the initial batch; clipped to ``evolution.generations``).
        combined_runs: independent runs merged into the combined repertoire.
        noise_evolution: the runs of the noise study (``evals`` is replaced by each of
            ``noise_evals``). noise_evals: evaluations per genome during evolution.
        reevals: evaluations per elite of the re-evaluation.
        ablation_evolution: one ablation run. ablation_runs: runs per condition.
    """

    name: str
    uncertainty_runs: int
    transition_runs: int
    transition_sample_s: float
    evolution: EvolutionBudget
    progression: tuple[int, ...]
    combined_runs: int
    noise_evolution: EvolutionBudget
    noise_evals: tuple[int, ...]
    reevals: tuple[int, ...]
    ablation_evolution: EvolutionBudget
    ablation_runs: int

    def as_dict(self) -> dict[str, Any]:
        """JSON-able dict."""
        return asdict(self)


BUDGETS: dict[str, Budget] = {
    "quick": Budget(
        name="quick", uncertainty_runs=30, transition_runs=30, transition_sample_s=10.0,
        evolution=EvolutionBudget(20, 20, 3, 2), progression=(0, 1, 3), combined_runs=2,
        noise_evolution=EvolutionBudget(12, 12, 1, 1), noise_evals=(1, 2, 3),
        reevals=(2, 4, 8),
        ablation_evolution=EvolutionBudget(10, 10, 1, 2), ablation_runs=2),
    "small": Budget(
        name="small", uncertainty_runs=200, transition_runs=100, transition_sample_s=10.0,
        evolution=EvolutionBudget(100, 100, 20, 5), progression=(0, 10, 20), combined_runs=2,
        noise_evolution=EvolutionBudget(50, 50, 10, 1), noise_evals=(1, 5, 10),
        reevals=(5, 10, 20),
        ablation_evolution=EvolutionBudget(50, 50, 5, 2), ablation_runs=2),
    "medium": Budget(
        name="medium", uncertainty_runs=1000, transition_runs=1000, transition_sample_s=10.0,
        evolution=EvolutionBudget(200, 200, 100, 5), progression=(0, 50, 100), combined_runs=3,
        noise_evolution=EvolutionBudget(200, 200, 50, 1), noise_evals=(1, 5, 10),
        reevals=(20, 50, 100),
        ablation_evolution=EvolutionBudget(100, 100, 20, 5), ablation_runs=3),
    "paper": Budget(
        name="paper", uncertainty_runs=1000, transition_runs=1000, transition_sample_s=10.0,
        evolution=EvolutionBudget(200, 200, 200, 5), progression=(1, 100, 200), combined_runs=8,
        noise_evolution=EvolutionBudget(200, 200, 200, 1), noise_evals=(1, 5, 10),
        reevals=(20, 50, 100),
        ablation_evolution=EvolutionBudget(200, 200, 200, 5), ablation_runs=8),
}


def get_budget(name: str) -> Budget:
    """The budget called ``name``; :class:`MfswarmError` naming the choices otherwise."""
    try:
        return BUDGETS[name]
    except KeyError:
        raise MfswarmError(f"--budget {name!r}: unknown; choose one of "
                           f"{', '.join(BUDGETS)}") from None
