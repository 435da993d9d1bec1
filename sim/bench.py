"""Benchmark of the batch simulator: simulations per second over all cores, where the time
goes, and the speed-up over the previous kernel measured side by side in the same run. Used by
``mfswarm bench sim`` and ``bench/bench_sim.py``; writes ``bench/results/sim.json``.

Side by side: the machine's speed varies 2.5-3x from day to day, so a speed-up is only meaningful
as a ratio to a baseline measured in the same run. The baseline kernel (commit
:data:`BASELINE_COMMIT`, the kernel before issue 13) is materialised with ``git archive`` into
``bench/.baseline/<commit>`` (git-ignored, compiled once into its own numba cache there), and
both kernels run in worker subprocesses (``PYTHONPATH`` = their tree) that take turns on the same
genomes, scenario and seeds: pair i runs old then new for even i, new then old for odd i, so
drift in the machine's load cancels. Reported: each kernel's median simulations/s (all threads)
and single-thread ms per simulation, the median of the per-pair ratios and their range.

Breakdown method (current kernel, in this process): the same batch is run with parts of the work
removed through the scenario vector (PDOA candidates cut to 1; predictions switched off), on one
thread, and the network descriptor is timed alone on the runs' own snapshot-like positions.
Differences give the cost of the PDOA search, of the rest of the localisation step (RSS, sample
choice), and of the descriptors; the remainder is dynamics, coverage and the controller.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numba
import numpy as np

from mfbase.atomic import write_json_atomic  # noqa: F401  (re-exported: bench scripts use it)
from mfbase.errors import MfswarmError
from mfbase.scenario import Scenario
from sim.descriptors import network_percent
from sim.kernel import P_PRED_CAND, P_PRED_EVERY, kernel_params, simulate_batch


def read_results(path: str | Path) -> dict:
    """The results JSON at ``path`` that a benchmark merges its new entry into; ``{}`` if there
    is none yet.

    A file that is not a JSON object (cut short by a full disk, edited by hand, another tool's)
    is not overwritten and not silently dropped: it is renamed to ``<name>.corrupt-<UTC time>``
    beside it, a warning on stderr names both, and ``{}`` is returned, so a new run never
    discards earlier figures. The one reader for every ``bench/`` script that keeps entries of
    earlier runs."""
    from datetime import UTC, datetime

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return {}
    except (OSError, UnicodeDecodeError) as exc:
        problem = f"cannot be read ({exc})"
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            problem = f"is not JSON ({exc})"
        else:
            if isinstance(data, dict):
                return data
            problem = f"holds a JSON {type(data).__name__}, not an object"
    kept = path.with_name(f"{path.name}.corrupt-{datetime.now(UTC):%Y%m%dT%H%M%S.%fZ}")
    try:
        os.replace(path, kept)
    except OSError as exc:
        raise MfswarmError(f"results file {path} {problem}, and it cannot be moved aside to "
                           f"{kept.name} ({exc.strerror}): move or delete it and run again"
                           ) from None
    print(f"warning: results file {path} {problem}: kept as {kept.name}, starting a new one",
          file=sys.stderr)
    return {}


#: The kernel before issue 13's speed-up: the baseline every speed-up is stated against.
BASELINE_COMMIT = "3aeefc6"
REPO_ROOT = Path(__file__).resolve().parents[1]
BASELINE_DIR = REPO_ROOT / "bench" / ".baseline"

# The worker runs inside either tree, so it uses only what both kernels have: Scenario.load
# (through the stable ``from sim import Scenario``: the schema module moved to mfbase after
# 3aeefc6), kernel_params and simulate_batch with the signature of 3aeefc6.
_WORKER = r"""
import json, sys, time
import numba, numpy as np
from sim import Scenario
from sim.kernel import kernel_params, simulate_batch
init = json.loads(sys.stdin.readline())
scn = Scenario.load(init["scenario"])
P, ctrl = kernel_params(scn)
emitters = np.asarray(scn.emitters, dtype=np.float64)
genomes = np.ascontiguousarray(np.load(init["genomes"]), dtype=np.float64)
mask = np.ones(8, dtype=np.bool_)
t = time.perf_counter()
out = np.zeros((2, 1, 3)); snaps = np.zeros((2, 1), dtype=np.int64)
simulate_batch(genomes[:2], 1, mask, emitters, np.uint64(0), np.uint64(0), P, ctrl, out, snaps)
print(json.dumps({"load_s": time.perf_counter() - t}), flush=True)
for line in sys.stdin:
    req = json.loads(line)
    numba.set_num_threads(req["threads"])
    g = genomes[:req["genomes"]]
    out = np.zeros((g.shape[0], req["evals"], 3))
    snaps = np.zeros((g.shape[0], req["evals"]), dtype=np.int64)
    t = time.perf_counter()
    simulate_batch(g, req["evals"], mask, emitters, np.uint64(req["seed"]), np.uint64(0), P,
                   ctrl, out, snaps)
    wall = time.perf_counter() - t
    if req.get("dump"):
        np.save(req["dump"], out)
    print(json.dumps({"wall_s": wall, "mean": out.mean(axis=(0, 1)).tolist()}), flush=True)
"""


class KernelWorker:
    """A kernel in a subprocess: ``PYTHONPATH`` and the working directory are its tree; it runs
    batches of the genomes in ``genomes_file`` ((B, 32) .npy) on request."""

    def __init__(self, root: Path, cache_dir: Path | None, scenario: str, genomes_file: Path):
        env = dict(os.environ, PYTHONPATH=str(root))
        if cache_dir is not None:
            env["NUMBA_CACHE_DIR"] = str(cache_dir)
        self.root = root
        self.proc = subprocess.Popen([sys.executable, "-c", _WORKER], cwd=root, env=env,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        self.load_s = self._ask({"scenario": scenario, "genomes": str(genomes_file)})["load_s"]

    def _ask(self, req: dict) -> dict:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps(req) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise MfswarmError(f"bench sim: the kernel worker for {self.root} died (exit code "
                               f"{self.proc.wait()}); run it by hand to see its error")
        return json.loads(line)

    def run(self, threads: int, genomes: int, evals: int, seed: int,
            dump: Path | None = None) -> dict:
        """One batch of the first ``genomes`` x ``evals`` simulations: {"wall_s": wall time [s],
        "mean": the batch's mean descriptors (3,)}; ``dump``: also save every simulation's
        descriptors there ((genomes, evals, 3) .npy)."""
        return self._ask({"threads": threads, "genomes": genomes, "evals": evals,
                          "seed": seed, "dump": str(dump) if dump else ""})

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def baseline_tree(commit: str = BASELINE_COMMIT, repo: Path = REPO_ROOT,
                  into: Path = BASELINE_DIR) -> Path:
    """The source tree of ``commit``, extracted once into ``into/<commit>`` with git archive.

    Raises MfswarmError naming what is missing (no git, not a git clone, commit not in it)."""
    if shutil.which("git") is None:
        raise MfswarmError(f"bench sim: git is not installed, so the baseline kernel (commit "
                           f"{commit}) cannot be extracted; install git, or pass --no-baseline "
                           "to measure the current kernel alone")
    res = subprocess.run(["git", "-C", str(repo), "rev-parse", "--verify", "--quiet",
                          f"{commit}^{{commit}}"], capture_output=True, text=True)
    if res.returncode != 0:
        why = "not a git clone" if not (repo / ".git").exists() else "a shallow clone?"
        raise MfswarmError(f"bench sim: commit {commit} (the baseline kernel) is not in {repo} "
                           f"({why}); run from a full git clone of mfswarm (git fetch "
                           "--unshallow), or pass --no-baseline to measure the current kernel "
                           "alone")
    full = res.stdout.strip()
    dest = into / full[:12]
    if (dest / ".complete").exists():
        return dest
    into.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=into, prefix=f".{full[:12]}."))
    try:
        with subprocess.Popen(["git", "-C", str(repo), "archive", "--format=tar", full],
                              stdout=subprocess.PIPE) as git:
            with tarfile.open(fileobj=git.stdout, mode="r|") as tar:
                if hasattr(tarfile, "data_filter"):  # Python >= 3.11.4
                    tar.extractall(tmp, filter="data")
                else:  # our own repository's archive
                    tar.extractall(tmp)  # noqa: S202
        if git.returncode != 0:
            raise MfswarmError(f"bench sim: git archive {full} failed (exit {git.returncode})")
        (tmp / ".complete").write_text(full + "\n")
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(tmp, dest)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return dest


def side_by_side(old_root: Path, new_root: Path, scenario: str, genomes: np.ndarray, evals: int,
                 pairs: int = 5, seed: int = 0, old_cache: Path | None = None,
                 new_cache: Path | None = None) -> dict:
    """Alternate the kernels of two source trees on the same batches; returns their medians and
    per-pair ratios (old time / new time: > 1 means the new kernel is faster).

    genomes: (B, 32) float64. All-thread pairs run B x evals simulations, single-thread pairs a
    quarter of the genomes."""
    threads = numba.config.NUMBA_NUM_THREADS
    q = max(1, genomes.shape[0] // 4)
    with tempfile.TemporaryDirectory(prefix="mfswarm-bench-") as td:
        gfile = Path(td) / "genomes.npy"
        np.save(gfile, genomes)
        old = KernelWorker(old_root, old_cache, scenario, gfile)
        try:
            new = KernelWorker(new_root, new_cache, scenario, gfile)
            try:
                rows: dict[str, dict[str, list[float]]] = {
                    "all": {"old": [], "new": []}, "one": {"old": [], "new": []}}
                means: dict[str, list[float]] = {}
                for i in range(pairs):
                    for key, th, b in (("all", threads, genomes.shape[0]), ("one", 1, q)):
                        order = (("old", old), ("new", new)) if i % 2 == 0 else \
                            (("new", new), ("old", old))
                        for name, w in order:
                            r = w.run(th, b, evals, seed + 1 + i)
                            rows[key][name].append(r["wall_s"])
                            if key == "all" and i == 0:
                                means[name] = r["mean"]
                load = {"old_s": old.load_s, "new_s": new.load_s}
            finally:
                new.close()
        finally:
            old.close()
    n_all = genomes.shape[0] * evals
    n_one = q * evals

    def summary(key: str, n: int) -> dict:
        o, nw = rows[key]["old"], rows[key]["new"]
        ratios = [a / b for a, b in zip(o, nw)]
        return {"simulations": n,
                "old_wall_s": o, "new_wall_s": nw,
                "old_simulations_per_s_median": n / statistics.median(o),
                "new_simulations_per_s_median": n / statistics.median(nw),
                "old_ms_per_simulation_median": statistics.median(o) / n * 1e3,
                "new_ms_per_simulation_median": statistics.median(nw) / n * 1e3,
                "ratio_per_pair": ratios, "ratio_median": statistics.median(ratios),
                "ratio_min": min(ratios), "ratio_max": max(ratios)}

    return {"pairs": pairs, "threads": threads, "all_threads": summary("all", n_all),
            "one_thread": summary("one", n_one), "compile_or_cache_load_s": load,
            "first_batch_mean_descriptors": means}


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
              seed: int = 0, out: str | Path | None = "bench/results/sim.json",
              baseline: str | None = BASELINE_COMMIT, pairs: int = 5) -> dict:
    """Measure and return the figures (and write them to ``out`` unless None).

    baseline: commit of the kernel to compare against side by side (None: the current kernel
    alone). Raises MfswarmError if it cannot be had (no git, not a clone with that commit)."""
    scn = Scenario.load(scenario)
    P, ctrl = kernel_params(scn)
    emitters = np.asarray(scn.emitters, dtype=np.float64)
    lo, hi = scn.bounds_arrays()
    g = np.random.default_rng(seed).uniform(lo, hi, (genomes, 32))
    sims = genomes * evals
    load_before = os.getloadavg()[0]
    sbs = None
    if baseline is not None:
        base = baseline_tree(baseline)
        sbs = side_by_side(base, REPO_ROOT, scenario, g, evals, pairs=pairs, seed=seed,
                           old_cache=base / ".numba_cache")
        sbs["baseline_commit"] = baseline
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
        "side_by_side": sbs,
        "compile_or_cache_load_s": compile_s,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                    "numba": numba.__version__, "platform": platform.platform(),
                    "cpu": _cpu_name()},
        "load_average_1min": os.getloadavg()[0],
        "load_average_1min_at_start": load_before,
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    if out is not None:
        write_json_atomic(Path(out), result)
    return result


def _cpu_name() -> str:
    """The CPU model and its SIMD extensions that matter here (Linux; '' elsewhere)."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return ""
    model = next((ln.split(":", 1)[1].strip() for ln in info.splitlines()
                  if ln.startswith("model name")), "")
    flags = next((ln.split(":", 1)[1].split() for ln in info.splitlines()
                  if ln.startswith("flags")), [])
    simd = [f for f in ("avx2", "fma", "avx512f") if f in flags]
    return f"{model} ({' '.join(simd)})" if model else ""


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
    s = r.get("side_by_side")
    if s:
        lines.append(f"  side by side with the kernel of {s['baseline_commit']} ({s['pairs']} "
                     "alternating pairs, medians):")
        for key, label in (("all_threads", f"{s['threads']} threads"), ("one_thread", "1 thread")):
            x = s[key]
            lines.append(
                f"    {label:10s} {x['old_simulations_per_s_median']:7.0f} -> "
                f"{x['new_simulations_per_s_median']:7.0f} simulations/s   ratio "
                f"{x['ratio_median']:.2f}x (pairs {x['ratio_min']:.2f}-{x['ratio_max']:.2f})")
    lines.append(f"  load average during the run: {r['load_average_1min_at_start']:.2f} at the "
                 f"start, {r['load_average_1min']:.2f} at the end")
    return "\n".join(lines)
