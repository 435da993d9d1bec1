"""Does a faster batch-simulator kernel still simulate the same model? A statistical comparison
with the kernel of commit 3aeefc6 (before issue 13), both run in this one command:

* the published-repertoire check's simulations: every published elite (2742) x 5 evaluations
  under ``frontiers2020`` (docs/published_check.md), and
* the 16 boundary primitives of the published repertoire x 1000 single runs (the uncertainty
  study, docs/results.md section 3).

The kernels draw different random streams (the new one uses fewer draws), so their runs are
independent samples of the model; each gets its own seed as well, so no run of one shares a
start with a run of the other. Tests (scipy.stats), per descriptor:

* elites: the paired difference of the two kernels' 5-run means over the 2742 elites,
  mean / standard error (a z that is N(0, 1) if the model is unchanged), Hotelling's T^2 of the
  three descriptors together, and each kernel's summary figures against the published
  descriptors (bin recovery, mean absolute difference, correlation);
* primitives: Welch's t-test of the means, the Brown-Forsythe test of the spreads and the
  two-sample Kolmogorov-Smirnov test of the distributions, for each of 16 x 3 pairs; with 48
  tests about 2.4 come out below p = 0.05 by chance, so the figure to read is the count and the
  smallest p after Bonferroni's correction (x 48), plus Fisher's combination of all 48.

``python bench/kernel_fidelity.py`` writes bench/results/kernel_fidelity.json and prints a
summary; ``--elites N`` / ``--runs R`` shrink it for a quick look.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mfbase.errors import MfswarmError  # noqa: E402
from sim.bench import (  # noqa: E402
    BASELINE_COMMIT,
    REPO_ROOT,
    KernelWorker,
    baseline_tree,
    write_json_atomic,
)

NAMES = ("exploration", "network", "localization")


def _simulate(worker: KernelWorker, n: int, evals: int, seed: int, tmp: Path) -> np.ndarray:
    import numba

    path = tmp / f"out-{id(worker)}-{seed}.npy"
    worker.run(numba.config.NUMBA_NUM_THREADS, n, evals, seed, dump=path)
    return np.load(path)


def elites_check(old: np.ndarray, new: np.ndarray, pub: np.ndarray, cells_pub: np.ndarray,
                 archive) -> dict:  # noqa: ANN001
    """old, new: (N, evals, 3) both kernels' runs; pub: (N, 3) published descriptors and
    cells_pub (N, 3) their stored cells (as repertoires.published_check compares)."""
    mo, mn = old.mean(axis=1), new.mean(axis=1)
    d = mn - mo
    out: dict = {"elites": int(len(pub)), "evals": int(old.shape[1]), "per_descriptor": {}}
    for i, name in enumerate(NAMES):
        se = d[:, i].std(ddof=1) / np.sqrt(len(d))
        row = {"mean_old": float(mo[:, i].mean()), "mean_new": float(mn[:, i].mean()),
               "mean_difference": float(d[:, i].mean()), "standard_error": float(se),
               "z": float(d[:, i].mean() / se) if se > 0 else 0.0}
        for tag, m in (("old", mo), ("new", mn)):
            cells = archive.index_of(m)
            row[f"same_bin_{tag}"] = float(np.mean(cells[:, i] == cells_pub[:, i]))
            row[f"mean_abs_difference_to_published_{tag}"] = float(np.abs(m[:, i] - pub[:, i])
                                                                   .mean())
            row[f"correlation_with_published_{tag}"] = float(np.corrcoef(m[:, i], pub[:, i])[0, 1])
            row[f"std_of_one_simulation_{tag}"] = float((old if tag == "old" else new)[:, :, i]
                                                        .std(axis=1).mean())
        out["per_descriptor"][name] = row
    # the three descriptors together (they are correlated): Hotelling's T^2 of the paired
    # differences, F(3, N - 3) under "same model"
    from scipy import stats

    n, k = d.shape
    dm = d.mean(axis=0)
    t2 = float(n * dm @ np.linalg.solve(np.cov(d, rowvar=False), dm))
    f = t2 * (n - k) / (k * (n - 1))
    out["hotelling_t2"] = t2
    out["hotelling_p"] = float(stats.f.sf(f, k, n - k))
    return out


def primitives_check(old: np.ndarray, new: np.ndarray, labels: list[str]) -> dict:
    """old, new: (16, runs, 3) single runs of each primitive by each kernel."""
    from scipy import stats

    rows, p_mean, p_spread, p_ks = [], [], [], []
    for k, label in enumerate(labels):
        for i, name in enumerate(NAMES):
            a, b = old[k, :, i], new[k, :, i]
            t = stats.ttest_ind(b, a, equal_var=False)
            lev = stats.levene(b, a, center="median")
            ks = stats.ks_2samp(b, a)
            pm = float(t.pvalue) if np.isfinite(t.pvalue) else 1.0  # two constant samples
            pl = float(lev.pvalue) if np.isfinite(lev.pvalue) else 1.0
            rows.append({"label": label, "descriptor": name,
                         "mean_old": float(a.mean()), "mean_new": float(b.mean()),
                         "std_old": float(a.std()), "std_new": float(b.std()),
                         "p_mean": pm, "p_spread": pl, "p_distribution": float(ks.pvalue)})
            p_mean.append(pm)
            p_spread.append(pl)
            p_ks.append(float(ks.pvalue))
    m = len(rows)

    def summary(p: list[float]) -> dict:
        p_arr = np.asarray(p)
        return {"tests": m, "below_0.05": int((p_arr < 0.05).sum()),
                "expected_below_0.05_by_chance": 0.05 * m,
                "smallest_p": float(p_arr.min()),
                "smallest_p_bonferroni": float(min(1.0, p_arr.min() * m)),
                "fisher_combined_p": float(stats.combine_pvalues(np.clip(p_arr, 1e-300, 1.0))
                                           .pvalue)}

    return {"runs": int(old.shape[1]), "primitives": labels, "rows": rows,
            "means": summary(p_mean), "spreads": summary(p_spread),
            "distributions": summary(p_ks)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline", default=BASELINE_COMMIT)
    ap.add_argument("--elites", type=int, default=2742, help="published elites (all: 2742)")
    ap.add_argument("--runs", type=int, default=1000, help="runs per boundary primitive (1000)")
    ap.add_argument("--out", default="bench/results/kernel_fidelity.json")
    a = ap.parse_args(argv)
    from repertoires.analysis.primitives import select
    from repertoires.published import load_shipped

    try:
        base = baseline_tree(a.baseline)
    except MfswarmError as exc:
        print(f"kernel_fidelity: {exc}", file=sys.stderr)
        return 2
    rep = load_shipped()
    e = rep.elites
    sel = np.sort(np.random.default_rng(0).choice(len(e.index), min(a.elites, len(e.index)),
                                                  replace=False))
    g_el = np.asarray(e.genome[sel], dtype=np.float64)
    pub = np.asarray(e.descriptor[sel], dtype=np.float64)
    cells_pub = np.asarray(e.cells[sel])
    chosen = select(rep, None)
    labels = [lab for lab, _ in chosen]
    g_pr = np.stack([el.genome for _, el in chosen]).astype(np.float64)
    t0 = time.perf_counter()
    result: dict = {"baseline_commit": a.baseline, "scenario": rep.scenario.name,
                    # the new kernel gets the seeds of the documented commands (published_check
                    # seed 7, analyze uncertainty seed 0), so its figures are theirs
                    "seeds": {"elites": {"old": 8, "new": 7},
                              "primitives": {"old": 1, "new": 0}}}
    with tempfile.TemporaryDirectory(prefix="mfswarm-fidelity-") as td:
        tmp = Path(td)
        runs = {}
        for tag, genomes in (("elites", g_el), ("primitives", g_pr)):
            gfile = tmp / f"{tag}.npy"
            np.save(gfile, genomes)
            evals = 5 if tag == "elites" else a.runs
            seeds = result["seeds"][tag]
            for kernel, root, cache in (("old", base, base / ".numba_cache"),
                                        ("new", REPO_ROOT, None)):
                w = KernelWorker(root, cache, rep.scenario.name, gfile)
                try:
                    t = time.perf_counter()
                    runs[tag, kernel] = _simulate(w, len(genomes), evals, seeds[kernel], tmp)
                    result.setdefault("wall_s", {})[f"{tag}_{kernel}"] = time.perf_counter() - t
                finally:
                    w.close()
    result["elites"] = elites_check(runs["elites", "old"], runs["elites", "new"], pub,
                                    cells_pub, rep.scenario.archive)
    result["primitives"] = primitives_check(runs["primitives", "old"],
                                            runs["primitives", "new"], labels)
    result["total_wall_s"] = time.perf_counter() - t0
    result["date"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    write_json_atomic(Path(a.out), result)
    print(f"kernel fidelity vs {a.baseline} ({rep.scenario.name}):")
    print(f"  {len(pub)} published elites x 5: paired difference of 5-run means (new - old)")
    for name, r in result["elites"]["per_descriptor"].items():
        print(f"    {name:13s} {r['mean_difference']:+.4f} +- {r['standard_error']:.4f} "
              f"(z = {r['z']:+.2f}); same bin {r['same_bin_old']:.3f} -> {r['same_bin_new']:.3f}, "
              f"|diff| to published {r['mean_abs_difference_to_published_old']:.4f} -> "
              f"{r['mean_abs_difference_to_published_new']:.4f}")
    print(f"    all three together: Hotelling T^2 = {result['elites']['hotelling_t2']:.2f}, "
          f"p = {result['elites']['hotelling_p']:.3g}")
    pr = result["primitives"]
    print(f"  16 boundary primitives x {pr['runs']} runs, 48 (primitive, descriptor) pairs:")
    for key in ("means", "spreads", "distributions"):
        s = pr[key]
        print(f"    {key:13s} {s['below_0.05']:2d} of {s['tests']} below p = 0.05 (chance: "
              f"{s['expected_below_0.05_by_chance']:.1f}); smallest p {s['smallest_p']:.3g}, "
              f"x{s['tests']} = {s['smallest_p_bonferroni']:.3g}; Fisher combined p = "
              f"{s['fisher_combined_p']:.3g}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
