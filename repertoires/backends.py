"""Where genomes are simulated: in this process, in local worker processes, or on Dask.

Every backend returns exactly what ``sim.evaluate`` returns for the whole batch: the batch is cut
into contiguous chunks and chunk ``[a, b)`` is evaluated with ``first_index = a``, so simulation
``(genome i, evaluation e)`` always draws from random stream ``(seed, i, e)`` wherever it runs,
and the per-genome statistics (mean over evaluations, std, fitness) are computed row by row.

* :class:`LocalBackend` (default): ``sim.evaluate`` in this process. The batch simulator already
  runs all simulations in parallel on every core (numba threads, ``NUMBA_NUM_THREADS`` to
  limit), so this *is* the local multi-core path, with no pickling or process start-up cost.
* :class:`ProcessBackend` (``--workers N``): N spawned worker processes, each with one numba
  thread. Useful when numba threading is unavailable or to keep the main process responsive.
* :class:`DaskBackend` (``--dask local`` or ``--dask tcp://HOST:PORT``): chunks become Dask
  tasks (``retries`` so a task on a worker that dies is rerun elsewhere); ``local`` starts a
  ``distributed.LocalCluster``. Each task runs one chunk with one numba thread, so run remote
  workers with one thread per core (``dask worker ADDRESS --nthreads 1 --nworkers auto``).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Protocol

import numpy as np

from mfbase.errors import MfswarmError
from sim import Scenario, evaluate


@dataclass(frozen=True)
class BatchResult:
    """Evaluation of B genomes.

    Attributes:
        descriptors: (B, 3) float64 mean over evaluations (exploration, network, localization).
        descriptor_std: (B, 3) float64 std over evaluations (ddof 0).
        fitness: (B,) float64.
        per_eval: (B, evals, 3) float64, every simulation's descriptors (what the re-evaluation
            needs to summarise several evaluation counts from one run).
    """

    descriptors: np.ndarray
    descriptor_std: np.ndarray
    fitness: np.ndarray
    per_eval: np.ndarray


class Backend(Protocol):
    """Evaluates batches; ``close()`` releases workers/clusters."""

    description: str

    def evaluate(self, genomes: np.ndarray, evals: int, seed: int,
                 first_index: int = 0) -> BatchResult: ...

    def close(self) -> None: ...


@lru_cache(maxsize=8)
def _scenario_from_text(yaml_text: str) -> Scenario:
    return Scenario.from_yaml(yaml_text)


def evaluate_chunk(genomes: np.ndarray, yaml_text: str, evals: int, seed: int,
                   first_index: int, threads: int | None = 1,
                   disabled_inputs: tuple[int, ...] = ()) -> tuple[np.ndarray, ...]:
    """Evaluate one chunk in a worker: returns (descriptors (b, 3), std (b, 3), fitness (b,),
    per_eval (b, evals, 3)).

    Args:
        genomes: (b, 32) float64, rows ``first_index .. first_index + b - 1`` of the batch.
        yaml_text: the scenario's YAML text (cheap to ship; parsed once per worker).
        threads: numba threads for this call (1 in pool and Dask workers), None = unchanged.
        disabled_inputs: controller inputs switched off (the ablation study).
    """
    if threads is not None:
        import numba

        numba.set_num_threads(max(1, min(int(threads), numba.config.NUMBA_NUM_THREADS)))
    ev = evaluate(_writable(genomes), _scenario_from_text(yaml_text), evals=int(evals),
                  seed=int(seed), first_index=int(first_index),
                  disabled_inputs=tuple(disabled_inputs))
    return ev.descriptors, ev.descriptor_std, ev.fitness, ev.per_eval


def chunk_bounds(n: int, chunks: int) -> list[tuple[int, int]]:
    """Split ``range(n)`` into at most ``chunks`` contiguous, nearly equal ``(start, stop)``."""
    chunks = max(1, min(int(chunks), n))
    if n == 0:
        return []
    edges = [round(i * n / chunks) for i in range(chunks + 1)]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]


def _writable(genomes: np.ndarray) -> np.ndarray:
    """A C-contiguous, writable float64 copy if needed: numba compiles a separate (slow to build)
    specialisation for read-only arrays such as ``Repertoire.elites.genome``."""
    g = np.asarray(genomes, dtype=np.float64)
    if not g.flags.writeable or not g.flags.c_contiguous:
        g = np.array(g, dtype=np.float64, order="C")
    return g


def _assemble(parts: list[tuple[np.ndarray, ...]], evals: int) -> BatchResult:
    if not parts:
        return BatchResult(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
                           np.zeros((0, int(evals), 3)))
    return BatchResult(*(np.concatenate([p[i] for p in parts]) for i in range(4)))


class LocalBackend:
    """``sim.evaluate`` in this process on all cores (numba threads)."""

    def __init__(self, scenario: Scenario, disabled_inputs: tuple[int, ...] = ()) -> None:
        import numba

        self._scn = scenario
        self.disabled_inputs = tuple(disabled_inputs)
        self.description = f"in-process, {numba.get_num_threads()} numba threads"

    def evaluate(self, genomes: np.ndarray, evals: int, seed: int,
                 first_index: int = 0) -> BatchResult:
        """Evaluate (B, 32) genomes; genome i uses streams (seed, first_index + i, e)."""
        ev = evaluate(_writable(genomes), self._scn, evals=int(evals), seed=int(seed),
                      first_index=int(first_index), disabled_inputs=self.disabled_inputs)
        return BatchResult(ev.descriptors, ev.descriptor_std, ev.fitness, ev.per_eval)

    def close(self) -> None:
        pass


def _pool_init() -> None:
    import signal

    import numba

    numba.set_num_threads(1)
    # Ctrl-C reaches the whole process group: only the main process handles it (it saves and
    # shuts the pool down); workers must not die half-way with a traceback.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class ProcessBackend:
    """N local worker processes (spawned), one numba thread each; chunks keyed by
    ``first_index``."""

    def __init__(self, scenario: Scenario, workers: int,
                 disabled_inputs: tuple[int, ...] = ()) -> None:
        import multiprocessing as mp

        if workers < 1:
            raise MfswarmError(f"--workers must be >= 1, got {workers}")
        self._text = scenario.yaml_text
        self.disabled_inputs = tuple(disabled_inputs)
        self._n = int(workers)
        self._pool = ProcessPoolExecutor(max_workers=self._n, mp_context=mp.get_context("spawn"),
                                         initializer=_pool_init)
        self.description = f"{self._n} local worker processes"

    def evaluate(self, genomes: np.ndarray, evals: int, seed: int,
                 first_index: int = 0) -> BatchResult:
        """As :meth:`LocalBackend.evaluate`, in the worker processes."""
        g = _writable(genomes)
        futs: list[Future] = [
            self._pool.submit(evaluate_chunk, g[a:b], self._text, evals, seed,
                              first_index + a, 1, self.disabled_inputs)
            for a, b in chunk_bounds(g.shape[0], 2 * self._n)]
        try:
            return _assemble([f.result() for f in futs], evals)
        except BaseException:
            for f in futs:
                f.cancel()
            raise

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskBackend:
    """Chunks as Dask tasks on an existing scheduler (``tcp://HOST:PORT``) or a LocalCluster
    (``local``). Tasks are pure functions of their inputs and have ``retries``, so a worker that
    dies mid-task only costs the rerun."""

    def __init__(self, scenario: Scenario, address: str, workers: int | None = None,
                 retries: int = 3, chunks_per_worker: int = 2,
                 disabled_inputs: tuple[int, ...] = ()) -> None:
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - dependency of mfswarm
            raise MfswarmError(f"--dask needs dask.distributed ({exc}); pip install "
                               "'dask[distributed]'") from None
        self._text = scenario.yaml_text
        self.disabled_inputs = tuple(disabled_inputs)
        self._retries = int(retries)
        self._cpw = int(chunks_per_worker)
        self._cluster: Any = None
        if address == "local":
            n = workers or os.cpu_count() or 1
            # no dashboard; the scheduler's HTTP server (health, metrics) goes on a free
            # loopback port instead of 8787, which a user's own Dask dashboard may hold
            self._cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                         dashboard_address=None,
                                         scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
            self._client = Client(self._cluster)
            where = f"Dask LocalCluster, {n} workers"
        else:
            try:
                self._client = Client(address, timeout=10)
            except (OSError, TimeoutError) as exc:
                raise MfswarmError(f"cannot reach the Dask scheduler at {address} ({exc}); "
                                   "start one with 'dask scheduler' and workers with 'dask "
                                   f"worker {address} --nthreads 1'") from None
            where = f"Dask scheduler {address}"
        self._scatter: dict[str, Any] = {}
        self.description = where

    @property
    def client(self) -> Any:
        """The ``distributed.Client``."""
        return self._client

    def _threads(self) -> int:
        info = self._client.scheduler_info()
        return max(1, sum(int(w.get("nthreads", 1)) for w in info.get("workers", {}).values()))

    def evaluate(self, genomes: np.ndarray, evals: int, seed: int,
                 first_index: int = 0) -> BatchResult:
        """As :meth:`LocalBackend.evaluate`, as Dask tasks (with retries)."""
        g = _writable(genomes)
        n_chunks = self._cpw * self._threads()
        futs = [self._client.submit(evaluate_chunk, g[a:b], self._text, int(evals), int(seed),
                                    int(first_index) + a, 1, self.disabled_inputs,
                                    pure=False, retries=self._retries)
                for a, b in chunk_bounds(g.shape[0], n_chunks)]
        try:
            parts = self._client.gather(futs)
        except BaseException:
            self._client.cancel(futs)
            raise
        return _assemble(list(parts), evals)

    def close(self) -> None:
        try:
            self._client.close()
        finally:
            if self._cluster is not None:
                self._cluster.close()


def make_backend(scenario: Scenario, *, dask: str | None = None, workers: int | None = None,
                 disabled_inputs: tuple[int, ...] = ()) -> Backend:
    """The backend for ``--dask`` / ``--workers`` (see the module docstring); every backend
    evaluates with ``disabled_inputs`` switched off."""
    if dask:
        return DaskBackend(scenario, dask, workers=workers, disabled_inputs=disabled_inputs)
    if workers:
        return ProcessBackend(scenario, workers, disabled_inputs=disabled_inputs)
    return LocalBackend(scenario, disabled_inputs=disabled_inputs)


def evaluate_in_slices(backend: Backend, genomes: np.ndarray, evals: int, seed: int, *,
                       slice_rows: int, start: int = 0, progress: str | None = None,
                       on_slice: Any = None) -> np.ndarray:
    """Every simulation's descriptors of ``genomes[start:]``, evaluated ``slice_rows`` genomes
    at a time (row i keeps stream ``(seed, i, e)``, so the result does not depend on the slicing).

    Args:
        genomes: (B, 32) float64. evals: simulations per genome. seed: simulation seed.
        slice_rows: genomes per backend call (>= 1).
        start: first row to simulate (rows before it were done earlier, e.g. a resumed run).
        progress: a verb for a progress line on stderr (``"re-evaluating"``), None for quiet.
        on_slice: ``on_slice(stop, per_eval)`` after each slice with the rows done so far,
            ``start..stop``, e.g. to checkpoint them.
    Returns:
        (B - start, evals, 3) float64.
    """
    import sys
    import time

    n = int(genomes.shape[0])
    step = max(1, int(slice_rows))
    parts: list[np.ndarray] = []
    t0 = time.perf_counter()
    try:
        for a in range(int(start), n, step):
            parts.append(backend.evaluate(genomes[a:a + step], int(evals), int(seed),
                                          first_index=a).per_eval)
            done = min(n, a + step)
            if on_slice is not None:
                on_slice(done, np.concatenate(parts))
            if progress:
                el = time.perf_counter() - t0
                rate = (done - start) * evals / el if el > 0 else 0.0
                eta = el * (n - done) / (done - start)
                sys.stderr.write(f"\r{progress}: {done}/{n} elites, {rate:.0f} sims/s, ETA "
                                 f"{eta:.0f} s   ")
                sys.stderr.flush()
    finally:
        if progress and n > start:
            sys.stderr.write("\n")
    return np.concatenate(parts) if parts else np.zeros((0, int(evals), 3))


def sims_per_second(n_sims: int, seconds: float) -> float:
    """Simulations per second (0 if no time elapsed)."""
    return n_sims / seconds if seconds > 0 and math.isfinite(seconds) else 0.0
