"""Scale-out backends give exactly the local result: worker processes, a Dask LocalCluster, and a
Dask worker killed mid-evaluation."""

from __future__ import annotations

import os
import signal
import threading
import time

import numpy as np
import pytest
from test_evolve import BUDGET, same_repertoire, small  # tests/ is on sys.path (rootdir)

from repertoires.backends import DaskBackend, LocalBackend, ProcessBackend, chunk_bounds
from repertoires.evolve import evolve
from sim import Scenario

pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def scn() -> Scenario:
    return small()


@pytest.fixture(scope="module")
def genomes(scn: Scenario) -> np.ndarray:
    lo, hi = scn.bounds_arrays()
    return lo + np.random.default_rng(4).random((30, 32)) * (hi - lo)


@pytest.fixture(scope="module")
def dask_backend(scn: Scenario):
    os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..",
                                                          ".numba_cache"))
    b = DaskBackend(scn, "local", workers=2)
    yield b
    b.close()


def _same(a, b) -> None:
    for f in ("descriptors", "descriptor_std", "fitness"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


def test_chunk_bounds() -> None:
    assert chunk_bounds(10, 3) == [(0, 3), (3, 7), (7, 10)]
    assert chunk_bounds(2, 8) == [(0, 1), (1, 2)]
    assert chunk_bounds(0, 4) == []


def test_process_backend_equals_local(scn: Scenario, genomes: np.ndarray) -> None:
    want = LocalBackend(scn).evaluate(genomes, 2, 11)
    b = ProcessBackend(scn, 2)
    try:
        _same(b.evaluate(genomes, 2, 11), want)
    finally:
        b.close()


def test_dask_local_cluster_run_equals_local(scn: Scenario, dask_backend: DaskBackend,
                                             tmp_path) -> None:
    local = evolve(tmp_path / "local", scn, progress=False, figure=False, **BUDGET)
    dask = evolve(tmp_path / "dask", scn, progress=False, figure=False, backend=dask_backend,
                  **BUDGET)
    same_repertoire(dask.repertoire, local.repertoire)


def test_dask_local_cluster_leaves_port_8787_alone(dask_backend: DaskBackend) -> None:
    """``--dask local`` starts no dashboard and puts the scheduler's HTTP server on a free
    loopback port: 8787 (Dask's default) belongs to the user's own Dask dashboard, and a second
    cluster on it only warned and moved."""
    services = dask_backend.client.scheduler_info()["services"]
    assert services.get("dashboard") not in (None, 8787), services


@pytest.mark.parametrize(("noise", "emitter"), [("adaptive", "paper"), ("deep-grid", "paper"),
                                               ("archive-sampling", "paper"),
                                               ("archive-sampling", "iso_line")])
def test_dask_robust_strategies_equal_local(scn: Scenario, dask_backend: DaskBackend,
                                            tmp_path, noise: str, emitter: str) -> None:
    """Every --noise strategy (several backend calls per generation, re-evaluations in their
    own stream rows) gives the local result on Dask, with either operator it breeds with."""
    b = dict(BUDGET, evals=5, emitter=emitter)
    local = evolve(tmp_path / "local", scn, noise=noise, progress=False, figure=False, **b)
    dask = evolve(tmp_path / "dask", scn, noise=noise, progress=False, figure=False,
                  backend=dask_backend, **b)
    same_repertoire(dask.repertoire, local.repertoire)
    assert dask.totals.simulations == local.totals.simulations == (20 + 20 * 3) * 5


def test_dask_worker_killed_midway(scn: Scenario, dask_backend: DaskBackend,
                                   genomes: np.ndarray) -> None:
    """kill -9 a worker process while it evaluates: its tasks are rerun, the result is exact."""
    want = LocalBackend(scn).evaluate(np.tile(genomes, (4, 1)), 3, 12)
    client = dask_backend.client
    pids = list(client.run(os.getpid).values())
    assert len(pids) == 2

    def killer() -> None:
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline:  # kill as soon as some task is processing
            if any(client.processing().values()):
                os.kill(pids[0], signal.SIGKILL)
                return
            time.sleep(0.005)

    t = threading.Thread(target=killer)
    t.start()
    got = dask_backend.evaluate(np.tile(genomes, (4, 1)), 3, 12)
    t.join()
    _same(got, want)
    assert pids[0] not in client.run(os.getpid).values()  # the worker really died
