"""Thin wrappers over :func:`repertoires.evolve.evolve` for the analyses: staged runs (for the
progression figure), the ablation's ``disabled_inputs`` and combining repertoires."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mfbase.errors import MfswarmError
from repertoires.analysis.budgets import EvolutionBudget
from repertoires.analysis.io import write_json
from repertoires.evolve import evolve
from repertoires.repertoire import Repertoire, canonical_scenario
from sim import Scenario


def run_evolution(out: Path, scn: Scenario, eb: EvolutionBudget, *, seed: int,
                  evals: int | None = None, disabled_inputs: tuple[int, ...] = (),
                  stages: tuple[int, ...] = ()) -> tuple[Repertoire, dict[int, Repertoire]]:
    """Evolve into ``out`` (reusing the stages of an earlier call with the same settings, which
    are recorded in ``out/analysis-run.json``; other settings there are refused).

    Args:
        eb: sizes; ``evals`` overrides ``eb.evals``.
        disabled_inputs: controller inputs switched off (evolve's ``disabled_inputs``).
        stages: generations after which the repertoire is also kept (the run is evolved to
            each in turn and resumed; MAP-Elites resumes are exact, so the final repertoire is
            the uninterrupted run's). Generation 0 = the initial batch.
    Returns:
        (final repertoire, {stage generation: repertoire}).
    """
    kw: dict[str, object] = {}
    if disabled_inputs:
        kw["disabled_inputs"] = tuple(int(i) for i in disabled_inputs)
    ev = int(evals if evals is not None else eb.evals)
    G = eb.generations
    points = sorted({min(max(0, int(s)), G) for s in stages} | {G})
    kept: dict[int, Repertoire] = {}
    out.mkdir(parents=True, exist_ok=True)
    settings = {"scenario": canonical_scenario(scn.yaml_text), "init": eb.init,
                "batch": eb.batch, "evals": ev, "seed": int(seed),
                "disabled_inputs": list(kw.get("disabled_inputs", ()))}
    meta = out / "analysis-run.json"
    if meta.exists():
        old = json.loads(meta.read_text())
        if old != settings:
            diff = sorted(k for k in settings if old.get(k) != settings[k])
            raise MfswarmError(f"{out} holds an analysis run with other settings "
                               f"({', '.join(diff)}); choose another --out or delete it")
    else:
        write_json(meta, settings)
    for g in points:
        stage_file = out / f"repertoire-g{g}.npz"
        if stage_file.exists():
            kept[g] = Repertoire.load(stage_file)
            continue
        resume = (out / "checkpoint").exists()
        res = evolve(out, scn, init=eb.init, batch=eb.batch, generations=g, evals=ev,
                     seed=int(seed), resume=resume, progress=False, figure=False, **kw)
        res.repertoire.save(stage_file)
        kept[g] = res.repertoire
    return kept[G], kept


def combine(reps: list[Repertoire]) -> Repertoire:
    """Merge repertoires of one scenario as MAP-Elites would: per cell the fittest elite (ties:
    the earlier repertoire). Labels are dropped; descriptor std and n_evals are kept."""
    if not reps:
        raise MfswarmError("combine: no repertoires given")
    scn = reps[0].scenario
    best: dict[int, tuple[float, int, int]] = {}
    for r_i, rep in enumerate(reps):
        e = rep.elites
        for row in range(len(rep)):
            key = int(e.index[row])
            f = float(e.fitness[row])
            if key not in best or f > best[key][0]:
                best[key] = (f, r_i, row)
    picks = [best[k] for k in sorted(best)]

    def gather(name: str) -> np.ndarray:
        return np.stack([getattr(reps[r].elites, name)[row] for _, r, row in picks])

    std = gather("descriptor_std")
    return Repertoire.from_arrays(scenario=scn, genome=gather("genome"),
                                  descriptor_mean=gather("descriptor"),
                                  fitness=gather("fitness"), n_evals=gather("n_evals"),
                                  descriptor_std=None if np.all(np.isnan(std)) else std)
