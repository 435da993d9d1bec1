"""Single-flight predictions: what one flight of each elite does, measured by fresh simulations.

An elite's stored descriptor is the mean of the few simulations evolution filed it by, and the
luckiest of many candidates for its cell; an operator flies it *once*. :func:`predict` simulates
every elite ``evals`` (default :data:`DEFAULT_EVALS` = 100) more times and keeps, per elite and
descriptor, the mean and the 10 % and 90 % quantiles of a single simulation's value
(:class:`repertoires.repertoire.Predictions`, the file's prediction block). About 80 % of single
flights land inside q10-q90.

Random streams (independent of evolution by construction): prediction seed ``S`` (in
[0, 2**63)) simulates elite row ``i`` (flat-index order, as in the file), evaluation ``e``, from
stream ``(PREDICTION_SEED_BASE + S, i, e)`` with ``PREDICTION_SEED_BASE = 2**63``. Evolution
simulates generation ``g`` with :func:`repertoires.evolve.generation_seed`, a 32-bit value
(< 2**32), and re-evaluation (``mfswarm reevaluate``) takes its seed from the command line;
every simulation seed >= 2**63 is reserved for predictions, so no prediction simulation repeats
a simulation of evolution (or of a re-evaluation with a seed < 2**63), whatever the seeds. The
quantiles are numpy's default (linear interpolation, Hyndman & Fan type 7); the mean is
:func:`sim.evaluate.summarize_evals`'s, the one way mfswarm averages simulations.

Because simulation ``(i, e)`` does not depend on how many simulations are run, the first ``R``
of an ``N``-simulation prediction are exactly an ``R``-simulation prediction, and a run cut into
slices (or resumed from a checkpoint) gives bit-identical results on any backend and core count.

Typical use (also what ``mfswarm repertoire predict`` and ``mfswarm evolve`` do)::

    rep = add_predictions(Repertoire.load("rep.npz"), evals=100, seed=0)
    rep = apply_auto_labels(rep)   # labels now follow the prediction means
    rep.save("rep.npz")
"""

from __future__ import annotations

import os
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from repertoires.backends import Backend, evaluate_in_slices, make_backend
from repertoires.repertoire import (
    PREDICTION_SEED_LIMIT,
    Predictions,
    Provenance,
    Repertoire,
    RepertoireError,
    atomic_write,
)
from sim.evaluate import summarize_evals

#: Simulation seed of prediction seed S: PREDICTION_SEED_BASE + S (module docstring).
PREDICTION_SEED_BASE = 2**63
#: Simulations per elite unless told otherwise (the issue's minimum for a prediction).
DEFAULT_EVALS = 100
#: The band's quantiles (fractions).
QUANTILES = (0.1, 0.9)
#: Elites per backend call (and per checkpoint): 64 x 100 simulations is ~10-30 s on 2 cores.
SLICE_ROWS = 64
_CKPT_TAG = "mfswarm-prediction-checkpoint"


def simulation_seed(seed: int) -> int:
    """The simulation seed of prediction seed ``seed`` (in [0, 2**63)): ``2**63 + seed``."""
    _check_seed(seed)
    return PREDICTION_SEED_BASE + int(seed)


