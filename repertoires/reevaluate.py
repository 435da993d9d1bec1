"""Re-evaluation of a repertoire with more simulations per elite (the paper's Table 1 procedure).

Every elite is simulated ``evals`` more times (fresh random streams: seed ``seed``, stream index
= the elite's row in the file), and re-filed by its new descriptor mean into a fresh archive of
the same scenario. An elite whose new mean falls in its old cell is *retained*; several elites
landing in one cell compete as in MAP-Elites (the fittest stays; on equal fitness the one with
the lower original flat index). The new repertoire stores, per elite, the new mean and std and
``n_evals = evals``; fitness depends on the genome alone, so it is unchanged, and the corrected
QD-score is the sum of fitness over the re-filed archive.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from repertoires.archive import ScenarioArchive
from repertoires.backends import Backend, evaluate_in_slices, make_backend
from repertoires.repertoire import Provenance, Repertoire
from sim.evaluate import summarize_evals


@dataclass(frozen=True)
class ReevaluationReport:
    """Outcome of :func:`reevaluate`.

    Attributes:
        elites_before: elites in the input. elites_after: elites in the re-filed repertoire.
        retained: input elites whose new mean lies in their old cell.
        retained_pct: 100 * retained / elites_before.
        qd_before: QD-score (sum of fitness) of the input.
        qd_after: corrected QD-score of the re-filed repertoire.
        evals: simulations per elite; seed: simulation seed.
        mean_shift: (3,) mean absolute change of the descriptor means.
    """

    elites_before: int
    elites_after: int
    retained: int
    retained_pct: float
    qd_before: float
    qd_after: float
    evals: int
    seed: int
    mean_shift: tuple[float, float, float]

    def as_dict(self) -> dict[str, Any]:
        """JSON-able dict."""
        return asdict(self)

    def text(self) -> str:
        """Human-readable summary lines."""
        return "\n".join([
            f"re-evaluated {self.elites_before} elites x {self.evals} simulations "
            f"(seed {self.seed})",
            f"retained:        {self.retained} of {self.elites_before} "
            f"({self.retained_pct:.1f} %) stay in their cell",
            f"elites after:    {self.elites_after} (re-filed by the new means)",
            f"QD-score:        {self.qd_before:.4f} -> {self.qd_after:.4f} (corrected)",
            "mean |shift|:    exploration {:.4f}, network {:.4f}, localization {:.4f}".format(
                *self.mean_shift),
        ])


def reevaluate(rep: Repertoire, evals: int, *, seed: int = 1, backend: Backend | None = None,
               dask: str | None = None, workers: int | None = None,
               progress: bool = False) -> tuple[Repertoire, ReevaluationReport]:
    """Re-simulate every elite of ``rep`` ``evals`` times and re-file it (module docstring).

    Args:
        rep: the repertoire (its scenario is used). evals: simulations per elite (>= 1).
        seed: simulation seed (elite ``i`` in flat-index order uses streams ``(seed, i, e)``).
        backend / dask / workers: where to simulate (:mod:`repertoires.backends`).
        progress: a progress line on stderr (the elites are simulated in 20 slices; the
            result is identical, each slice keeps its stream indices).
    Returns:
        (re-filed repertoire, report).
    """
    return reevaluate_many(rep, (evals,), seed=seed, backend=backend, dask=dask,
                           workers=workers, progress=progress)[0]


def reevaluate_many(rep: Repertoire, evals: Sequence[int], *, seed: int = 1,
                    backend: Backend | None = None, dask: str | None = None,
                    workers: int | None = None,
                    progress: bool = False) -> list[tuple[Repertoire, ReevaluationReport]]:
    """:func:`reevaluate` for several evaluation counts at the cost of the largest one.

    Simulation ``(elite i, evaluation e)`` draws from stream ``(seed, i, e)`` whatever the
    number of evaluations, so the first ``R`` of ``N`` simulations of an elite *are* its
    ``R``-simulation re-evaluation: each entry of the result is bit-identical to
    ``reevaluate(rep, R, seed=seed)`` (a test checks it). The Table 1 re-evaluations with
    20, 50 and 100 simulations thus cost 100 per elite instead of 170. (The three estimates
    share their first simulations, so they are not independent of each other; each one is
    exactly the re-evaluation it names.)

    Args:
        evals: the evaluation counts, each >= 1, e.g. ``(20, 50, 100)``.
        Other arguments as :func:`reevaluate`.
    Returns:
        One (re-filed repertoire, report) per entry of ``evals``, in that order.
    """
    from mfbase.errors import MfswarmError

    counts = list(evals)
    if not counts:
        raise MfswarmError("reevaluate: give at least one evaluation count")
    for R in counts:
        if not isinstance(R, int | np.integer) or isinstance(R, bool) or R < 1:
            raise MfswarmError(f"--evals must be a positive integer, got {R!r}")
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise MfswarmError(f"--seed must be a non-negative integer, got {seed!r}")
    n_max = int(max(counts))
    scn = rep.scenario
    own = backend is None
    if backend is None:
        backend = make_backend(scn, dask=dask, workers=workers)
    genomes = np.array(rep.elites.genome)
    n = len(rep)
    step = max(1, -(-n // 20)) if progress else max(n, 1)  # 20 slices for the progress line
    try:
        per_eval = evaluate_in_slices(backend, genomes, n_max, int(seed), slice_rows=step,
                                      progress="re-evaluating" if progress else None)
    finally:
        if own:
            backend.close()
    return [refile_by_simulations(rep, per_eval[:, :int(R)], int(seed)) for R in counts]


def refile_by_simulations(rep: Repertoire, per_eval: np.ndarray,
                          seed: int) -> tuple[Repertoire, ReevaluationReport]:
    """Re-file ``rep``'s elites by the mean of simulations already run: ``per_eval``
    ((n, evals, 3), rows in flat-index order, e.g.
    :func:`repertoires.predictions.predict_simulations`); ``seed`` is the simulation seed they
    were run with (recorded in the report and the provenance). :func:`reevaluate_many` is this
    after simulating."""
    per_eval = np.asarray(per_eval, dtype=np.float64)
    if per_eval.ndim != 3 or per_eval.shape[0] != len(rep) or per_eval.shape[2] != 3:
        raise ValueError(f"per_eval must be ({len(rep)}, evals, 3) for this repertoire, "
                         f"got {per_eval.shape}")
    evals = int(per_eval.shape[1])
    scn = rep.scenario
    e = rep.elites
    n = len(rep)
    mean, std = summarize_evals(per_eval)  # (0, 3) each for an empty repertoire
    new_cells = scn.archive.index_of(mean).reshape(-1, 3)
    new_flat = scn.archive.flat_index(new_cells).astype(np.int64)
    retained = int(np.sum(new_flat == e.index))
    archive = ScenarioArchive(scn)
    if n:
        archive.add(np.asarray(e.genome), np.asarray(e.fitness), mean,
                    descriptor_std=std, n_evals=np.full(n, evals, dtype=np.int64))
    d = archive.elites_sorted()
    p = rep.provenance
    extra = dict(p.extra)
    extra["reevaluation"] = {"evals": evals, "seed": seed,
                             "source_repertoire_id": rep.repertoire_id,
                             "retained": retained, "elites_before": n,
                             "training_evals": sorted({int(x) for x in e.n_evals})}
    prov = Provenance(seed=p.seed, budget=dict(p.budget), software_version=p.software_version,
                      source=(p.source + "; " if p.source else "")
                      + f"mfswarm reevaluate --evals {evals} --seed {seed}", extra=extra)
    new = Repertoire(scenario=scn, index=d["index"], genome=d["solution"],
                     descriptor_mean=d["measures"], descriptor_std=d["descriptor_std"],
                     fitness=d["objective"], n_evals=d["n_evals"], provenance=prov)
    shift = (tuple(float(x) for x in np.mean(np.abs(mean - e.descriptor), axis=0))
             if n else (0.0, 0.0, 0.0))
    report = ReevaluationReport(elites_before=n, elites_after=len(new), retained=retained,
                                retained_pct=100.0 * retained / n if n else 0.0,
                                qd_before=rep.qd_score, qd_after=new.qd_score, evals=evals,
                                seed=seed, mean_shift=shift)  # type: ignore[arg-type]
    return new, report
