"""Fixtures shared by the test modules (helpers and paths: ``tests/support.py``)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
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
