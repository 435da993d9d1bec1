"""Choosing primitives of a repertoire by label, including the paper's 16 boundary primitives."""

from __future__ import annotations

from collections.abc import Sequence

from mfbase.errors import MfswarmError
from repertoires.labels import apply_auto_labels
from repertoires.repertoire import Elite, Repertoire

#: The paper's 16 kinds of boundary primitives [INFERRED, MODEL 11 items 14-15]: exploration
#: {L, H} x network {L, H} x localization {L, 4, 7, H}; these are the 16 published labels without
#: the network-M ones (the published repertoire also names the 8 ``?M?`` compromises).
BOUNDARY_16: tuple[str, ...] = tuple(f"{e}{n}{loc}" for e in "LH" for n in "LH"
                                     for loc in ("L", "4", "7", "H"))


def labelled(rep: Repertoire) -> Repertoire:
    """``rep`` with the automatic boundary labels (digits 4 and 7) added where missing."""
    return apply_auto_labels(rep, (4, 7))


def select(rep: Repertoire, labels: Sequence[str] | None,
           default: Sequence[str] = BOUNDARY_16) -> list[tuple[str, Elite]]:
    """Elites of ``rep`` by label, in the order given.

    Args:
        rep: the repertoire (automatic labels are added first, manual ones win).
        labels: labels to pick; None = ``default`` restricted to the labels that exist.
    Raises:
        MfswarmError: an explicitly requested label does not exist (names the ones that do).
    """
    rep = labelled(rep)
    have = rep.labels
    if labels is None:
        chosen = [lab for lab in default if lab in have]
        if not chosen:
            chosen = sorted(have)[:16]
        if not chosen:
            raise MfswarmError("the repertoire has no labelled primitives (it is empty?); "
                               "give one with elites")
        return [(lab, rep[lab]) for lab in chosen]
    missing = [lab for lab in labels if lab not in have]
    if missing:
        raise MfswarmError(f"label(s) {', '.join(missing)} not in the repertoire; it has "
                           f"{', '.join(sorted(have))} (name others with `mfswarm repertoire "
                           "label`)")
    return [(lab, rep[lab]) for lab in labels]
