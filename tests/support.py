"""Test support shared by the test modules (``tests/`` is on ``sys.path``): the repository
paths and the helpers several test modules use.

Every test that starts the simulator itself uses :class:`SimProcess` (the library's one
implementation, :mod:`sim.simprocess`, also used by ``bench/``; directly or through the
``sim_process`` fixture of ``tests/conftest.py``); flight tests go through
:mod:`sim.flighttest`. Fixtures live in ``tests/conftest.py``.
"""

from __future__ import annotations

from pathlib import Path

from sim.simprocess import PORT_BASES, SimProcess

__all__ = ["PORT_BASES", "PUBLISHED", "ROOT", "SimProcess"]

ROOT = Path(__file__).resolve().parents[1]
#: The shipped conversion of the published repertoire (``repertoires.published.SHIPPED_NPZ``).
PUBLISHED = ROOT / "repertoires" / "frontiers2020-published.npz"
