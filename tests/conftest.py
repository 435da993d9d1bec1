"""Fixtures shared by the test modules (helpers and paths: ``tests/support.py``), and how the
suite is spread over pytest-xdist workers (``make test`` runs ``pytest -n 2 --dist loadgroup``).

On workers, three things are arranged here:

* numba's cache is filled before the workers start (``tests/warm_numba.py``), so that a cold
  cache is compiled once rather than once per worker;
* the tests of a module that share a module-scoped fixture of that module form one xdist
  group (one worker runs them, the fixture is built once); other tests are spread one by one;
* the longest modules are handed out first (xdist deals work in collection order: a long test
  dealt last would leave the other worker idle at the end).
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from support import PUBLISHED, SimProcess  # tests/ on sys.path

if TYPE_CHECKING:
    from repertoires.repertoire import Repertoire


@pytest.fixture(scope="module")
def published() -> Repertoire:
    """The shipped published repertoire, loaded once per module (a module may change its copy's
    labels; another module gets a fresh one)."""
    from repertoires.repertoire import Repertoire

    return Repertoire.load(PUBLISHED)


@pytest.fixture
def sim_process() -> Iterator[Callable[..., SimProcess]]:
    """``sim_process(*flags, vehicles=..., gcs_port=..., speed=..., stats=...)`` starts the
    simulator (:class:`support.SimProcess`) and returns it once it is ready; every simulator
    started so is stopped when the test ends."""
    started: list[SimProcess] = []

    def start(*args: str, **kw: object) -> SimProcess:
        sim = SimProcess(*args, **kw).start()  # type: ignore[arg-type]
        started.append(sim)
        return sim

    yield start
    for sim in reversed(started):
        sim.stop()


#: Test modules by their share of the suite's time, longest first (pytest --durations of the
#: whole suite at ccc3da9: the closed-loop flights ~22 %, the analyses ~13 %, the MAVLink
#: simulator's flights ~8 %...). Only the order of dealing depends on it: a module missing
#: here runs after these, in collection order.
LONGEST_FIRST = (
    "test_closed_loop.py", "test_analysis.py", "test_gcs_pilot.py", "test_evolve.py",
    "test_readme_tour.py", "test_ardupilot_flight.py", "test_gcs_layout.py",
    "test_ardupilot_clients.py", "test_gcs_e2e.py", "test_lockstep.py",
    "test_mavsim_pymavlink.py", "test_noise_strategies.py", "test_evolve_dask.py",
    "test_report.py", "test_gcs_snapshots.py", "test_fastmath.py", "test_ardupilot_gcs.py",
    "test_gcs_replay.py", "test_predictions.py", "test_mavsim_lockstep.py",
    "test_mavsim_radio.py", "test_mavsim_mavsdk.py", "test_mavsim.py",
)


#: Module-scoped fixtures that load a file and do no work: their tests are spread one by one.
SPREAD_FIXTURES = frozenset({
    "test_analysis.py:default_scn", "test_gcs_pilot.py:rep", "test_evolve.py:scn",
    "test_evolve.py:scn_path", "test_noise_strategies.py:scn",
})


def _on_workers(config: pytest.Config) -> bool:
    """True in the controller of an xdist run (``-n N``, N >= 1), where workers will start."""
    return (not hasattr(config, "workerinput")
            and bool(getattr(config.option, "numprocesses", None))
            and getattr(config.option, "dist", "no") != "no")


def pytest_configure(config: pytest.Config) -> None:
    """Before the xdist workers start: compile the batch simulator and the flight processes'
    numba functions side by side (a no-op load when the cache is warm)."""
    if not _on_workers(config):
        return
    script = Path(__file__).with_name("warm_numba.py")
    procs = [subprocess.Popen([sys.executable, str(script), part], env=os.environ.copy())
             for part in ("kernel", "flight")]
    if any(p.wait() != 0 for p in procs):
        raise pytest.UsageError(f"{script} failed: numba could not compile mfswarm's kernels")


def _module_groups(items: list[pytest.Item]) -> dict[str, str]:
    """Node id -> xdist group name, for the tests that use a module- or class-scoped fixture
    defined in their own module; tests linked through such fixtures (one uses A, another A and
    B, a third B) form one group. Fixtures that only load a file (this file's ``published``,
    :data:`SPREAD_FIXTURES`) do not group: building them once per worker costs little, and
    grouping would put several long tests in one worker's unit."""
    parent: dict[str, str] = {}

    def find(x: str) -> str:
        while parent.setdefault(x, x) != x:
            x = parent[x]
        return x

    uses: dict[str, list[str]] = {}
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        own = [f"{item.path.name}:{name}" for name, defs in info.name2fixturedefs.items()
               if defs and defs[-1].scope in ("module", "class")
               and Path(defs[-1].func.__code__.co_filename) == item.path
               and f"{item.path.name}:{name}" not in SPREAD_FIXTURES]
        if own:
            uses[item.nodeid] = own
            for f in own[1:]:
                parent[find(f)] = find(own[0])
    return {nodeid: find(own[0]) for nodeid, own in uses.items()}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """On xdist workers: longest modules first, and one group per shared module fixture."""
    if not (hasattr(config, "workerinput") or _on_workers(config)):
        return
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda it: rank.get(it.path.name, len(rank)))  # stable: order kept within
    groups = _module_groups(items)
    for item in items:
        if item.nodeid in groups:
            item.add_marker(pytest.mark.xdist_group(groups[item.nodeid]))
