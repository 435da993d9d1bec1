"""The shared coverage map and the least-visited-neighbour rule (MODEL 4.1, 5.2).

Cells are ``cell`` metres square; the map has (nx, ny) cells, column i = floor(x / cell) east,
row j = floor(y / cell) north. A cell's count is the number of entries into it by any agent
(plus the initial placements), not dwell time.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from onboard.rng import rng_integer


@njit(cache=True, inline="always")
def coverage_cell(x: float, y: float, cell: float, nx: int, ny: int) -> tuple[int, int]:
    """Cell (i, j) of position (x, y) [m], clamped to the map (a wall value maps to the last
    cell)."""
    i = min(max(int(np.floor(x / cell)), 0), nx - 1)
    j = min(max(int(np.floor(y / cell)), 0), ny - 1)
    return i, j


@njit(cache=True, inline="always")
def enter_cell(x: float, y: float, cell: float, counts: np.ndarray, prev: np.ndarray,
               a: int) -> bool:
    """Vehicle ``a`` is at (x, y) [m]: if its cell differs from ``prev[a]`` it has entered a new
    cell, which ``counts[cell]`` counts (MODEL 4.1) and ``prev[a]`` remembers.

    The one implementation of "a vehicle enters a cell", for the batch kernel, the onboard node,
    recorded flights and the ground station. counts: (nx, ny) int64 entry counts, updated;
    prev: (n, 2) int64 each vehicle's current cell, (-1, -1) before its first position (so the
    first position always counts). Returns True on an entry."""
    i, j = coverage_cell(x, y, cell, counts.shape[0], counts.shape[1])
    if i == prev[a, 0] and j == prev[a, 1]:
        return False
    counts[i, j] += 1
    prev[a, 0] = i
    prev[a, 1] = j
    return True


@njit(cache=True)
def enter_cells(pos: np.ndarray, cell: float, counts: np.ndarray, prev: np.ndarray,
                entered: np.ndarray) -> None:
    """:func:`enter_cell` for every row of pos: (n, 2) [m], in row order; entered: (n,) bool,
    set True for the vehicles that entered a cell (left alone otherwise)."""
    for a in range(pos.shape[0]):
        if enter_cell(pos[a, 0], pos[a, 1], cell, counts, prev, a):
            entered[a] = True


@njit(cache=True)
def least_visited_direction(x: float, y: float, counts: np.ndarray, cell: float,
                            rng: np.ndarray) -> tuple[float, float, bool]:
    """Unit direction from (x, y) to the centre of the least-visited neighbouring cell.

    Args:
        x, y: position [m]. counts: (nx, ny) int64 entry counts. cell: cell size [m].
        rng: (1,) uint64 generator state (ties are broken uniformly at random).
    Returns:
        (ux, uy, valid). Candidates are the 8 surrounding cells of the *unclamped* cell
        (floor(x / cell), floor(y / cell)) that lie on the map; on the far walls (x = width) this
        includes the agent's own clamped cell, the original's edge quirk (MODEL 5.2). ``valid``
        is False only if no candidate exists (a 1 x 1 map).
    """
    nx = counts.shape[0]
    ny = counts.shape[1]
    cx = int(np.floor(x / cell))
    cy = int(np.floor(y / cell))
    best = np.iinfo(np.int64).max
    n_tied = 0
    for dx in range(-1, 2):
        for dy in range(-1, 2):
            if dx == 0 and dy == 0:
                continue
            i = cx + dx
            j = cy + dy
            if 0 <= i < nx and 0 <= j < ny:
                c = counts[i, j]
                if c < best:
                    best = c
                    n_tied = 1
                elif c == best:
                    n_tied += 1
    if n_tied == 0:
        return 0.0, 0.0, False
    pick = rng_integer(rng, n_tied)
    for dx in range(-1, 2):
        for dy in range(-1, 2):
            if dx == 0 and dy == 0:
                continue
            i = cx + dx
            j = cy + dy
            if 0 <= i < nx and 0 <= j < ny and counts[i, j] == best:
                if pick == 0:
                    tx = cell * i + 0.5 * cell - x
                    ty = cell * j + 0.5 * cell - y
                    r = np.sqrt(tx * tx + ty * ty)
                    if r > 0.0:
                        return tx / r, ty / r, True
                    return 0.0, 1.0, True
                pick -= 1
    return 0.0, 0.0, False
