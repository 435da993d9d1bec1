"""The RF model and the cell-entry rule, each written once (sim.rf, onboard.coverage)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from onboard.coverage import enter_cell, enter_cells
from sim.rf import rss_db, rss_db_d2


@pytest.mark.parametrize("d", [0.5, 1.0, 7.3, 100.0, 1414.2])
def test_rss_is_log_distance_path_loss(d: float) -> None:
    """MODEL 4.3: tx - 10 alpha log10(d), 20 dB at 1 m, alpha = 2."""
    assert rss_db_d2(d * d, 20.0, 2.0) == pytest.approx(20.0 - 20.0 * math.log10(d), abs=1e-12)
    assert rss_db(3.0 + d, 4.0, 3.0, 4.0, 20.0, 3.0) == pytest.approx(
        20.0 - 30.0 * math.log10(d), abs=1e-12)
    assert rss_db_d2(0.0, 20.0, 2.0) == 20.0  # at the emitter: tx


def test_a_cell_counts_each_entry_not_dwell_time() -> None:
    counts = np.zeros((10, 10), dtype=np.int64)
    prev = np.full((2, 2), -1, dtype=np.int64)
    assert enter_cell(50.0, 50.0, 100.0, counts, prev, 0)  # the first position counts
    assert not enter_cell(60.0, 70.0, 100.0, counts, prev, 0)  # same cell
    assert enter_cell(1000.0, 1000.0, 100.0, counts, prev, 0)  # the wall is the last cell
    assert counts[0, 0] == 1 and counts[9, 9] == 1 and tuple(prev[0]) == (9, 9)
    entered = np.zeros(2, dtype=bool)
    enter_cells(np.array([[999.0, 999.0], [150.0, 50.0]]), 100.0, counts, prev, entered)
    assert entered.tolist() == [False, True] and counts[1, 0] == 1 and counts.sum() == 3
