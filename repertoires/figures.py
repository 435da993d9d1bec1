"""The repertoire figure: the 3-D archive flattened into slices, coloured by fitness.

As in Engebraaten et al. (2020), the (exploration, network, localization) grid is cut into one
slice per localization bin; each slice is a heat map with network on the x axis and exploration
on the y axis, and the slices are stacked from the lowest localization bin (top) to the highest
(bottom). Empty cells are left blank. The helpers are reusable: :func:`value_grid` builds the
dense (E, N, L) grid, :func:`draw_repertoire` draws into a given matplotlib figure (the analysis
and ground station can use it), :func:`save_repertoire_figure` writes a PNG.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from repertoires.repertoire import Repertoire, atomic_write


def value_grid(dims: tuple[int, int, int], cells: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Dense grid of per-elite values.

    Args:
        dims: (E, N, L) cells per axis (exploration, network, localization).
        cells: (n, 3) int cell indices. values: (n,) float.
    Returns:
        (E, N, L) float64, NaN where no elite.
    """
    grid = np.full(tuple(int(d) for d in dims), np.nan)
    c = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
    grid[c[:, 0], c[:, 1], c[:, 2]] = np.asarray(values, dtype=np.float64)
    return grid


def draw_repertoire(fig: Any, dims: tuple[int, int, int], cells: np.ndarray,
                    values: np.ndarray, *, ranges: Any = None, label: str = "fitness",
                    cmap: str = "viridis", vmin: float | None = None,
                    vmax: float | None = None, title: str | None = None) -> list[Any]:
    """Draw the flattened-slices heat map into ``fig``; returns the slice axes (top first).

    Args:
        fig: a matplotlib Figure. dims, cells, values: as :func:`value_grid`.
        ranges: ((lo, hi),) * 3 descriptor ranges for the tick labels (default [0, 1]).
        label: colour bar label. cmap, vmin, vmax: colour scale (default: the values' range).
    """
    grid = value_grid(dims, cells, values)
    e_n, n_n, l_n = grid.shape
    ranges = ranges if ranges is not None else ((0.0, 1.0),) * 3
    finite = grid[np.isfinite(grid)]
    if vmin is None:
        vmin = float(finite.min()) if finite.size else 0.0
    if vmax is None:
        vmax = float(finite.max()) if finite.size else 1.0
    if vmax <= vmin:
        vmax = vmin + 1e-9
    axes = fig.subplots(l_n, 1, sharex=True, squeeze=False)[:, 0]
    lo_l, hi_l = ranges[2]
    img = None
    for j, ax in enumerate(axes):
        img = ax.imshow(grid[:, :, j], origin="lower", aspect="auto", cmap=cmap, vmin=vmin,
                        vmax=vmax, interpolation="nearest",
                        extent=(ranges[1][0], ranges[1][1], ranges[0][0], ranges[0][1]))
        ax.set_facecolor("white")
        width = (hi_l - lo_l) / l_n
        ax.set_ylabel(f"L{j}\n{lo_l + j * width:.2f}", rotation=0, ha="right", va="center",
                      fontsize=7)
        ax.set_yticks([])
        for side in ("top", "right"):
            ax.spines[side].set_visible(False)
    axes[-1].set_xlabel("network")
    axes[0].set_title(f"one panel per localization bin L (lower edge shown); in each panel "
                      f"exploration runs from {ranges[0][0]:g} (bottom) to {ranges[0][1]:g} "
                      "(top); blank = empty cell", fontsize=8)
    if title:
        fig.suptitle(title)
    if img is not None:
        cb = fig.colorbar(img, ax=list(axes), fraction=0.03, pad=0.01)
        cb.set_label(label)
    return list(axes)


def save_repertoire_figure(rep: Repertoire, path: str | os.PathLike[str], *,
                           title: str | None = None, values: np.ndarray | None = None,
                           label: str = "fitness", dpi: int = 110) -> Path:
    """Write the repertoire figure of ``rep`` (coloured by fitness, or by ``values`` (E,)) as a
    PNG, atomically. Returns the path."""
    from matplotlib.figure import Figure  # no pyplot: no GUI backend, no global state

    e = rep.elites
    fig = Figure(figsize=(10, 1.0 + 0.55 * rep.dims[2]), layout="constrained")
    draw_repertoire(fig, rep.dims, e.cells, e.fitness if values is None else values,
                    ranges=rep.ranges, label=label,
                    title=title or f"{rep.scenario.name}: {len(rep)} elites")
    path = Path(path)

    def write(f: Any) -> None:
        fig.savefig(f, format="png", dpi=dpi)

    atomic_write(path, write)
    return path
