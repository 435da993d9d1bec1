"""MAP-Elites benchmark at the paper's budget: ``python bench/bench_evolve.py``.

Runs ``mfswarm evolve`` in-process under ``default`` with the full budget of Engebraaten et al.
(2020) — 200 initial genomes + 200 generations x 200 offspring, 5 evaluations each = 201,000
simulations — and prints and writes (atomically) ``bench/results/evolve.json``: wall time,
simulations/s, archive + emitter overhead (wall time outside ``evaluate``, % of total), peak RSS,
filled cells, coverage and QD-score, next to the paper's figures (about 2031 elites, 20.3 %
coverage per 5-evaluation run). Goals: <= 12 min on 2 cores, overhead <= 5 %, peak RSS < 2 GiB.

The shipped ``repertoires/default.npz`` is no longer this plain run: it is the best noise-robust
strategy's run at the same budget, with its prediction block (``bench/bench_noise.py --ship``).

The machine may be shared: the 1-minute load average before and after and this process's CPU
time are recorded so the figures can be judged.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import shutil
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: The paper's figures per 5-evaluation run (Engebraaten et al. 2020, section 3 / Table 1).
PAPER = {"elites": 2031, "coverage_pct": 20.3, "simulations": 201000,
         "cpu_hours": 2100, "note": "16 h on 132 threads per repertoire"}
GOALS = {"wall_min": 12.0, "overhead_pct": 5.0, "peak_rss_gib": 2.0}


def run(scenario: str = "default", *, init: int | None = None, batch: int | None = None,
        generations: int | None = None, evals: int | None = None, seed: int = 2020,
        emitter: str = "paper", out_dir: str | None = None, resume: bool = False,
        result: str | None = None, progress: bool | None = None) -> dict:
    """Run the benchmark and return (and write) the result dict."""
    import numba

    from repertoires.evolve import evolve

    load0 = os.getloadavg()[0]
    cpu0 = time.process_time()
    tmp = None
    if out_dir is None:
        tmp = tempfile.mkdtemp(prefix="mfswarm-bench-evolve-")
        out_dir = os.path.join(tmp, "run")
    t0 = time.perf_counter()
    res = evolve(out_dir, scenario, init=init, batch=batch, generations=generations,
                 evals=evals, seed=seed, emitter=emitter, resume=resume, progress=progress)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
    rep = res.repertoire
    rss_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    sims = res.totals.simulations
    overhead = res.totals.wall_s - res.totals.eval_s
    log = res.log
    curve = [{"generation": r["generation"], "filled": r["filled"],
              "qd_score": round(r["qd_score"], 4)} for r in log
             if r["generation"] % 20 == 0 or r is log[-1]]
    out = {
        "benchmark": "evolve",
        "scenario": res.config.scenario_name,
        "budget": {"init": res.config.init, "batch": res.config.batch,
                   "generations": res.config.generations, "evals": res.config.evals,
                   "seed": res.config.seed, "emitter": res.config.emitter,
                   "mutation": res.config.mutation},
        "simulations": sims,
        "wall_s": round(res.totals.wall_s, 2),
        "wall_min": round(res.totals.wall_s / 60, 3),
        "call_wall_s_incl_outputs": round(wall, 2),
        "eval_s": round(res.totals.eval_s, 2),
        "simulations_per_s": round(sims / res.totals.wall_s, 1),
        "simulations_per_s_evaluating": round(sims / res.totals.eval_s, 1),
        "overhead_s": round(overhead, 3),
        "overhead_pct": round(100 * overhead / res.totals.wall_s, 3),
        "setup_and_outputs_s": round(wall - res.session_wall_s, 3) if resume
        else round(wall - res.totals.wall_s, 3),
        "overhead_pct_incl_setup_and_outputs": round(100 * (wall - res.session_eval_s) / wall,
                                                     3),
        "peak_rss_mib": round(rss_kib / 1024, 1),
        "elites": len(rep),
        "coverage_pct": round(100 * rep.coverage, 3),
        "qd_score": round(rep.qd_score, 4),
        "max_fitness": round(float(rep.elites.fitness.max()), 5) if len(rep) else None,
        "repertoire_id": rep.repertoire_id,
        "curve": curve,
        "paper": PAPER,
        "goals": GOALS,
        "meets_goals": {
            "wall": res.totals.wall_s / 60 <= GOALS["wall_min"],
            "overhead": 100 * overhead / res.totals.wall_s <= GOALS["overhead_pct"],
            "memory": rss_kib / 2**20 < GOALS["peak_rss_gib"],
        },
        "machine": {"cpus": os.cpu_count(), "numba_threads": numba.get_num_threads(),
                    "python": platform.python_version(), "numba": numba.__version__,
                    "platform": platform.platform()},
        "load_average_1min_before": round(load0, 2),
        "load_average_1min_after": round(os.getloadavg()[0], 2),
        "process_cpu_s": round(cpu, 1),
        "cpu_share_of_machine_pct": round(100 * cpu / wall / (os.cpu_count() or 1), 1),
        "date": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    results = Path(result) if result else ROOT / "bench" / "results" / "evolve.json"
    results.parent.mkdir(parents=True, exist_ok=True)
    from repertoires.repertoire import atomic_write

    text = (json.dumps(out, indent=2) + "\n").encode()
    atomic_write(results, lambda f: f.write(text))
    png = Path(out_dir) / "repertoire.png"
    if png.exists():
        shutil.copyfile(png, results.with_name("evolve_repertoire.png"))
    if tmp:
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def format_result(r: dict) -> str:
    """The headline figures as text."""
    ok = r["meets_goals"]
    return "\n".join([
        f"evolve benchmark ({r['scenario']}, {r['simulations']} simulations, "
        f"{r['machine']['cpus']} CPUs, load {r['load_average_1min_before']} -> "
        f"{r['load_average_1min_after']})",
        f"  wall            {r['wall_min']:.2f} min ({r['simulations_per_s']:.0f} sims/s)   "
        f"goal <= {GOALS['wall_min']:.0f} min: {'yes' if ok['wall'] else 'NO'}",
        f"  overhead        {r['overhead_pct']:.2f} % ({r['overhead_s']:.1f} s outside "
        f"evaluate)   goal <= {GOALS['overhead_pct']:.0f} %: "
        f"{'yes' if ok['overhead'] else 'NO'}",
        f"  peak RSS        {r['peak_rss_mib']:.0f} MiB   goal < 2 GiB: "
        f"{'yes' if ok['memory'] else 'NO'}",
        f"  elites          {r['elites']} ({r['coverage_pct']:.1f} % coverage), QD-score "
        f"{r['qd_score']:.2f}   paper: ~{PAPER['elites']} ({PAPER['coverage_pct']} %)",
        f"  process CPU     {r['process_cpu_s']:.0f} s = {r['cpu_share_of_machine_pct']:.0f} % "
        "of the machine during the run",
    ])


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point (also ``mfswarm bench evolve [flags]``)."""
    ap = argparse.ArgumentParser(prog="bench_evolve", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="default")
    ap.add_argument("--init", type=int, default=None)
    ap.add_argument("--batch", type=int, default=None)
    ap.add_argument("--generations", type=int, default=None)
    ap.add_argument("--evals", type=int, default=None)
    ap.add_argument("--seed", type=int, default=2020)
    ap.add_argument("--emitter", default="paper")
    ap.add_argument("--out-dir", default=None,
                    help="run directory (default: a temporary one, removed afterwards)")
    ap.add_argument("--resume", action="store_true", help="continue the run in --out-dir")
    ap.add_argument("--result", default=None, help="default bench/results/evolve.json")
    a = ap.parse_args(argv)
    r = run(a.scenario, init=a.init, batch=a.batch, generations=a.generations, evals=a.evals,
            seed=a.seed, emitter=a.emitter, out_dir=a.out_dir, resume=a.resume,
            result=a.result)
    print(format_result(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
