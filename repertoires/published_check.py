"""Do published elites land where the paper put them? (issue 2's published-repertoire check)

Simulates a random sample of the published elites under ``frontiers2020`` with the same number
of evaluations the paper used (5) and compares the new descriptor means with the stored ones:
how many return to their published cell, the mean absolute difference per descriptor, the
correlation, and the mean shift per quintile of the published value (to tell selection bias,
which grows toward the edge of the filled region, from a systematic model error, which would
shift every quintile alike).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

NAMES = ("exploration", "network", "localization")


def check_published(n: int = 300, evals: int = 5, seed: int = 7, sample_seed: int = 0) -> dict:
    """Simulate ``n`` published elites (a seeded random sample) ``evals`` times each."""
    from repertoires.published import load_shipped

    return check_repertoire(load_shipped(), n=n, evals=evals, seed=seed, sample_seed=sample_seed)


def check_repertoire(rep, n: int = 300, evals: int = 5, seed: int = 7,  # noqa: ANN001
                     sample_seed: int = 0) -> dict:
    """Re-simulate ``n`` elites of any repertoire and compare with their stored descriptors.

    Applied to a repertoire mfswarm evolved itself (whose simulator is known to be this one),
    the same numbers measure MAP-Elites' selection bias alone: the yardstick for the published
    repertoire's shifts.
    """
    from sim import evaluate

    e = rep.elites
    scn = rep.scenario
    sel = np.sort(np.random.default_rng(sample_seed).choice(len(e.index), min(n, len(e.index)),
                                                            replace=False))
    t = time.perf_counter()
    ev = evaluate(np.asarray(e.genome[sel]), scn, evals=evals, seed=seed)
    wall = time.perf_counter() - t
    pub = np.asarray(e.descriptor[sel])
    cells = np.asarray(e.cells[sel])
    new_cells = scn.archive.index_of(ev.descriptors)
    diff = ev.descriptors - pub
    quint = {}
    for i, name in enumerate(NAMES):
        edges = np.quantile(pub[:, i], np.linspace(0, 1, 6))
        rows = []
        for a, b in zip(edges[:-1], edges[1:]):
            m = (pub[:, i] >= a) & (pub[:, i] <= b)
            rows.append({"published_range": [float(a), float(b)], "n": int(m.sum()),
                         "published_mean": float(pub[m, i].mean()),
                         "simulated_mean": float(ev.descriptors[m, i].mean()),
                         "shift": float(diff[m, i].mean())})
        quint[name] = rows
    return {
        "elites": int(len(sel)), "evals": evals, "seed": seed, "scenario": scn.name,
        "wall_s": wall,
        "back_in_published_cell": int((new_cells == cells).all(axis=1).sum()),
        "same_bin_per_descriptor": {n_: float((new_cells[:, i] == cells[:, i]).mean())
                                    for i, n_ in enumerate(NAMES)},
        "mean_abs_difference": {n_: float(np.abs(diff[:, i]).mean()) for i, n_ in enumerate(NAMES)},
        "mean_difference": {n_: float(diff[:, i].mean()) for i, n_ in enumerate(NAMES)},
        "correlation": {n_: float(np.corrcoef(ev.descriptors[:, i], pub[:, i])[0, 1])
                        for i, n_ in enumerate(NAMES)},
        "mean_std_of_one_simulation": {n_: float(ev.descriptor_std[:, i].mean())
                                       for i, n_ in enumerate(NAMES)},
        "halted_simulations": int((ev.snapshots < scn.time.n_snapshots).sum()),
        "shift_by_quintile": quint,
    }


def format_report(r: dict) -> str:
    lines = [f"{r['elites']} published elites x {r['evals']} simulations under {r['scenario']} "
             f"({r['wall_s']:.1f} s)",
             f"back in their published cell: {r['back_in_published_cell']} / {r['elites']}",
             "              same bin   mean |diff|   mean diff   corr   std of one run"]
    for n in NAMES:
        lines.append(f"{n:12s}  {r['same_bin_per_descriptor'][n]:7.1%}   "
                     f"{r['mean_abs_difference'][n]:9.4f}   {r['mean_difference'][n]:+9.4f}  "
                     f"{r['correlation'][n]:5.3f}   {r['mean_std_of_one_simulation'][n]:.4f}")
    lines.append("shift (simulated - published) by quintile of the published value:")
    for n in NAMES:
        lines.append(f"  {n:12s} " + "  ".join(f"{q['shift']:+.3f}" for q in
                                                r["shift_by_quintile"][n]))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elites", type=int, default=300)
    ap.add_argument("--evals", type=int, default=5)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--out", type=Path, default=Path("bench/results/published_check.json"))
    ap.add_argument("--repertoire", type=Path,
                    help="check this repertoire instead of the published one")
    a = ap.parse_args(argv)
    if a.repertoire:
        from repertoires.repertoire import Repertoire

        r = check_repertoire(Repertoire.load(a.repertoire), a.elites, a.evals, a.seed)
    else:
        r = check_published(a.elites, a.evals, a.seed)
    from sim.bench import write_json_atomic

    write_json_atomic(a.out, r)
    print(format_report(r))
    print(f"written {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
