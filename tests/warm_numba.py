"""Fill numba's cache before the test workers start: ``python tests/warm_numba.py kernel|flight``.

``tests/conftest.py`` runs both parts side by side (one per core) when the suite runs on
pytest-xdist workers. Without it, on a cold cache (a fresh clone, or after an edit of the
numerical sources) each worker that reaches the batch simulator first compiles it itself, and
so does every simulator or onboard-node process started before the first compile was cached:
the same minute or so of compilation (on 2 cores at load) done two or three times over.

* ``kernel``: the batch simulator (``sim.kernel.simulate_batch`` and what it calls), through
  :func:`sim.evaluate` on one published genome, one simulation.
* ``flight``: what a flight's processes compile: the onboard node's functions
  (:func:`onboard.node.warm_up`) and the MAVLink simulator's point-mass step, with the
  arguments their own warm-ups pass.

The cache directory is numba's own (``NUMBA_CACHE_DIR``, as ``make test`` sets it).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("kernel", "flight")


def kernel() -> None:
    """Compile the batch simulator: one simulation of a published genome."""
    from repertoires.repertoire import Repertoire
    from sim import evaluate

    rep = Repertoire.load(ROOT / "repertoires" / "frontiers2020-published.npz")
    evaluate(rep["HHH"].genome, rep.scenario, evals=1, seed=0)


def flight() -> None:
    """Compile the onboard node's and the MAVLink simulator's numba functions."""
    import numpy as np

    from mfbase.scenario import Scenario
    from onboard.node import warm_up
    from sim.dynamics import step_point_masses

    warm_up(Scenario.load("default"))
    # sim.mavsim.world's warm-up call (the same argument types)
    step_point_masses(np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 2)), 0.1, 1.0, 1.0,
                      10.0, 10.0)


def main(argv: list[str]) -> int:
    if len(argv) != 1 or argv[0] not in PARTS:
        print(f"usage: python tests/warm_numba.py {'|'.join(PARTS)}", file=sys.stderr)
        return 2
    sys.path.insert(0, str(ROOT))
    {"kernel": kernel, "flight": flight}[argv[0]]()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
