"""Noise-robust evolution against the paper's plain method at one simulation budget:
``python bench/bench_noise.py [--budget paper] [--strategies plain,adaptive,...]``.

For each strategy of ``mfswarm evolve --noise`` (:mod:`repertoires.noise`) it evolves one
repertoire under ``default`` with the same number of simulations (the paper budget: 200 + 200 x
200 genomes x 5 evaluations = 201,000, every re-evaluation counted), re-files every elite by the
mean of ``--refile`` (100) fresh simulations and reports the paper's Table 1 figures:

* reproducibility = elites after re-filing / elites before (the paper: 724 / 1957 = 37.0 % for
  its 5-evaluation repertoire),
* the corrected QD-score and coverage (of the re-filed repertoire), beside the stored ones,
* retained (elites whose fresh mean stays in their cell), and
* wall time of the evolution and of the re-filing (seconds; the machine's 1-minute load average
  is sampled every 30 s of the evolution and recorded with its mean, and the commit each run
  was started on).

The fresh simulations are the elites' *prediction* simulations
(:func:`repertoires.predictions.predict_simulations`, prediction seed ``--refile-seed``, default 0:
streams ``(2**63 + seed, elite row, evaluation)``, independent of evolution by construction). They
are kept in the run's directory (``refile100_pred0.npz``, with the repertoire id), so the same 100
simulations per elite give both its re-filing here and, for the repertoire that is shipped, its
prediction block (``--ship OUT``: the run's repertoire with
:func:`~repertoires.predictions.summarize_predictions` of them and labels from the prediction
means, bit-identical to ``mfswarm repertoire predict --evals 100 --seed 0``); nothing is
simulated twice.

Runs live in ``--work`` (default ``bench/runs/noise``): a finished run and its re-filing are
reused, an interrupted one is resumed, so strategies can be run one at a time (``--strategies
adaptive``) and the table assembled afterwards. Results: ``bench/results/noise_strategies.json``
(written atomically; entries of strategies not run this time are kept).

A strategy is ``NAME`` or ``NAME:key=value,key=value`` (e.g. ``archive-sampling:depth=8``);
its label in the results is the spec text. The key ``emitter`` picks the variation operator
(``mfswarm evolve --emitter``: ``paper``, the default, or ``iso_line``; e.g.
``archive-sampling:emitter=iso_line,final_share=0.4``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: The paper's Table 1, 5-evaluation repertoire re-evaluated with 100 simulations.
PAPER = {"elites_before": 1957, "elites_after_100": 724, "reproducibility_pct": 37.0,
         "source": "Engebraaten et al. 2020, Table 1 (5-evaluation repertoire, 100 sims)"}
GOAL_PCT = 70.0
BUDGETS = {"small": (100, 100, 20, 5), "medium": (200, 200, 50, 5), "paper": (200, 200, 200, 5)}
DEFAULT_STRATEGIES = "plain,adaptive,deep-grid,archive-sampling"


def parse_spec(spec: str) -> tuple[str, dict[str, Any]]:
    """``NAME[:k=v,...]`` -> (name, params) with ints and floats parsed."""
    name, _, rest = spec.partition(":")
    params: dict[str, Any] = {}
    for part in filter(None, rest.split(",")):
        k, sep, v = part.partition("=")
        if not sep:
            raise SystemExit(f"bench_noise: bad strategy parameter {part!r} in {spec!r} "
                             "(expected key=value)")
        key = k.strip().replace("-", "_")
        if key == "emitter":  # the variation operator (mfswarm evolve --emitter), not a param
            params[key] = v.strip()
            continue
        try:
            params[key] = float(v) if "." in v else int(v)
        except ValueError:
            raise SystemExit(f"bench_noise: strategy parameter {part!r} in {spec!r} is not a "
                             "number") from None
    return name.strip(), params


def _label_dir(spec: str) -> str:
    return spec.replace(":", "__").replace(",", "_").replace("=", "-")


class LoadSampler:
    """The 1-minute load average every ``period`` seconds in a daemon thread (the machine is
    shared: the wall times mean little without it). ``summary()``: mean, min, max, samples."""

    def __init__(self, period: float = 30.0) -> None:
        import threading

        self._samples = [os.getloadavg()[0]]
        self._stop = threading.Event()
        self._period = period
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            self._samples.append(os.getloadavg()[0])

    def summary(self) -> dict[str, float]:
        self._stop.set()
        x = self._samples + [os.getloadavg()[0]]
        return {"mean": round(sum(x) / len(x), 2), "min": round(min(x), 2),
                "max": round(max(x), 2), "samples": len(x)}


def _git_commit() -> str:
    import subprocess

    try:
        out = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short=7", "HEAD"],
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "--",
                                "sim", "repertoires", "onboard"],
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return out + ("+dirty" if dirty else "")


def _write_json(path: Path, obj: Any) -> None:
    from repertoires.repertoire import atomic_write

    text = (json.dumps(obj, indent=2) + "\n").encode()
    atomic_write(path, lambda f: f.write(text))


def fresh_simulations(rep: Any, d: Path, refile: int, pred_seed: int,
                      progress: bool) -> tuple[np.ndarray, dict[str, Any]]:
    """The ``refile`` prediction simulations (seed ``pred_seed``) of every elite of ``rep``,
    (n, refile, 3), kept in ``d`` (reused if of the same repertoire id; resumed from a
    checkpoint if interrupted), and how long they took."""
    from repertoires.predictions import predict_simulations
    from repertoires.repertoire import atomic_write

    path = d / f"refile{refile}_pred{pred_seed}.npz"
    meta_path = d / f"refile{refile}_pred{pred_seed}.json"
    if path.exists() and meta_path.exists():
        meta = json.loads(meta_path.read_text())
        with np.load(path, allow_pickle=False) as z:
            if int(z["repertoire_id"]) == rep.repertoire_id:
                return np.array(z["per_eval"]), meta
    t0 = time.perf_counter()
    load = LoadSampler()
    per_eval = predict_simulations(rep, evals=refile, seed=pred_seed, progress=progress,
                                   checkpoint=d / f".refile{refile}_pred{pred_seed}.ckpt.npz")
    meta = {"repertoire_id": rep.repertoire_id, "evals": refile, "prediction_seed": pred_seed,
            "wall_s": round(time.perf_counter() - t0, 1), "load_average_1min": load.summary(),
            "commit": _git_commit()}
    members = {"repertoire_id": np.array(rep.repertoire_id), "per_eval": per_eval}
    atomic_write(path, lambda f: np.savez(f, **members))
    _write_json(meta_path, meta)
    return per_eval, meta


def split_half(rep: Any, per_eval: np.ndarray, seed: int) -> dict[str, Any]:
    """Table 1's ratio for a repertoire whose means were as good as half the fresh simulations:
    the elites re-filed by the mean of the first half of their fresh simulations, then those
    survivors re-filed by the (independent) second half. No simulation: a yardstick for what
    reproducibility the re-filing's own noise allows once the elites' means are no longer
    lucky draws (the issue's 70 % goal is judged against it in docs/results.md section 9)."""
    from repertoires.reevaluate import refile_by_simulations

    h = per_eval.shape[1] // 2
    if h < 1 or not len(rep):
        return {}
    first, _ = refile_by_simulations(rep, per_eval[:, :h], seed)
    row = {g.tobytes(): i for i, g in enumerate(np.asarray(rep.elites.genome))}
    rows = np.array([row[g.tobytes()] for g in np.asarray(first.elites.genome)], dtype=np.int64)
    second, _ = refile_by_simulations(first, per_eval[rows, h:], seed)
    return {"half_simulations": h, "elites_first_half": len(first),
            "elites_second_half": len(second),
            "reproducibility_pct": round(100 * len(second) / len(first), 2),
            # the QD-scores (sum of fitness) of the two filings: the second is what a
            # repertoire of the first half's survivors would keep under a fresh re-filing
            "qd_first_half": round(float(np.sum(first.elites.fitness)), 3),
            "qd_second_half": round(float(np.sum(second.elites.fitness)), 3)}


def run_one(spec: str, *, scenario: str, budget: tuple[int, int, int, int], seed: int,
            refile: int, refile_seed: int, work: Path, progress: bool) -> dict[str, Any]:
    """Evolve (or reuse / resume) one strategy's run and re-file it; the result entry."""
    from repertoires.evolve import CHECKPOINT, REPERTOIRE, SUMMARY, evolve
    from repertoires.predictions import simulation_seed
    from repertoires.reevaluate import refile_by_simulations
    from repertoires.repertoire import Repertoire

    noise, params = parse_spec(spec)
    emitter = params.pop("emitter", "paper")
    init, batch, generations, evals = budget
    d = work / _label_dir(spec)
    run_dir = d / "run"
    info_path = d / "evolve_info.json"
    if not (run_dir / REPERTOIRE).exists():
        info = json.loads(info_path.read_text()) if info_path.exists() else {}
        info.setdefault("commit", _git_commit())
        info.setdefault("loads", [])
        d.mkdir(parents=True, exist_ok=True)
        _write_json(info_path, info)
        kw = dict(init=init, batch=batch, generations=generations, evals=evals, seed=seed,
                  noise=noise, noise_params=params, emitter=emitter, progress=progress,
                  figure=True)
        load = LoadSampler()
        if (run_dir / CHECKPOINT).exists():
            info.setdefault("resumed_on", []).append(_git_commit())
            evolve(run_dir, resume=True, **kw)
        else:
            evolve(run_dir, scenario, **kw)
        info["loads"].append(load.summary())
        _write_json(info_path, info)
    info = json.loads(info_path.read_text()) if info_path.exists() else {}
    rep = Repertoire.load(run_dir / REPERTOIRE)
    summary = json.loads((run_dir / SUMMARY).read_text())
    per_eval, rf = fresh_simulations(rep, d, refile, refile_seed, progress)
    new_rep, report = refile_by_simulations(rep, per_eval, simulation_seed(refile_seed))
    r = report.as_dict()
    tot = summary["totals"]
    nev = rep.elites.n_evals
    loads = info.get("loads", [])
    return {
        "strategy": spec, "noise": noise, "emitter": emitter,
        "params": summary["config"].get("noise_params", {}),
        "commit": info.get("commit", "unknown (started before commits were recorded)"),
        "budget_simulations": summary.get("budget_simulations"),
        "simulations": tot["simulations"], "resimulations": tot.get("resimulations", 0),
        "genomes": tot["genomes"], "generations_run": summary.get("generations_run"),
        "evolve_wall_s": round(tot["wall_s"], 1), "evolve_eval_s": round(tot["eval_s"], 1),
        "evolve_load_average_1min": loads[-1] if len(loads) == 1 else loads,
        "elites_before": r["elites_before"], "qd_before": round(r["qd_before"], 3),
        "coverage_before_pct": round(100 * rep.coverage, 3),
        "elite_sims_median": float(sorted(nev.tolist())[len(nev) // 2]) if len(nev) else 0.0,
        "elite_sims_min_max": [int(nev.min()), int(nev.max())] if len(nev) else [0, 0],
        "refile_evals": refile, "refile_prediction_seed": refile_seed,
        "elites_after": r["elites_after"],
        "reproducibility_pct": round(100 * r["elites_after"] / r["elites_before"], 2)
        if r["elites_before"] else 0.0,
        "retained": r["retained"], "retained_pct": round(r["retained_pct"], 2),
        "qd_after": round(r["qd_after"], 3),
        "coverage_after_pct": round(100 * new_rep.coverage, 3),
        "mean_shift": [round(x, 4) for x in r["mean_shift"]],
        "split_half": split_half(rep, per_eval, simulation_seed(refile_seed)),
        "refile_wall_s": rf["wall_s"], "refile_load_average_1min": rf["load_average_1min"],
        "repertoire_id": rep.repertoire_id, "run_dir": str(run_dir),
    }


def ship(spec: str, *, work: Path, refile: int, refile_seed: int, out: Path) -> str:
    """Write strategy ``spec``'s run repertoire to ``out`` with the prediction block of its
    re-filing simulations (they must exist: run the strategy first) and automatic labels from
    the prediction means; returns a one-line summary."""
    from repertoires.evolve import REPERTOIRE
    from repertoires.labels import refresh_auto_labels
    from repertoires.predictions import prediction_provenance, summarize_predictions
    from repertoires.repertoire import Repertoire

    d = work / _label_dir(spec)
    path = d / f"refile{refile}_pred{refile_seed}.npz"
    if not path.exists() or not (d / "run" / REPERTOIRE).exists():
        raise SystemExit(f"bench_noise: --ship: {path} does not exist; run --strategies {spec} "
                         "first")
    rep = Repertoire.load(d / "run" / REPERTOIRE)
    with np.load(path, allow_pickle=False) as z:
        if int(z["repertoire_id"]) != rep.repertoire_id:
            raise SystemExit(f"bench_noise: --ship: {path} is of another repertoire; run "
                             f"--strategies {spec} again")
        per_eval = np.array(z["per_eval"])
    new = rep.with_predictions(summarize_predictions(per_eval, refile_seed),
                               prediction_provenance(rep, refile, refile_seed))
    new, moves = refresh_auto_labels(new)
    new.save(out)
    return (f"wrote {out}: {len(new)} elites of {spec}, id 0x{new.repertoire_id:06x}, "
            f"predictions {refile} x seed {refile_seed}, {len(new.labels)} labels "
            f"({len(moves)} moved by the prediction means)")


def format_table(rows: list[dict[str, Any]]) -> str:
    """The comparison as a markdown table."""
    head = ("| strategy | sims (re-eval) | elites before | QD before | elites after | "
            "reproducibility | corrected QD | coverage after | evolve wall |")
    out = [head, "|" + "---|" * 9]
    for r in rows:
        out.append(f"| {r['strategy']} | {r['simulations']:,} ({r['resimulations']:,}) | "
                   f"{r['elites_before']} | {r['qd_before']:.1f} | {r['elites_after']} | "
                   f"{r['reproducibility_pct']:.1f} % | {r['qd_after']:.1f} | "
                   f"{r['coverage_after_pct']:.2f} % | {r['evolve_wall_s'] / 60:.1f} min |")
    out.append(f"| paper (5 evals, Table 1) | 201,000 (0) | {PAPER['elites_before']} | | "
               f"{PAPER['elites_after_100']} | {PAPER['reproducibility_pct']} % | | | |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser(prog="bench_noise", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget", choices=sorted(BUDGETS), default="paper",
                    help="init, batch, generations, evals: small 100/100/20/5, medium "
                         "200/200/50/5, paper 200/200/200/5 (default)")
    ap.add_argument("--strategies", default=DEFAULT_STRATEGIES,
                    help="strategies separated by commas, each NAME or NAME:key=value,... "
                         f"(default {DEFAULT_STRATEGIES})")
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--seed", type=int, default=0, help="evolution seed (default 0)")
    ap.add_argument("--refile", type=int, default=100, help="fresh simulations per elite")
    ap.add_argument("--refile-seed", type=int, default=0,
                    help="prediction seed of the fresh simulations (default 0)")
    ap.add_argument("--work", default=str(ROOT / "bench" / "runs" / "noise"),
                    help="run directories (kept, reused, resumed)")
    ap.add_argument("--result", default=str(ROOT / "bench" / "results" / "noise_strategies.json"))
    ap.add_argument("--ship", metavar="OUT",
                    help="write the (single) strategy's repertoire to OUT with the prediction "
                         "block of its re-filing simulations and labels from their means")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    import numba

    from repertoires.repertoire import atomic_write
    from sim.bench import read_results

    specs = _split_specs(a.strategies)
    work = Path(a.work) / f"{a.scenario}-{a.budget}-seed{a.seed}"
    if a.ship:
        if len(specs) != 1:
            raise SystemExit("bench_noise: --ship takes exactly one strategy (--strategies NAME)")
        print(ship(specs[0], work=work, refile=a.refile, refile_seed=a.refile_seed,
                   out=Path(a.ship)))
        return 0
    rows = []
    for spec in specs:
        rows.append(run_one(spec, scenario=a.scenario, budget=BUDGETS[a.budget], seed=a.seed,
                            refile=a.refile, refile_seed=a.refile_seed, work=work,
                            progress=not a.quiet and sys.stderr.isatty()))
        if not a.quiet:
            print(format_table(rows[-1:]).splitlines()[-2], flush=True)
    result = Path(a.result)
    old = read_results(result)
    key = f"{a.scenario}/{a.budget}/seed{a.seed}/refile{a.refile}_pred{a.refile_seed}"
    runs = dict(old.get("runs", {}))
    entries = {r["strategy"]: r for r in runs.get(key, {}).get("strategies", [])}
    entries.update({r["strategy"]: r for r in rows})
    runs[key] = {"scenario": a.scenario, "budget": dict(zip(("init", "batch", "generations",
                                                               "evals"), BUDGETS[a.budget],
                                                              strict=True)),
                 "seed": a.seed, "refile_evals": a.refile,
                 "refile_prediction_seed": a.refile_seed,
                 "strategies": list(entries.values()),
                 "date": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
                 "load_average_1min": round(os.getloadavg()[0], 2),
                 "machine": {"cpus": os.cpu_count(), "numba_threads": numba.get_num_threads(),
                             "python": platform.python_version()}}
    out = {"benchmark": "noise_strategies", "paper": PAPER, "goal_reproducibility_pct": GOAL_PCT,
           "runs": runs}
    text = (json.dumps(out, indent=2) + "\n").encode()
    atomic_write(result, lambda f: f.write(text))
    if not a.quiet:
        print(format_table(list(entries.values())))
        print(f"written {result}")
    return 0


def _split_specs(text: str) -> list[str]:
    """Split ``a,b:x=1,y=2,c`` into specs: a comma followed by ``key=`` continues the previous
    strategy's parameters."""
    out: list[str] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        if out and "=" in part and ":" not in part and ":" in out[-1]:
            out[-1] += "," + part
        else:
            out.append(part)
    return out


if __name__ == "__main__":
    sys.exit(main())
