"""Do a repertoire's single-flight predictions keep their promise?
``python bench/bench_predictions.py [--repertoire repertoires/default.npz] [--runs 200]``.

For every labelled primitive of the file, fly its genome ``--runs`` (default 200) fresh times in
the batch simulator and compare with the file's prediction block (issue 11's goal):

* **mean**: |prediction_mean - fresh mean| <= 0.03 per descriptor;
* **band**: the share of fresh single runs with q10 <= x <= q90, per descriptor, in 70-90 %
  (a q10-q90 band of one flight holds 80 % of flights when it is right).

A descriptor that takes few distinct values cannot meet the band goal as written: exploration
is a median visit count over a normaliser (in ``default`` a multiple of 1/9), so for a primitive
whose runs mostly score 0 or 1/9 both quantiles sit on those values and nearly every run is
"inside" the closed band. For such a descriptor the closed band holds at least about 80 % of
flights and the open band (q10 < x < q90, also reported) at most about 80 %; for a continuous
one both are 80 % when the prediction is right. The goal is judged on the closed band, as the
issue states it; ``distinct_fresh_values`` says how discrete each descriptor was.

Two further checks say what a discrete descriptor's band can and does promise:

* **quantiles calibrated** (``quantiles_ok``): the definition of a 10 % quantile, P(x < q10)
  <= 10 % <= P(x <= q10), and likewise for q90, holds for the fresh runs within two standard
  errors of both samples (the prediction's and the fresh runs'). For a continuous descriptor
  this is the 70-90 % band test again; for a lattice-valued one it is what "q10-q90" can mean.
  Four comparisons at two standard errors: a correct band fails one of them in about 9 % of
  primitive-descriptor pairs with 400 prediction simulations and 11 % with 100 (a Monte Carlo
  of normal samples, 20,000 trials, 200 fresh runs), so a few flags among 36 are expected.
* **band goal reachable** (``band_goal_reachable``): whether *any* interval [a, b] holds 70-90 %
  of the fresh runs. When no interval does (a primitive whose runs are 0 in 93 % of flights and
  1/9 in the rest), no band of any definition can meet the goal as written.

Also reported: the standard error of each mean difference (the prediction's 100 simulations
and the fresh ones are both samples: a difference of 0.03 is within noise for a descriptor
whose single-flight std is 0.2), and the *filed* (evolution) means against the same fresh
runs, which is what the ground station showed before predictions.

Random streams: the fresh runs of elite row ``i`` use seeds ``(2**62 + --seed, i, e)``, a
domain shared with neither evolution (generation seeds < 2**32) nor predictions (>= 2**63), so
they are independent of both. ``--predict`` computes the labelled elites' predictions in
memory when the file has none, in exactly the streams ``mfswarm repertoire predict --seed S``
uses for those rows (what the file would hold), so a file can be judged before it is written.

Prints a table and writes (atomically) ``bench/results/predictions.json``, one entry per
repertoire file checked (other entries are kept). Exit 2 if the file has no predictions and
``--predict`` is not given.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: Simulation seed of the fresh runs: CHECK_SEED_BASE + --seed (see the module docstring).
CHECK_SEED_BASE = 2**62
GOALS = {"mean_abs_diff_max": 0.03, "inside_band_min": 0.70, "inside_band_max": 0.90}
AXES = ("exploration", "network", "localization")


def _load(path: Path):  # noqa: ANN202
    from repertoires.repertoire import Repertoire

    return Repertoire.load(path)


def labelled_predictions(rep, rows: np.ndarray, evals: int, seed: int):  # noqa: ANN001, ANN201
    """The prediction block rows ``rows`` of ``rep`` would get from ``mfswarm repertoire predict
    --evals EVALS --seed SEED`` (same streams: seed 2**63 + SEED, stream index = row)."""
    from repertoires.predictions import simulation_seed, summarize_predictions
    from sim.evaluate import evaluate

    per = [evaluate(np.array(rep.elites.genome[r:r + 1]), rep.scenario, evals=evals,
                    seed=simulation_seed(seed), first_index=int(r)).per_eval for r in rows]
    return summarize_predictions(np.concatenate(per), seed)


def reachable_band(x: np.ndarray) -> list[float] | None:
    """The interval [a, b] (a, b among the values of ``x``) whose share of ``x`` is in the band
    goal's 70-90 % and nearest 80 %, as [a, b, share]; None when no interval's share is.

    x: (runs,) float64, one descriptor's fresh single runs. A continuous sample always has one;
    a lattice-valued one (exploration, multiples of 1/9) may not.
    """
    values, counts = np.unique(x, return_counts=True)
    cum = np.concatenate(([0], np.cumsum(counts))) / x.size
    best: list[float] | None = None
    for i in range(values.size):
        share = cum[i + 1:] - cum[i]  # [values[i], values[j]] for j >= i
        ok = np.flatnonzero((share >= GOALS["inside_band_min"] - 1e-12)
                            & (share <= GOALS["inside_band_max"] + 1e-12))
        if ok.size:
            j = ok[np.argmin(np.abs(share[ok] - 0.8))]
            if best is None or abs(share[j] - 0.8) < abs(best[2] - 0.8):
                best = [round(float(values[i]), 4), round(float(values[i + j]), 4),
                        round(float(share[j]), 4)]
    return best


def run(path: Path, *, runs: int = 200, seed: int = 0, predict: bool = False,
        predict_evals: int = 100, predict_seed: int = 0,
        result: Path | None = ROOT / "bench" / "results" / "predictions.json") -> dict:
    """Check the file and return (and write) its entry."""
    from sim.evaluate import evaluate

    rep = _load(path)
    e = rep.elites
    labels = rep.labels
    if not labels:
        raise SystemExit(f"{path}: no labelled primitives to check")
    rows = np.array([int(np.flatnonzero(e.index == rep.cell(c).index)[0])
                     for c in labels.values()])
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    source = "file"
    if rep.predictions is not None:
        p = rep.predictions.take(rows)
    elif predict:
        p = labelled_predictions(rep, rows, predict_evals, predict_seed)
        source = f"computed in memory (--predict: {predict_evals} sims, seed {predict_seed})"
    else:
        print(f"{path}: no predictions in the file; add them with 'mfswarm repertoire predict' "
              "or pass --predict", file=sys.stderr)
        raise SystemExit(2)
    out_rows = []
    for j, (name, cell) in enumerate(labels.items()):
        r = int(rows[j])
        ev = evaluate(np.array(e.genome[r:r + 1]), rep.scenario, evals=runs,
                      seed=CHECK_SEED_BASE + seed, first_index=r)
        x = ev.per_eval[0]  # (runs, 3)
        fresh = x.mean(axis=0)
        sd = x.std(axis=0, ddof=1)
        n_pred = int(p.evals[j])
        inside = ((x >= p.q10[j]) & (x <= p.q90[j])).mean(axis=0)
        strict = ((x > p.q10[j]) & (x < p.q90[j])).mean(axis=0)
        diff = np.abs(p.mean[j] - fresh)
        se = sd * np.sqrt(1.0 / n_pred + 1.0 / runs)
        tails = {"below_q10": (x < p.q10[j]).mean(axis=0),
                 "at_or_below_q10": (x <= p.q10[j]).mean(axis=0),
                 "above_q90": (x > p.q90[j]).mean(axis=0),
                 "at_or_above_q90": (x >= p.q90[j]).mean(axis=0)}
        tol = 2.0 * np.sqrt(0.1 * 0.9 * (1.0 / n_pred + 1.0 / runs))
        quantiles_ok = ((tails["below_q10"] <= 0.1 + tol)
                        & (tails["at_or_below_q10"] >= 0.1 - tol)
                        & (tails["above_q90"] <= 0.1 + tol)
                        & (tails["at_or_above_q90"] >= 0.1 - tol))
        out_rows.append({
            "label": name, "cell": list(cell), "flat_index": int(e.index[r]),
            "prediction_mean": p.mean[j].round(4).tolist(),
            "prediction_q10": p.q10[j].round(4).tolist(),
            "prediction_q90": p.q90[j].round(4).tolist(), "prediction_evals": n_pred,
            "fresh_mean": fresh.round(4).tolist(), "fresh_std": sd.round(4).tolist(),
            "abs_diff": diff.round(4).tolist(), "diff_standard_error": se.round(4).tolist(),
            "inside_band": inside.round(4).tolist(),
            "inside_band_strict": strict.round(4).tolist(),
            "distinct_fresh_values": [int(np.unique(x[:, k]).size) for k in range(3)],
            **{k: v.round(4).tolist() for k, v in tails.items()},
            "quantile_tolerance": round(float(tol), 4),
            "quantiles_ok": quantiles_ok.tolist(),
            "band_goal_reachable": [reachable_band(x[:, k]) for k in range(3)],
            "filed_mean": e.descriptor[r].round(4).tolist(),
            "filed_abs_diff": np.abs(e.descriptor[r] - fresh).round(4).tolist(),
            "mean_ok": (diff <= GOALS["mean_abs_diff_max"]).tolist(),
            "band_ok": ((inside >= GOALS["inside_band_min"])
                        & (inside <= GOALS["inside_band_max"])).tolist(),
        })
    wall = time.perf_counter() - t0
    mean_ok = np.array([r_["mean_ok"] for r_ in out_rows])
    band_ok = np.array([r_["band_ok"] for r_ in out_rows])
    diffs = np.array([r_["abs_diff"] for r_ in out_rows])
    filed = np.array([r_["filed_abs_diff"] for r_ in out_rows])
    inside = np.array([r_["inside_band"] for r_ in out_rows])
    strict = np.array([r_["inside_band_strict"] for r_ in out_rows])
    ses = np.array([r_["diff_standard_error"] for r_ in out_rows])
    entry = {
        "benchmark": "predictions",
        "repertoire": str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path),
        "repertoire_id": f"0x{rep.repertoire_id:06x}",
        "scenario": rep.scenario.name,
        "predictions": source,
        "fresh_runs": runs, "fresh_seed": f"2**62 + {seed}",
        "goals": GOALS,
        "labelled_primitives": len(out_rows),
        "goal_mean_met": bool(mean_ok.all()),
        "goal_band_met": bool(band_ok.all()),
        "primitives_meeting_mean_goal_on_all_axes": int(mean_ok.all(axis=1).sum()),
        "primitives_meeting_band_goal_on_all_axes": int(band_ok.all(axis=1).sum()),
        "mean_goal_met_per_axis": dict(zip(AXES, mean_ok.sum(axis=0).tolist(), strict=True)),
        "band_goal_met_per_axis": dict(zip(AXES, band_ok.sum(axis=0).tolist(), strict=True)),
        "mean_abs_diff_per_axis": dict(zip(AXES, diffs.mean(axis=0).round(4).tolist(),
                                           strict=True)),
        "max_abs_diff_per_axis": dict(zip(AXES, diffs.max(axis=0).round(4).tolist(),
                                          strict=True)),
        "diffs_beyond_2_standard_errors": int(np.sum(diffs > 2 * ses)),
        "filed_mean_abs_diff_per_axis": dict(zip(AXES, filed.mean(axis=0).round(4).tolist(),
                                                 strict=True)),
        "filed_max_abs_diff_per_axis": dict(zip(AXES, filed.max(axis=0).round(4).tolist(),
                                                strict=True)),
        "quantiles_ok_per_axis": dict(zip(AXES, np.array(
            [r_["quantiles_ok"] for r_ in out_rows]).sum(axis=0).tolist(), strict=True)),
        "band_goal_reachable_per_axis": dict(zip(AXES, np.array(
            [[b is not None for b in r_["band_goal_reachable"]] for r_ in out_rows]
        ).sum(axis=0).tolist(), strict=True)),
        "inside_band_mean": round(float(inside.mean()), 4),
        "inside_band_range": [round(float(inside.min()), 4), round(float(inside.max()), 4)],
        "inside_band_mean_per_axis": dict(zip(AXES, inside.mean(axis=0).round(4).tolist(),
                                              strict=True)),
        "inside_band_strict_mean_per_axis": dict(zip(
            AXES, strict.mean(axis=0).round(4).tolist(), strict=True)),
        "primitives": out_rows,
        "wall_s": round(wall, 2),
        "load_average_1min": [round(load0, 2), round(os.getloadavg()[0], 2)],
        "date": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    _print(entry)
    if result is not None:
        _write(result, entry)
    return entry


def _print(entry: dict) -> None:
    print(f"{entry['repertoire']} (id {entry['repertoire_id']}, {entry['scenario']}): "
          f"{entry['labelled_primitives']} labelled primitives, predictions "
          f"{entry['predictions']}, {entry['fresh_runs']} fresh runs each")
    print(f"{'label':<6} {'cell':<10} " + "  ".join(
        f"{a[:5]:>5}: pred fresh |d| (se)  in%" for a in AXES))
    for r in entry["primitives"]:
        cols = []
        for k in range(3):
            flag = ("" if r["mean_ok"][k] else "*") + ("" if r["band_ok"][k] else "#")
            cols.append(f"{r['prediction_mean'][k]:.3f} {r['fresh_mean'][k]:.3f} "
                        f"{r['abs_diff'][k]:.3f} ({r['diff_standard_error'][k]:.3f}) "
                        f"{100 * r['inside_band'][k]:3.0f}{flag:<2}")
        print(f"{r['label']:<6} {','.join(map(str, r['cell'])):<10} " + "  ".join(cols))
    print("(* |d| > 0.03; # share inside q10-q90 outside 70-90 %)")
    print("mean |prediction - fresh|:", entry["mean_abs_diff_per_axis"], "max",
          entry["max_abs_diff_per_axis"])
    print("mean |filed - fresh|:     ", entry["filed_mean_abs_diff_per_axis"], "max",
          entry["filed_max_abs_diff_per_axis"])
    print(f"inside q10-q90: mean {100 * entry['inside_band_mean']:.1f} %, range "
          f"{100 * entry['inside_band_range'][0]:.1f}-{100 * entry['inside_band_range'][1]:.1f}"
          " %; per axis", entry["inside_band_mean_per_axis"], "; open band (edges out)",
          entry["inside_band_strict_mean_per_axis"])
    print(f"goal |d| <= 0.03: {'met' if entry['goal_mean_met'] else 'NOT met'} "
          f"({entry['mean_goal_met_per_axis']} of {entry['labelled_primitives']}); "
          f"goal 70-90 % inside: {'met' if entry['goal_band_met'] else 'NOT met'} "
          f"({entry['band_goal_met_per_axis']}); differences beyond 2 standard errors: "
          f"{entry['diffs_beyond_2_standard_errors']} of {3 * entry['labelled_primitives']}")
    print(f"quantiles calibrated (P(x < q10) <= 10 % <= P(x <= q10), same for q90, within 2 "
          f"standard errors): {entry['quantiles_ok_per_axis']}; some interval holds 70-90 % "
          f"of the fresh runs: {entry['band_goal_reachable_per_axis']} of "
          f"{entry['labelled_primitives']}")


def _write(result: Path, entry: dict) -> None:
    from repertoires.repertoire import atomic_write
    from sim.bench import read_results

    data = read_results(result)
    data.setdefault("repertoires", {})[Path(entry["repertoire"]).name] = entry
    text = json.dumps(data, indent=2, sort_keys=True) + "\n"
    result.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(result, lambda f: f.write(text.encode()))
    print(f"written {result}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repertoire", default=str(ROOT / "repertoires" / "default.npz"),
                    help="repertoire file (default: the shipped default.npz)")
    ap.add_argument("--runs", type=int, default=200, help="fresh runs per primitive (200)")
    ap.add_argument("--seed", type=int, default=0, help="fresh-run seed S (streams 2**62 + S)")
    ap.add_argument("--predict", action="store_true",
                    help="compute the labelled elites' predictions if the file has none")
    ap.add_argument("--predict-evals", type=int, default=100)
    ap.add_argument("--predict-seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "predictions.json"))
    a = ap.parse_args(argv)
    run(Path(a.repertoire).resolve(), runs=a.runs, seed=a.seed, predict=a.predict,
        predict_evals=a.predict_evals, predict_seed=a.predict_seed, result=Path(a.out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
