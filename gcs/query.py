"""The operator's intent query over a repertoire: "network >= 0.7, most exploration".

Grammar (case-insensitive; clauses separated by ``,``, ``;`` or the word ``and``)::

    query     := clause { sep clause }
    clause    := name op number           filter, e.g. network >= 0.7
               | "surely" name op number  filter on the single-flight band, e.g. surely
                                          network >= 0.7 (also "reliably")
               | goal name                objective, e.g. most exploration
               | name "~" number          objective: closest to the value, e.g. loc ~ 0.5
    name      := exploration | network | localization | fitness   (any prefix of 1+ letters:
                 e, explo, n, net, l, loc, f, fit; also "localisation")
    op        := >= | <= | > | < | = | ==  (= means within 0.005)
    goal      := most | least | max | min | high | low | highest | lowest

Filters and objectives apply to what one flight is expected to give (dimensionless, [0, 1]):
the **prediction means** when the repertoire has predictions, else the stored (evolution)
means; and to fitness. ``surely`` asks it of the single-flight band instead, so that about 90 %
of flights meet it: ``surely X >= v`` / ``> v`` needs the 10 % quantile q10 >= v (> v),
``surely X <= v`` / ``< v`` needs q90 <= v (< v), ``surely X = v`` needs v inside q10-q90
(it needs predictions; fitness has no band). Matches are ranked by the objectives in the order
given (lexicographically, values rounded to 0.001 so that a later objective decides among
near-equals), then by fitness, highest first. With no objective the ranking is by fitness.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from mfbase.errors import MfswarmError

FIELDS = ("exploration", "network", "localization", "fitness")
_ALIASES = {"localisation": "localization"}
_GOALS = {"most": 1, "max": 1, "high": 1, "highest": 1, "maximum": 1,
          "least": -1, "min": -1, "low": -1, "lowest": -1, "minimum": -1}
_OPS = (">=", "<=", "==", ">", "<", "=", "~")
_CLAUSE = re.compile(r"^\s*(?:(surely|reliably)\s+)?([a-z]+)\s*(>=|<=|==|>|<|=|~)\s*"
                     r"([-+]?(?:\d+\.?\d*|\.\d+))\s*$")
HELP = ("e.g. 'network >= 0.7, most exploration' or 'loc < 0.4 and least network': "
        "comparisons (>=, <=, >, <, =) on exploration, network, localization, fitness; "
        "'surely X >= v' for 90 % of single flights; 'most X' / 'least X'; 'X ~ 0.5' for "
        "closest")


class QueryError(MfswarmError):
    """A query that does not parse; the message says which clause and what is expected."""


@dataclass(frozen=True)
class Filter:
    field: str
    op: str
    value: float
    surely: bool = False  # on the single-flight band (q10 / q90) instead of the mean


@dataclass(frozen=True)
class Objective:
    field: str
    direction: int  # +1 most, -1 least, 0 closest to target
    target: float = 0.0


@dataclass(frozen=True)
class Query:
    text: str
    filters: tuple[Filter, ...]
    objectives: tuple[Objective, ...]

    @property
    def needs_band(self) -> bool:
        """True if a filter is on the single-flight band (needs predictions)."""
        return any(f.surely for f in self.filters)

    def describe(self) -> str:
        parts = [("surely " if f.surely else "") + f"{f.field} {f.op} {f.value:g}"
                 for f in self.filters]
        for o in self.objectives:
            parts.append({1: f"most {o.field}", -1: f"least {o.field}"}.get(
                o.direction, f"{o.field} closest to {o.target:g}"))
        return ", ".join(parts) or "best fitness"


def field_name(word: str) -> str:
    """Resolve a (prefix of a) field name."""
    w = _ALIASES.get(word.lower(), word.lower())
    hits = [f for f in FIELDS if f.startswith(w)]
    if len(hits) != 1:
        raise QueryError(f"unknown name {word!r}: use exploration, network, localization or "
                         "fitness (or a prefix: e, n, l, f)")
    return hits[0]


def parse(text: str) -> Query:
    """Parse a query (grammar in the module docstring).

    Raises:
        QueryError: naming the clause that does not parse.
    """
    if not text or not text.strip():
        raise QueryError(f"empty query; {HELP}")
    clauses = [c.strip() for c in re.split(r",|;|\band\b", text.lower()) if c.strip()]
    filters: list[Filter] = []
    objectives: list[Objective] = []
    for c in clauses:
        words = c.split()
        if len(words) == 2 and words[0] in _GOALS:
            objectives.append(Objective(field_name(words[1]), _GOALS[words[0]]))
            continue
        m = _CLAUSE.match(c)
        if m is None:
            raise QueryError(f"cannot read {c!r}; {HELP}")
        surely, name, op, num = m.groups()
        f = field_name(name)
        v = float(num)
        if surely and (op == "~" or f == "fitness"):
            raise QueryError(f"cannot read {c!r}: '{surely}' takes a comparison on "
                             "exploration, network or localization (one flight's band), e.g. "
                             "'surely network >= 0.7'")
        if op == "~":
            objectives.append(Objective(f, 0, v))
        else:
            filters.append(Filter(f, "==" if op == "=" else op, v, bool(surely)))
    return Query(text, tuple(filters), tuple(objectives))


def columns(descriptor: np.ndarray, fitness: np.ndarray) -> dict[str, np.ndarray]:
    """Field name -> (E,) values."""
    return {"exploration": descriptor[:, 0], "network": descriptor[:, 1],
            "localization": descriptor[:, 2], "fitness": fitness}


def run(query: Query, descriptor: np.ndarray, fitness: np.ndarray, limit: int = 20, *,
        q10: np.ndarray | None = None, q90: np.ndarray | None = None) -> np.ndarray:
    """Rows (indices into the elite arrays) matching ``query``, best first, at most ``limit``.

    Args:
        descriptor: (E, 3) what the filters and objectives go by (the prediction means if the
            repertoire has them: ``Repertoire.expected_descriptors``). fitness: (E,).
        q10, q90: (E, 3) the single-flight band, needed by ``surely`` filters.
    Raises:
        QueryError: a ``surely`` filter without a band.
    """
    cols = columns(np.asarray(descriptor, dtype=float), np.asarray(fitness, dtype=float))
    if query.needs_band and (q10 is None or q90 is None):
        raise QueryError("'surely' needs single-flight predictions, and this repertoire has "
                         "none: drop 'surely', or add them with 'mfswarm repertoire predict'")
    lo = columns(np.asarray(q10, dtype=float), cols["fitness"]) if q10 is not None else cols
    hi = columns(np.asarray(q90, dtype=float), cols["fitness"]) if q90 is not None else cols
    n = len(cols["fitness"])
    ok = np.ones(n, dtype=bool)
    for f in query.filters:
        x = cols[f.field]
        if f.surely:
            a, b = lo[f.field], hi[f.field]
            ok &= {">=": a >= f.value, ">": a > f.value, "<=": b <= f.value,
                   "<": b < f.value, "==": (a <= f.value) & (f.value <= b)}[f.op]
            continue
        ok &= {">=": x >= f.value, "<=": x <= f.value, ">": x > f.value, "<": x < f.value,
               "==": np.abs(x - f.value) <= 0.005}[f.op]
    rows = np.flatnonzero(ok)
    if rows.size == 0:
        return rows
    keys: list[np.ndarray] = [-cols["fitness"][rows]]  # last key = tie-break
    for o in reversed(query.objectives):
        x = cols[o.field][rows]
        if o.direction == 0:
            keys.append(np.round(np.abs(x - o.target), 3))
        else:
            keys.append(np.round(-o.direction * x, 3))
    order = np.lexsort(keys)
    return rows[order][:limit]
