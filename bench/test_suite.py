"""The test suite's wall time, in one process and on pytest-xdist workers, side by side:
``python bench/test_suite.py [--workers 2] [--repeat 1]``; or issue 12's figure itself,
``python bench/test_suite.py --fresh-clone 2``: that many runs of ``.ci/run`` (``make test``) on
fresh clones of the committed HEAD, each from nothing (venv, installs, a cold numba cache).

Issue 12's goal is "``make test`` on a fresh clone <= 6 minutes of tests on 2 cores". Each run
here is the pytest command of ``make test`` (``-n WORKERS --dist loadgroup``) or the same suite
in one process (``-n 0``, as ``make test`` ran it before), on a cold numba cache of its own (a
fresh ``NUMBA_CACHE_DIR``, as on a clean clone), one after the other (serial first, then
workers; ``--repeat`` pairs alternate). The machine may be shared: the 1-minute load averages
before and after each run are recorded, and the figure to quote is the ratio of a pair run
back to back, not an absolute time.

Prints each run and writes (atomically) ``bench/results/test_suite.json``: per run the wall
seconds, pytest's closing line, the load averages; the ratio serial / workers per pair; the
commit. A ``--fresh-clone`` run replaces only the file's ``fresh_clone`` entry (per run: the
whole ``.ci/run`` wall time, pytest's own "in N s" -- the tests, numba's compilation included --
and the load averages), so both measurements live side by side.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sim.bench import read_results, write_json_atomic  # noqa: E402

OUT = ROOT / "bench" / "results" / "test_suite.json"
SUMMARY = re.compile(r"^=*\s*(\d+ passed.*?) in ([\d.]+)s")


def _measure(label: str, cmd: list[str], cwd: Path, env: dict[str, str]) -> dict:
    """Run ``cmd`` once and return what both measurements record: wall seconds, exit code,
    pytest's closing line and its own seconds (``tests_s``), the load averages before and
    after; prints one line headed ``label``."""
    load0 = os.getloadavg()
    t0 = time.monotonic()
    res = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.monotonic() - t0
    load1 = os.getloadavg()
    closing = next((m for line in reversed(res.stdout.splitlines())
                    if (m := SUMMARY.search(line.strip(" ="))) is not None), None)
    row = {"wall_s": round(wall, 1), "exit": res.returncode,
           "pytest_line": closing.group(0).strip(" =") if closing else res.stdout[-300:],
           "tests_s": float(closing.group(2)) if closing else None,
           "load1_before": round(load0[0], 2), "load1_after": round(load1[0], 2),
           "load5_after": round(load1[1], 2)}
    print(f"{label}: {row['wall_s']} s wall, exit {res.returncode}, "
          f"load {row['load1_before']} -> {row['load1_after']}: {row['pytest_line']}",
          flush=True)
    return row


def run_suite(workers: int) -> dict:
    """One run of the suite with ``workers`` xdist workers (0: one process), cold cache."""
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-n", str(workers)]
    if workers:
        cmd += ["--dist", "loadgroup"]
    with tempfile.TemporaryDirectory(prefix="mfswarm-numba-") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        return {"workers": workers, "command": " ".join(["pytest", *cmd[3:]]),
                **_measure(f"workers={workers}", cmd, ROOT, env)}


def run_fresh_clone() -> dict:
    """One ``.ci/run`` on a fresh clone of the committed HEAD, in a temporary directory: what a
    new user or the CI gets (its own venv and installs, a cold numba cache)."""
    with tempfile.TemporaryDirectory(prefix="mfswarm-clone-") as tmp:
        clone = Path(tmp) / "mfswarm"
        subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True)
        env = {k: v for k, v in os.environ.items()
               if k not in ("VIRTUAL_ENV", "NUMBA_CACHE_DIR", "PYTHONPATH")}
        return {"command": ".ci/run (make test) on a fresh clone",
                **_measure("fresh clone (installs included)", [".ci/run"], clone, env)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2, help="xdist workers of the second run")
    ap.add_argument("--repeat", type=int, default=1, help="pairs (serial, workers) to run")
    ap.add_argument("--fresh-clone", type=int, default=0, metavar="N",
                    help="instead: N runs of .ci/run on fresh clones of HEAD")
    ap.add_argument("--out", type=Path, default=OUT)
    a = ap.parse_args(argv)
    if a.workers < 1 or a.repeat < 1 or a.fresh_clone < 0:
        print("--workers and --repeat must be >= 1, --fresh-clone >= 0", file=sys.stderr)
        return 2
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()
    started = datetime.now(UTC).isoformat(timespec="seconds")
    if a.fresh_clone:
        return fresh_clone_main(a, commit, started)
    pairs = []
    for i in range(a.repeat):
        order = (0, a.workers) if i % 2 == 0 else (a.workers, 0)
        rows = {w: run_suite(w) for w in order}
        pairs.append({"serial": rows[0], "xdist": rows[a.workers],
                      "ratio_serial_over_xdist": round(rows[0]["wall_s"]
                                                       / rows[a.workers]["wall_s"], 2)})
        print(f"pair {i + 1}: serial / {a.workers} workers = "
              f"{pairs[-1]['ratio_serial_over_xdist']}x", flush=True)
    data = {"what": "the test suite's wall time in one process and on pytest-xdist workers, "
                    "each on a cold numba cache, run back to back (bench/test_suite.py)",
            "commit": commit, "started_utc": started, "cores": os.cpu_count(),
            "pairs": pairs,
            "goal": "make test on a fresh clone <= 6 min of tests on 2 cores (issue 12)"}
    if "fresh_clone" in (old := read_results(a.out)):
        data["fresh_clone"] = old["fresh_clone"]
    write_json_atomic(a.out, data)
    print(f"wrote {a.out}")
    return 0 if all(p[k]["exit"] == 0 for p in pairs for k in ("serial", "xdist")) else 1


def fresh_clone_main(a: argparse.Namespace, commit: str, started: str) -> int:
    """``--fresh-clone N``: N fresh-clone CI runs one after the other; the JSON's other
    entries are kept."""
    runs = [run_fresh_clone() for _ in range(a.fresh_clone)]
    data = read_results(a.out)
    data["fresh_clone"] = {
        "what": "issue 12's figure: .ci/run (make test) on fresh clones of the commit, one "
                "after the other; tests_s is pytest's own time (numba's compilation included), "
                "wall_s the whole run (venv, pip installs, ruff, the tests)",
        "commit": commit, "started_utc": started, "cores": os.cpu_count(), "runs": runs,
        "goal": "<= 360 s of tests (issue 12)"}
    write_json_atomic(a.out, data)
    print(f"wrote {a.out}")
    return 0 if all(r["exit"] == 0 for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
