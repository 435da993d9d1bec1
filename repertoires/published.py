"""The published repertoire of Engebraaten et al. (2020), converted to an mfswarm repertoire.

Source: ``repertoires/data/ffi2020_repertoire.csv``, shipped in the repository with its
provenance and licence (``repertoires/data/README.md``): the 2742 elites of the authors'
``combined.chkpt`` (MODEL 12). Its cell columns ``i_expl, i_loc, i_net`` are the
original code's grid order (11 x 11 x 101); mfswarm's order is (exploration, network,
localization), so a CSV cell ``(a, b, c)`` is our cell ``(a, c, b)`` in the ``frontiers2020``
scenario's 11 x 101 x 11 grid. :func:`load_published` checks that the scenario's binning
reproduces every published cell from the stored descriptor means and that the fitness column is
2 / (1 + ||k|| + ||t||).

The converted copy ships as ``repertoires/frontiers2020-published.npz``; regenerate it with::

    python -m repertoires.published --out repertoires/frontiers2020-published.npz

It carries single-flight predictions (:mod:`repertoires.predictions`: 100 fresh simulations per
elite, prediction seed 0, under ``frontiers2020``) and the automatic boundary labels of
:mod:`repertoires.labels` with localization digits 4 and 7 (labels such as ``LLL``, ``HM7``),
chosen by rule from the prediction means: they are not the paper's 16 named controllers (whose
cells ``docs/reference/paper-numbers.md`` lists; name them with ``mfswarm repertoire label``).
The conversion is a function of the CSV and the prediction block: regenerating keeps the block of
the existing file (same genomes, same id) unless ``--predictions compute`` asks for it again
(2742 x 100 simulations).
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from mfbase.scenario import Scenario
from repertoires.repertoire import (
    DESCRIPTOR_NAMES,
    GENOME_COLUMNS,
    Predictions,
    Provenance,
    Repertoire,
    RepertoireError,
    check_descriptor_values,
    check_row_lengths,
)
from sim.descriptors import fitness

#: Environment variable that overrides the default CSV path.
ENV_CSV = "MFSWARM_PUBLISHED_CSV"
#: Default CSV path: the copy shipped in the package, ``repertoires/data/ffi2020_repertoire.csv``
#: (provenance and licence in ``repertoires/data/README.md``).
DEFAULT_CSV = Path(__file__).with_name("data") / "ffi2020_repertoire.csv"
#: The shipped conversion.
SHIPPED_NPZ = Path(__file__).with_name("frontiers2020-published.npz")
#: Number of elites in the published repertoire.
N_PUBLISHED = 2742
#: CSV header of the published file.
PUBLISHED_COLUMNS = ("i_expl", "i_loc", "i_net", "exploration", "network", "localization",
                     "fitness", *GENOME_COLUMNS)

PROVENANCE = Provenance(
    seed=None,
    budget={"runs": 8, "init": 200, "batch": 200, "generations": 200, "evals": 5,
            "genomes_per_run": 40200, "simulations_per_run": 201000},
    software_version="FFI-no/Paper-framework-for-multi-function-swarms @ 7f76d27 (Python 2.7)",
    date="2020",
    source=(
        "The repertoire published with Engebraaten, Moen, Yakimenko and Glette, 'A Framework for "
        "Automatic Behavior Generation in Multi-Function Swarms', Frontiers in Robotics and AI "
        "(2020): the 2742 elites of the authors' combined.chkpt (8 evolutionary runs combined), "
        "from the public repository FFI-no/Paper-framework-for-multi-function-swarms at commit "
        "7f76d27, extracted as plain numbers (ffi2020_repertoire.csv). Descriptor means over the "
        "5 training simulations per elite; their std was not stored (NaN). Cells converted from "
        "the original (i_expl, i_loc, i_net) order to (exploration, network, localization)."
    ),
    extra={"converted_by": "mfswarm repertoires.published", "csv": "ffi2020_repertoire.csv",
           "labels": "automatic boundary labels (repertoires.labels, digits 4 and 7) chosen from "
                     "the prediction means (from the stored means where a file has no "
                     "predictions), not the paper's own named controllers"},
)


def published_csv_path(csv_path: str | os.PathLike[str] | None = None) -> Path:
    """The CSV to read: ``csv_path``, else ``$MFSWARM_PUBLISHED_CSV``, else :data:`DEFAULT_CSV`.

    Raises:
        RepertoireError: the file does not exist.
    """
    p = Path(csv_path) if csv_path is not None else Path(os.environ.get(ENV_CSV) or DEFAULT_CSV)
    if not p.is_file():
        raise RepertoireError(
            f"published repertoire CSV {p}: no such file; mfswarm ships it as {DEFAULT_CSV} "
            f"(unset {ENV_CSV} to use it, or reinstall mfswarm); the converted copy "
            f"{SHIPPED_NPZ.name} ships too (repertoires.published.load_shipped())")
    return p


def read_published_csv(csv_path: str | os.PathLike[str] | None = None
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Parse the published CSV.

    Returns:
        ``(cells_orig (E, 3) int64 in the CSV's i_expl, i_loc, i_net order, descriptors (E, 3)
        float64 in our order exploration, network, localization, fitness (E,), genomes (E, 32))``,
        rows in file order.
    """
    p = published_csv_path(csv_path)
    with p.open(newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows or tuple(h.strip() for h in rows[0]) != PUBLISHED_COLUMNS:
        raise RepertoireError(f"published repertoire CSV {p}: unexpected header; expected "
                              f"{','.join(PUBLISHED_COLUMNS[:7])},k1..k8,t1..t8,c1..c8,s1..s8")
    body = [r for r in rows[1:] if r]
    where = f"published repertoire CSV {p}"
    if not body:
        raise RepertoireError(f"{where}: a header and no data rows (is the file truncated?)")
    check_row_lengths(body, len(PUBLISHED_COLUMNS), where)
    try:
        cells = np.array([[int(x) for x in r[:3]] for r in body], dtype=np.int64).reshape(-1, 3)
        num = np.array([[float(x) for x in r[3:]] for r in body], dtype=np.float64)
    except ValueError as exc:
        raise RepertoireError(f"published repertoire CSV {p}: bad number ({exc})") from None
    num = num.reshape(-1, len(PUBLISHED_COLUMNS) - 3)
    desc = num[:, 0:3]  # exploration, network, localization: already our order
    check_descriptor_values(desc, Scenario.load("frontiers2020"), where)
    return cells, desc, num[:, 3], num[:, 4:]


#: Localization digits labelled in the shipped conversion, as in the paper's names (LL4, HM7 ...).
LABEL_DIGITS = (4, 7)


def load_published(csv_path: str | os.PathLike[str] | None = None, *,
                   labels: bool = True, predictions: Predictions | None = None,
                   prediction_info: Mapping[str, Any] | None = None) -> Repertoire:
    """Convert the published CSV into a :class:`Repertoire` under ``frontiers2020``.

    Args:
        csv_path: the CSV (default: :func:`published_csv_path`).
        labels: add the automatic boundary labels (:func:`repertoires.labels.auto_labels`): the
            12 letter corners and the localization digits :data:`LABEL_DIGITS`, from the
            prediction means if ``predictions`` is given.
        predictions: a prediction block for these elites (rows in flat-index order, e.g. the
            shipped file's), and ``prediction_info`` its ``provenance.extra["predictions"]``.
    Raises:
        RepertoireError: missing file, bad content, or a cell/fitness that the frontiers2020
            scenario does not reproduce.
    """
    p = published_csv_path(csv_path)
    cells_orig, desc, fit, genomes = read_published_csv(p)
    scn = Scenario.load("frontiers2020")
    ours = cells_orig[:, [0, 2, 1]]
    recomputed = scn.archive.index_of(desc).reshape(-1, 3)
    bad = np.flatnonzero(np.any(recomputed != ours, axis=1))
    if bad.size:
        r = int(bad[0])
        raise RepertoireError(f"published repertoire CSV {p}: row {r + 1}: descriptors "
                              f"{desc[r].tolist()} bin to {recomputed[r].tolist()}, not the "
                              f"published cell {ours[r].tolist()} (ours order)")
    err = np.abs(fitness(genomes) - fit)
    if err.size and err.max() > 1e-12:
        r = int(np.argmax(err))
        raise RepertoireError(f"published repertoire CSV {p}: row {r + 1}: fitness {fit[r]!r} "
                              f"is not 2/(1+|k|+|t|) = {fitness(genomes[r:r + 1])[0]!r}")
    rep = Repertoire(scenario=scn, index=scn.archive.flat_index(ours).astype(np.int64),
                     genome=genomes, descriptor_mean=desc, fitness=fit,
                     n_evals=np.full(len(fit), 5, dtype=np.int64), descriptor_std=None,
                     provenance=PROVENANCE)
    if predictions is not None:
        extra = dict(PROVENANCE.extra)
        extra["predictions"] = dict(prediction_info or {})
        rep = rep.with_predictions(predictions, replace(PROVENANCE, extra=extra))
    if labels:
        from repertoires.labels import apply_auto_labels

        rep = apply_auto_labels(rep, LABEL_DIGITS)
    return rep


def load_shipped() -> Repertoire:
    """The shipped conversion ``repertoires/frontiers2020-published.npz`` (no CSV needed)."""
    return Repertoire.load(SHIPPED_NPZ)


def published_genomes(csv_path: str | os.PathLike[str] | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The published elites for ``mfswarm simulate --published CELL``.

    Args:
        csv_path: read this CSV; by default the shipped ``.npz`` (identical content, always
            available).
    Returns:
        ``(genomes (2742, 32) float64, descriptors (2742, 3) float64 in our order exploration,
        network, localization, cells (2742, 3) int64 in the CSV's original i_expl, i_loc, i_net
        order)``, rows in the CSV's order (sorted by the original cell).
    """
    if csv_path is not None:
        cells, desc, _, genomes = read_published_csv(csv_path)
        return genomes, desc, cells
    e = load_shipped().elites
    orig = np.asarray(e.cells)[:, [0, 2, 1]]
    order = np.lexsort((orig[:, 2], orig[:, 1], orig[:, 0]))
    return (np.array(e.genome[order]), np.array(e.descriptor[order]),
            np.ascontiguousarray(orig[order]))


def main(argv: list[str] | None = None) -> int:
    """``python -m repertoires.published --out FILE [--csv CSV]``: write the conversion."""
    ap = argparse.ArgumentParser(prog="python -m repertoires.published",
                                 description="Convert the published FFI 2020 repertoire CSV "
                                 "into an mfswarm repertoire file (with provenance and "
                                 "automatic labels).")
    ap.add_argument("--csv", default=None, help=f"input CSV (default ${ENV_CSV} or {DEFAULT_CSV})")
    ap.add_argument("--out", default=str(SHIPPED_NPZ), help="output .npz (default: the shipped "
                    "repertoires/frontiers2020-published.npz)")
    ap.add_argument("--predictions", choices=("keep", "compute", "none"), default="keep",
                    help="keep: the prediction block of the existing --out file, if it has the "
                    "same elites (default); compute: 100 fresh simulations per elite, seed 0 "
                    "(2742 x 100 simulations); none: no predictions")
    args = ap.parse_args(argv)
    try:
        rep = load_published(args.csv)
        if args.predictions == "keep" and Path(args.out).exists():
            old = Repertoire.load(args.out)
            if old.predictions is not None and old.repertoire_id == rep.repertoire_id:
                rep = load_published(args.csv, predictions=old.predictions,
                                     prediction_info=old.provenance.extra.get("predictions"))
        if args.predictions == "compute":
            from repertoires.labels import refresh_auto_labels
            from repertoires.predictions import add_predictions, checkpoint_path

            # resumable: run the same command again after an interruption
            rep, _ = refresh_auto_labels(add_predictions(
                rep, evals=100, seed=0, progress=sys.stderr.isatty(),
                checkpoint=checkpoint_path(args.out)), LABEL_DIGITS)
        rep.save(args.out)
    except RepertoireError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: {rep!r}; {len(rep.labels)} labels, "
          f"descriptors {', '.join(DESCRIPTOR_NAMES)}")
    if rep.predictions is None:
        print("no predictions: add them with --predictions compute (or 'mfswarm repertoire "
              "predict --relabel')")
    return 0


if __name__ == "__main__":
    sys.exit(main())