def summarize_predictions(per_eval: np.ndarray, seed: int) -> Predictions:
    """The prediction block of simulations already run.

    Args:
        per_eval: (E, evals, 3) float64, every simulation's descriptors, rows in flat-index
            order (evals >= 1).
        seed: the prediction seed they were run with (recorded in the block).
    Returns:
        :class:`Predictions` with mean (E, 3), q10 / q90 (E, 3) and evals (E,) = ``evals``.
    """
    x = np.asarray(per_eval, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != 3 or x.shape[1] < 1:
        raise RepertoireError(f"per_eval must be (E, evals >= 1, 3), got {x.shape}")
    mean, _ = summarize_evals(x)
    if x.shape[0]:
        q10, q90 = np.quantile(x, QUANTILES, axis=1)
    else:
        q10 = q90 = np.zeros((0, 3))
    # the quantiles of equal values can differ from the value in the last bit; the block's
    # invariant q10 <= q90 must hold exactly
    q90 = np.maximum(q90, q10)
    return Predictions(mean=mean, q10=q10, q90=q90,
                       evals=np.full(x.shape[0], x.shape[1], dtype=np.int64), seed=int(seed))


def predict(rep: Repertoire, *, evals: int = DEFAULT_EVALS, seed: int = 0,
            backend: Backend | None = None, dask: str | None = None,
            workers: int | None = None, progress: bool = False,
            checkpoint: str | os.PathLike[str] | None = None,
            on_resume: Callable[[int], None] | None = None) -> Predictions:
    """Simulate every elite of ``rep`` ``evals`` times and summarise (module docstring).

    Args:
        rep: the repertoire; its scenario is flown.
        evals: simulations per elite (>= 1; use >= 100 for quantiles worth showing).
        seed: the prediction seed, in [0, 2**63).
        backend / dask / workers: where to simulate (:mod:`repertoires.backends`); a given
            ``backend`` is used and left open (``evolve`` passes its own).
        progress: a progress line on stderr.
        checkpoint: a file to keep the simulations done so far in (rewritten atomically after
            every :data:`SLICE_ROWS` elites and deleted at the end). If it exists and belongs to
            the same repertoire id, seed and evals, the run continues from it; the result is
            bit-identical to an uninterrupted run.
        on_resume: called with the number of elites taken from the checkpoint (if any).
    Returns:
        :class:`Predictions`, rows in flat-index order (as ``rep.elites``).
    Raises:
        RepertoireError / MfswarmError: invalid evals or seed, an unreadable checkpoint.
    """
    per_eval = predict_simulations(rep, evals=evals, seed=seed, backend=backend, dask=dask,
                                   workers=workers, progress=progress, checkpoint=checkpoint,
                                   on_resume=on_resume)
    return summarize_predictions(per_eval, int(seed))


def predict_simulations(rep: Repertoire, *, evals: int = DEFAULT_EVALS, seed: int = 0,
                        backend: Backend | None = None, dask: str | None = None,
                        workers: int | None = None, progress: bool = False,
                        checkpoint: str | os.PathLike[str] | None = None,
                        on_resume: Callable[[int], None] | None = None) -> np.ndarray:
    """The simulations behind :func:`predict` (same arguments), unsummarised: (E, evals, 3)
    float64, every prediction simulation's descriptors, rows in flat-index order.

    Their means are a re-evaluation with streams independent of evolution, so one set of
    simulations can give both an elite's prediction block
    (:func:`summarize_predictions`) and its re-filing
    (:func:`repertoires.reevaluate.refile_by_simulations`), e.g. ``bench/bench_noise.py``.
    """
    if not isinstance(evals, int | np.integer) or isinstance(evals, bool) or evals < 1:
        raise RepertoireError(f"--evals must be a positive integer, got {evals!r}")
    sim_seed = simulation_seed(seed)
    n = len(rep)
    genomes = np.array(rep.elites.genome)
    ckpt = Path(checkpoint) if checkpoint is not None else None
    done = np.zeros((0, int(evals), 3))
    if ckpt is not None and ckpt.exists():
        done = _read_checkpoint(ckpt, rep, int(evals), int(seed))
        if on_resume is not None:
            on_resume(int(done.shape[0]))

    def save(stop: int, new: np.ndarray) -> None:
        if ckpt is not None and stop < n:
            _write_checkpoint(ckpt, rep, int(evals), int(seed), np.concatenate([done, new]))

    own = backend is None
    if backend is None:
        backend = make_backend(rep.scenario, dask=dask, workers=workers)
    try:
        rest = evaluate_in_slices(backend, genomes, int(evals), sim_seed,
                                  slice_rows=SLICE_ROWS, start=int(done.shape[0]),
                                  progress="predicting" if progress else None, on_slice=save)
    finally:
        if own:
            backend.close()
    per_eval = np.concatenate([done, rest])
    if ckpt is not None:
        ckpt.unlink(missing_ok=True)
    return per_eval


def prediction_provenance(rep: Repertoire, evals: int, seed: int) -> Provenance:
    """``rep``'s provenance with ``extra["predictions"]`` recording how the block was made."""
    from repertoires.repertoire import software_version

    p = rep.provenance
    extra = dict(p.extra)
    extra["predictions"] = {
        "evals": int(evals), "seed": int(seed),
        "simulation_seed": f"2**63 + {int(seed)}", "quantiles": list(QUANTILES),
        "quantile_method": "numpy.quantile linear (Hyndman-Fan 7)",
        "streams": "(2**63 + seed, elite row in flat-index order, evaluation)",
        "software_version": software_version(),
        "date": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    return Provenance(seed=p.seed, budget=dict(p.budget), software_version=p.software_version,
                      date=p.date, source=p.source, extra=extra)


def add_predictions(rep: Repertoire, *, evals: int = DEFAULT_EVALS, seed: int = 0,
                    **kw: Any) -> Repertoire:
    """``rep`` with a prediction block (replacing any it had) and its provenance updated; the
    id and the labels do not change (relabel with :func:`repertoires.labels.apply_auto_labels`).
    Keyword arguments as :func:`predict`."""
    pred = predict(rep, evals=evals, seed=seed, **kw)
    return rep.with_predictions(pred, prediction_provenance(rep, evals, seed))


def checkpoint_path(out: str | os.PathLike[str]) -> Path:
    """Where ``mfswarm repertoire predict --out OUT`` keeps its checkpoint: ``.OUT.predicting``
    beside ``OUT``."""
    out = Path(out)
    return out.with_name(f".{out.name}.predicting.npz")


# ------------------------------------------------------------------------------------------


def _check_seed(seed: Any) -> None:
    if (not isinstance(seed, int | np.integer) or isinstance(seed, bool)
            or not 0 <= int(seed) < PREDICTION_SEED_LIMIT):
        raise RepertoireError(f"--seed must be an integer in [0, 2**63), got {seed!r}")


def _write_checkpoint(path: Path, rep: Repertoire, evals: int, seed: int,
                      per_eval: np.ndarray) -> None:
    members = {"format": np.array(_CKPT_TAG), "repertoire_id": np.array(rep.repertoire_id),
               "elites": np.array(len(rep)), "evals": np.array(evals), "seed": np.array(seed),
               "per_eval": per_eval}
    atomic_write(path, lambda f: np.savez(f, **members))


def _read_checkpoint(path: Path, rep: Repertoire, evals: int, seed: int) -> np.ndarray:
    """The (done, evals, 3) simulations of a checkpoint of this very run; (0, evals, 3) if the
    checkpoint is of another run (it is then overwritten)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["format"][()]) != _CKPT_TAG:
                raise ValueError("not a prediction checkpoint")
            same = (int(z["repertoire_id"]) == rep.repertoire_id and int(z["elites"]) == len(rep)
                    and int(z["evals"]) == evals and int(z["seed"]) == seed)
            per_eval = np.array(z["per_eval"], dtype=np.float64)
    except (OSError, ValueError, KeyError, EOFError) as exc:
        raise RepertoireError(f"prediction checkpoint {path}: cannot be read ({exc}); delete it "
                              "to start again") from None
    if not same:
        return np.zeros((0, evals, 3))
    if per_eval.ndim != 3 or per_eval.shape[1:] != (evals, 3) or per_eval.shape[0] > len(rep):
        raise RepertoireError(f"prediction checkpoint {path}: malformed (per_eval shape "
                              f"{per_eval.shape}); delete it to start again")
    return per_eval
