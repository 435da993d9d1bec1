"""``sim.evaluate``: behaviour descriptors and fitness of genomes by batch simulation."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mfbase.errors import MfswarmError
from mfbase.scenario import Scenario
from onboard.controller import enabled_mask, validate_genomes
from sim.descriptors import fitness as _fitness
from sim.kernel import kernel_params, simulate_batch


@dataclass(frozen=True)
class Evaluation:
    """Result of :func:`evaluate` for B genomes and ``evals`` simulations each.

    Attributes:
        descriptors: (B, 3) float64, mean over evaluations of (exploration, network,
            localization), each in [0, 1] (exploration is uncapped but in practice < 1).
        descriptor_std: (B, 3) float64, population std (ddof = 0) over evaluations.
        per_eval: (B, evals, 3) float64, every simulation's descriptors.
        fitness: (B,) float64, 2 / (1 + |k| + |t|).
        snapshots: (B, evals) int64, snapshots each simulation reached (fewer than the
            scenario's means the stall rule halted it).
        seed: the seed used.
    """

    descriptors: np.ndarray
    descriptor_std: np.ndarray
    per_eval: np.ndarray
    fitness: np.ndarray
    snapshots: np.ndarray
    seed: int


def _scenario(scenario: Scenario | str) -> Scenario:
    return scenario if isinstance(scenario, Scenario) else Scenario.load(scenario)


def evaluate(genomes: np.ndarray, scenario: Scenario | str = "default", evals: int = 5,
             seed: int = 0, disabled_inputs: tuple[int, ...] | list[int] = (), *,
             first_index: int = 0) -> Evaluation:
    """Simulate every genome ``evals`` times and return descriptors and fitness.

    Args:
        genomes: (B, 32) or (32,) float64, k1..k8, t1..t8, c1..c8, s1..s8.
        scenario: a :class:`Scenario` or a preset name / YAML path.
        evals: simulations per genome; evaluation e flies emitter case e mod (number of
            emitters), each from its own random stream.
        seed: any non-negative integer. Simulation (b, e) draws from stream (seed, b, e) only, so
            the result is bit-identical for any number of threads.
        disabled_inputs: controller inputs (0-based, 0-5 neighbours, 6 least-visited cell,
            7 emitter estimate) switched off, for the ablation study.
        first_index: stream index of ``genomes[0]``: genome b draws from stream
            (seed, first_index + b, e). Evaluating a batch in chunks with matching
            ``first_index`` gives exactly the whole batch's result (for worker pools, Dask).
    Returns:
        An :class:`Evaluation`. Descriptor means are accumulated in evaluation order and then
        divided by ``evals`` (MODEL 6.5).
    """
    scn = _scenario(scenario)
    try:
        g = validate_genomes(genomes)
        mask = enabled_mask(disabled_inputs)
    except ValueError as exc:
        raise MfswarmError(str(exc)) from None
    scn.check_genomes(g)
    if not isinstance(evals, int | np.integer) or evals < 1:
        raise MfswarmError(f"evals must be a positive integer, got {evals!r}")
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise MfswarmError(f"seed must be a non-negative integer, got {seed!r}")
    if not isinstance(first_index, int | np.integer) or first_index < 0:
        raise MfswarmError(f"first_index must be a non-negative integer, got {first_index!r}")
    P, ctrl = kernel_params(scn)
    emitters = np.asarray(scn.emitters, dtype=np.float64)
    B = g.shape[0]
    out = np.zeros((B, int(evals), 3))
    snaps = np.zeros((B, int(evals)), dtype=np.int64)
    if B:
        simulate_batch(g, int(evals), mask, emitters, np.uint64(int(seed) % 2**64),
                       np.uint64(int(first_index)), P, ctrl, out, snaps)
    mean, std = summarize_evals(out)
    return Evaluation(descriptors=mean, descriptor_std=std, per_eval=out,
                      fitness=_fitness(g) if B else np.zeros(0), snapshots=snaps, seed=int(seed))


def summarize_evals(per_eval: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-genome descriptor mean and std over evaluations, the one way mfswarm computes them.

    Args:
        per_eval: (B, evals, 3) float64, every simulation's descriptors.
    Returns:
        (mean (B, 3), std (B, 3)) float64: the mean accumulated in evaluation order and divided
        by ``evals`` (MODEL 6.5), the population std (ddof = 0). Because simulation (b, e) draws
        from stream (seed, b, e) whatever ``evals`` is, ``summarize_evals(per_eval[:, :R])`` of
        an ``evals = N`` run is bit-identical to an ``evals = R`` run, for R <= N.
    """
    x = np.ascontiguousarray(per_eval, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 3 or x.shape[1] < 1:
        raise ValueError(f"per_eval must be (B, evals >= 1, 3), got {x.shape}")
    total = np.zeros((x.shape[0], 3))
    for e in range(x.shape[1]):
        total += x[:, e, :]
    return total / x.shape[1], x.std(axis=1)
