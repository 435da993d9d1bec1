"""Automatic labels for the boundary primitives of a repertoire, in the paper's L/M/H style.

A label has three characters (MODEL 11 item 15): letter 1 = exploration (``L`` low, ``H``
high), letter 2 = network (``L``, ``M`` mid, ``H``), character 3 = localization (``L``, ``H``, or a
digit ``d`` for the descriptor interval [(d - 1) / 10, d / 10), e.g. ``7`` = [0.6, 0.7)). The
paper's named controllers ``HM7``, ``LL4`` ... follow that scheme.

The rule, for any repertoire (:func:`auto_labels`), goes by what one flight of each elite is
expected to do (:attr:`Repertoire.expected_descriptors`): the **prediction means** when the file
has a prediction block (``mfswarm repertoire predict``), else the stored evolution means. The
stored means are optimistic at the edges of a repertoire (the elite of an edge cell is the
luckiest of many noisy candidates), so labels chosen from them promise extremes that single
flights do not deliver; with predictions, "LLL" is the least exploring, least connected, most
precisely localizing primitive *as it flies*.

1. Normalise each descriptor mean to the range the repertoire actually fills:
   ``u = (x - min) / (max - min)`` per axis over all elites (0.5 if the axis has one value).
2. Each letter is a target on its axis: with two levels ``L = 0, H = 1``, with three
   ``L = 0, M = 0.5, H = 1``. An elite *qualifies* for a letter if that target is the nearest one
   on that axis (``u < 0.5`` is L for exploration; ``u < 0.25`` L, ``0.25 <= u < 0.75`` M, ``u >=
   0.75`` H for network). A digit ``d`` qualifies elites whose localization mean lies in
   [(d - 1) / 10, d / 10) and targets ``u`` of ``(d - 0.5) / 10``.
3. For each of the 2 x 3 x 2 = 12 letter combinations (then each requested digit combination), the
   label goes to the qualifying elite closest (Euclidean, in ``u``) to the target corner, ties to
   the higher fitness, then the lower flat index. Each elite gets at most one label; combinations
   with no qualifying elite get no label (a label is never a lie about its letters).

So ``LLL`` is the least exploring, least connected, most precisely localizing primitive the
repertoire has, ``HHH`` the opposite corner, and ``HML`` the best compromise of high exploration,
a middling network and a tight localization.

:func:`apply_auto_labels` adds them to a repertoire without touching manual labels: a label name
that is already used is skipped and an elite that is already labelled is not relabelled (the
next-best qualifying elite is chosen). Manual labels set with
``mfswarm repertoire label`` or :meth:`Repertoire.with_labels` therefore always win.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from itertools import product
from typing import Any

import numpy as np

from repertoires.repertoire import Repertoire, RepertoireError

#: Letters per axis: exploration, network, localization.
LEVELS: tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]] = (("L", "H"),
                                                                    ("L", "M", "H"),
                                                                    ("L", "H"))


def _normalised(rep: Repertoire) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """u (E, 3) in [0, 1], and the per-axis min and span used."""
    x = np.asarray(rep.expected_descriptors, dtype=np.float64)
    lo = x.min(axis=0)
    span = x.max(axis=0) - lo
    safe = np.where(span > 0, span, 1.0)
    u = np.where(span > 0, (x - lo) / safe, 0.5)
    return u, lo, safe


def _letter_mask(u_axis: np.ndarray, n_levels: int, j: int) -> tuple[np.ndarray, float]:
    targets = np.linspace(0.0, 1.0, n_levels)
    nearest = np.argmin(np.abs(u_axis[:, None] - targets[None, :]), axis=1)
    return nearest == j, float(targets[j])


def auto_labels(rep: Repertoire, digits: Sequence[int] = (), *,
                keep_existing: bool = False) -> dict[str, tuple[int, int, int]]:
    """Compute the automatic boundary labels (rule in the module docstring), from the prediction
    means if ``rep`` has predictions, else from the stored means.

    Args:
        rep: any repertoire.
        digits: localization digits (1..9) to label as well, e.g. ``(4, 7)``.
        keep_existing: treat elites that already have a label as taken and skip label names
            already in use (so the next-best qualifying elite is chosen instead).
    Returns:
        label -> cell ``(i_e, i_n, i_l)``, letter combinations first.
    """
    for d in digits:
        if not (isinstance(d, (int, np.integer)) and 1 <= int(d) <= 9):
            raise RepertoireError(f"localization digit {d!r}: must be an integer 1..9")
    if len(rep) == 0:
        return {}
    u, lo, span = _normalised(rep)
    e = rep.elites
    fit = np.asarray(e.fitness)
    flat = np.asarray(e.index)
    raw_l = np.asarray(rep.expected_descriptors)[:, 2]
    combos: list[tuple[str, np.ndarray, np.ndarray]] = []
    loc_levels: list[tuple[str, np.ndarray, float]] = []
    for j, letter in enumerate(LEVELS[2]):
        mask, t = _letter_mask(u[:, 2], len(LEVELS[2]), j)
        loc_levels.append((letter, mask, t))
    for d in digits:
        d = int(d)
        mask = (raw_l >= (d - 1) / 10) & (raw_l < d / 10)
        loc_levels.append((str(d), mask, float(((d - 0.5) / 10 - lo[2]) / span[2])))
    for (le, mask_l, t_l) in loc_levels:
        for (je, lx), (jn, ln) in product(enumerate(LEVELS[0]), enumerate(LEVELS[1])):
            mask_e, t_e = _letter_mask(u[:, 0], len(LEVELS[0]), je)
            mask_n, t_n = _letter_mask(u[:, 1], len(LEVELS[1]), jn)
            combos.append((f"{lx}{ln}{le}", mask_e & mask_n & mask_l,
                           np.array([t_e, t_n, t_l])))
    # letters before digits, and in a fixed order: L/H on localization first
    taken = np.zeros(len(rep), dtype=bool)
    used: set[str] = set()
    if keep_existing:
        taken = np.asarray(e.label) != ""
        used = set(rep.labels)
    out: dict[str, tuple[int, int, int]] = {}
    for name, mask, target in combos:
        if name in used:
            continue
        cand = np.flatnonzero(mask & ~taken)
        if cand.size == 0:
            continue
        dist = np.sqrt(np.sum((u[cand] - target) ** 2, axis=1))
        best = cand[np.lexsort((flat[cand], -fit[cand], dist))[0]]
        taken[best] = True
        out[name] = tuple(int(c) for c in e.cells[best])  # type: ignore[assignment]
    return out


#: Names the automatic rule produces: exploration L/H, network L/M/H, localization L/H or 1-9.
AUTO_NAME = re.compile(r"[LH][LMH][LH1-9]")


def refresh_auto_labels(rep: Repertoire,
                        digits: Sequence[int] | None = None) -> tuple[Repertoire,
                                                                      dict[str, tuple[Any, Any]]]:
    """Recompute the automatic labels, e.g. after predictions were added: labels named like
    automatic ones (:data:`AUTO_NAME`: ``LLL``, ``HM7`` ...) are removed and the rule is applied
    again (from the prediction means if there are any); other labels are kept and still win.

    Args:
        digits: localization digits to label; ``None`` = the digits the removed labels used
            (so a file labelled with digits 4 and 7 keeps them).
    Returns:
        (relabelled repertoire, moves): label -> (old cell or None, new cell or None) for every
        automatic label that appeared, disappeared or went to another elite.
    """
    old = rep.labels
    auto = {k: c for k, c in old.items() if AUTO_NAME.fullmatch(k)}
    if digits is None:
        digits = sorted({int(k[2]) for k in auto if k[2].isdigit()})
    cleared = rep.with_labels(dict.fromkeys(auto))
    new_rep = apply_auto_labels(cleared, digits)
    new = {k: c for k, c in new_rep.labels.items() if AUTO_NAME.fullmatch(k)}
    moves = {k: (auto.get(k), new.get(k)) for k in sorted(set(auto) | set(new))
             if auto.get(k) != new.get(k)}
    return new_rep, moves


def apply_auto_labels(rep: Repertoire, digits: Sequence[int] = ()) -> Repertoire:
    """``rep`` with the automatic labels added where they do not clash with existing labels:
    an automatic label whose name is taken is skipped, and elites that already have a label are
    not considered (the next-best qualifying elite gets the automatic label)."""
    new = auto_labels(rep, digits, keep_existing=True)
    return rep.with_labels(new) if new else rep
