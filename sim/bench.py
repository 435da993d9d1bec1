"""Benchmark of the batch simulator: simulations per second over all cores, and where the time
goes. Used by ``mfswarm bench sim`` and ``bench/bench_sim.py``; writes ``bench/results/sim.json``.

Breakdown method: the same batch is run with parts of the work removed through the scenario
vector (PDOA candidates cut to 1; predictions switched off), on one thread, and the network
descriptor is timed alone on the runs' own snapshot-like positions. Differences give the cost of
the PDOA search, of the rest of the localisation step (RSS, sample choice), and of the
descriptors; the remainder is dynamics, coverage and the controller.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from sim.descriptors import network_percent
from sim.kernel import P_PRED_CAND, P_PRED_EVERY, kernel_params, simulate_batch
from sim.scenario import Scenario


def _time_batch(genomes, evals, P, ctrl, emitters, repeats: int) -> float:
    mask = np.ones(8, dtype=np.bool_)
    out = np.zeros((genomes.shape[0], evals, 3))
    snaps = np.zeros((genomes.shape[0], evals), dtype=np.int64)
    simulate_batch(genomes[:1], 1, mask, emitters, np.uint64(1), np.uint64(0), P, ctrl,
                   out[:1, :1], snaps[:1, :1])
    best = np.inf
    for r in range(repeats):
        t = time.perf_counter()
        simulate_batch(genomes, evals, mask, emitters, np.uint64(1 + r), np.uint64(0), P, ctrl,
                       out, snaps)
        best = min(best, time.perf_counter() - t)
    return best


def run_bench(scenario: str = "default", genomes: int = 200, evals: int = 5, repeats: int = 3,
              seed: int = 0, out: str | Path | None = "bench/results/sim.json") -> dict:
    """Measure and return the figures (and write them to ``out`` unless None)."""
    scn = Scenario.load(scenario)
    P, ctrl = kernel_params(scn)
    emitters = np.asarray(scn.emitters, dtype=np.float64)
    lo, hi = scn.bounds_arrays()
    g = np.random.default_rng(seed).uniform(lo, hi, (genomes, 32))
    sims = genomes * evals
    threads = numba.config.NUMBA_NUM_THREADS
    t0 = time.perf_counter()
    numba.set_num_threads(threads)
    _time_batch(g[:2], 1, P, ctrl, emitters, 1)  # compile / load the cache
    compile_s = time.perf_counter() - t0
    wall = _time_batch(g, evals, P, ctrl, emitters, repeats)
    # single-thread breakdown on a quarter of the batch
    q = max(2, genomes // 4)
    numba.set_num_threads(1)
    n1 = q * evals
    full1 = _time_batch(g[:q], evals, P, ctrl, emitters, repeats) / n1
    P2 = P.copy()
    P2[P_PRED_CAND] = 1
    no_search = _time_batch(g[:q], evals, P2, ctrl, emitters, repeats) / n1
    P3 = P.copy()
    P3[P_PRED_EVERY] = 10**9
    no_pred = _time_batch(g[:q], evals, P3, ctrl, emitters, repeats) / n1
    numba.set_num_threads(threads)
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, scn.area.width_m, (400, scn.agents, 2))
    pos[200:] = 450 + rng.uniform(0, 300, (200, scn.agents, 2))  # half clustered (slow case)
    grouping = scn.descriptors.network_grouping == "ffi2020"
    poly = scn.descriptors.network_disc == "polygon64"
    network_percent(pos[0], scn.comm_radius_m, grouping, poly, scn.descriptors.network_pi)
    t = time.perf_counter()
    for p in pos:
        network_percent(p, scn.comm_radius_m, grouping, poly, scn.descriptors.network_pi)
    net_call = (time.perf_counter() - t) / len(pos)
    descriptors_ms = 2 * net_call * 1e3  # two snapshots per simulation
    breakdown = {
        "pdoa_search_ms": (full1 - no_search) * 1e3,
        "rss_and_sample_choice_ms": max(0.0, (no_search - no_pred) * 1e3),
        "network_descriptor_ms": descriptors_ms,
        "dynamics_coverage_controller_ms": max(0.0, no_pred * 1e3 - descriptors_ms),
    }
    result = {
        "benchmark": "sim",
        "scenario": scn.name,
        "simulations": sims,
        "threads": threads,
        "wall_s": wall,
        "simulations_per_s": sims / wall,
        "paper_budget_minutes": 201000 / (sims / wall) / 60,
        "single_thread_ms_per_simulation": full1 * 1e3,
        "breakdown_single_thread_ms_per_simulation": breakdown,
        "compile_or_cache_load_s": compile_s,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "numba": numba.__version__, "platform": platform.platform()},
        "load_average_1min": os.getloadavg()[0],
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    if out is not None:
        write_json_atomic(Path(out), result)
    return result


def write_json_atomic(path: Path, data: dict) -> None:
    """Write ``data`` as JSON to ``path`` via a temp file + rename."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=2)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def format_result(r: dict) -> str:
    b = r["breakdown_single_thread_ms_per_simulation"]
    lines = [
        f"batch simulator, scenario {r['scenario']}: {r['simulations']} simulations on "
        f"{r['threads']} threads in {r['wall_s']:.2f} s",
        f"  {r['simulations_per_s']:.0f} simulations/s  (paper budget of 201,000 simulations: "
        f"{r['paper_budget_minutes']:.1f} min)",
        f"  one thread: {r['single_thread_ms_per_simulation']:.2f} ms per simulation, of which",
    ]
    for k, v in b.items():
        lines.append(f"    {k.removesuffix('_ms').replace('_', ' '):34s} {v:6.2f} ms")
    lines.append(f"  load average during the run: {r['load_average_1min']:.2f}")
    return "\n".join(lines)
