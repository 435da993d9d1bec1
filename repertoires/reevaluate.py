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

import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from repertoires.archive import ScenarioArchive
from repertoires.backends import Backend, BatchResult, make_backend
from repertoires.repertoire import Provenance, Repertoire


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
    from onboard.errors import MfswarmError

    if not isinstance(evals, int | np.integer) or evals < 1:
        raise MfswarmError(f"--evals must be a positive integer, got {evals!r}")
    if not isinstance(seed, int | np.integer) or seed < 0:
        raise MfswarmError(f"--seed must be a non-negative integer, got {seed!r}")
    scn = rep.scenario
    e = rep.elites
    own = backend is None
    if backend is None:
        backend = make_backend(scn, dask=dask, workers=workers)
    genomes = np.array(e.genome)
    parts = []
    n = len(rep)
    step = max(1, -(-n // 20)) if progress else max(n, 1)  # 20 slices for the progress line
    t0 = time.perf_counter()
    try:
        for a in range(0, n, step):
            parts.append(backend.evaluate(genomes[a:a + step], int(evals), int(seed),
                                          first_index=a))
            if progress:
                done = min(n, a + step)
                el = time.perf_counter() - t0
                sys.stderr.write(f"\rre-evaluating: {done}/{n} elites, "
                                 f"{done * evals / el:.0f} sims/s, ETA "
                                 f"{el * (n - done) / done:.0f} s   ")
                sys.stderr.flush()
    finally:
        if progress and n:
            sys.stderr.write("\n")
        if own:
            backend.close()
    res = BatchResult(*(np.concatenate([getattr(p, f) for p in parts]) if parts
                        else np.zeros((0, 3) if f != "fitness" else (0,))
                        for f in ("descriptors", "descriptor_std", "fitness")))
    new_cells = scn.archive.index_of(res.descriptors).reshape(-1, 3)
    new_flat = scn.archive.flat_index(new_cells).astype(np.int64)
    retained = int(np.sum(new_flat == e.index))
    archive = ScenarioArchive(scn)
    if n:
        archive.add(np.asarray(e.genome), np.asarray(e.fitness), res.descriptors,
                    descriptor_std=res.descriptor_std,
                    n_evals=np.full(n, int(evals), dtype=np.int64))
    d = archive.elites_sorted()
    p = rep.provenance
    extra = dict(p.extra)
    extra["reevaluation"] = {"evals": int(evals), "seed": int(seed),
                             "source_repertoire_id": rep.repertoire_id,
                             "retained": retained, "elites_before": n,
                             "training_evals": sorted({int(x) for x in e.n_evals})}
    prov = Provenance(seed=p.seed, budget=dict(p.budget), software_version=p.software_version,
                      source=(p.source + "; " if p.source else "")
                      + f"mfswarm reevaluate --evals {evals} --seed {seed}", extra=extra)
    new = Repertoire(scenario=scn, index=d["index"], genome=d["solution"],
                     descriptor_mean=d["measures"], descriptor_std=d["descriptor_std"],
                     fitness=d["objective"], n_evals=d["n_evals"], provenance=prov)
    shift = (tuple(float(x) for x in np.mean(np.abs(res.descriptors - e.descriptor), axis=0))
             if n else (0.0, 0.0, 0.0))
    report = ReevaluationReport(elites_before=n, elites_after=len(new), retained=retained,
                                retained_pct=100.0 * retained / n if n else 0.0,
                                qd_before=rep.qd_score, qd_after=new.qd_score, evals=int(evals),
                                seed=int(seed), mean_shift=shift)  # type: ignore[arg-type]
    return new, report
