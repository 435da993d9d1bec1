"""How the scenario schema is declared and checked: the value checks (``_pos``, ``_within`` ...),
:func:`_key` / :func:`_section` (a dataclass field that says which YAML key it reads, its type
and check), and the derived loader (:func:`_build`) and validation (:func:`_validate_tree`,
one message naming the dotted key). The typed sections that use them are in
:mod:`mfbase.scenario`; private: only that module uses these.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import field, fields
from typing import Any

from mfbase._scenario_limits import ScenarioError, short_repr

# --------------------------------------------------------------------------------------------
# The schema: section -> key -> (type, check). A check returns an error string or None.


def _pos(v: float) -> str | None:
    return None if v > 0 else f"must be > 0, got {v}"


#: Largest controller exponent clip: the Sigmoid-Well's exps run on [-clip, clip] through
#: :func:`onboard.fastmath.fast_exp_bounded`, which needs |x| <= 708.
MAX_EXPONENT_CLIP = 700.0


def _exponent_clip(v: float) -> str | None:
    return None if 0 < v <= MAX_EXPONENT_CLIP else (
        f"must be in (0, {MAX_EXPONENT_CLIP:g}] (e^-clip must stay a normal float64; the model "
        f"uses 8), got {v}")


def _nonneg(v: float) -> str | None:
    return None if v >= 0 else f"must be >= 0, got {v}"


def _within(v: float, lo: float, hi: float) -> str | None:
    return None if lo <= v <= hi else f"must be in [{lo}, {hi}], got {v}"


def _choice(*options: str):
    def check(v: str) -> str | None:
        return None if v in options else f"must be one of {', '.join(options)}; got {v!r}"

    return check


def _int_range(lo: int, hi: int):
    def check(v: int) -> str | None:
        return None if lo <= v <= hi else f"must be in {lo}..{hi}, got {v}"

    return check


_NUM = (int, float)

def _key(typ: Any, check: Callable[[Any], str | None] | None = None, *,
         path: tuple[str, ...] | None = None) -> Any:
    """A dataclass field read from the scenario key of the same name (or at ``path`` from the
    top, for a :class:`Scenario` field): its type(s) and check, from which the validation
    (:func:`_schema`, one message naming the key) and the loader (:func:`_build`) derive.
    ``typ`` is a type or a tuple; ``_NUM`` loads as float, bool as bool, anything else as
    given (fields with a tuple of types or a container are parsed by hand)."""
    meta: dict[str, Any] = {"yaml": (typ, check)}
    if path is not None:
        meta["path"] = path
    return field(metadata=meta)


def _section(cls: type) -> Any:
    """A :class:`Scenario` field holding the YAML section of the same name, typed ``cls``."""
    return field(metadata={"section": cls})


def _schema_of(cls: type) -> dict[str, Any]:
    """{key: (type, check)} of a section dataclass, in field order."""
    return {f.name: f.metadata["yaml"] for f in fields(cls) if "yaml" in f.metadata}


def _build(cls: type, data: dict[str, Any], **given: Any) -> Any:
    """An instance of section ``cls`` from its validated YAML mapping; ``given`` supplies the
    fields parsed by hand."""
    kw = {}
    for f in fields(cls):
        if "yaml" not in f.metadata or f.name in given:
            continue
        typ = f.metadata["yaml"][0]
        v = data[f.name]
        kw[f.name] = float(v) if typ is _NUM else bool(v) if typ is bool else v
    return cls(**kw, **given)




def _type_name(t: Any) -> str:
    if isinstance(t, tuple):
        names = sorted({"number" if x in (int, float) else x.__name__ for x in t})
        return " or ".join(names)
    return {int: "integer", float: "number", str: "string", bool: "true/false", list: "list",
            dict: "mapping"}.get(t, t.__name__)


def _check_value(key: str, value: Any, spec: tuple) -> None:
    typ, check = spec
    allowed = typ if isinstance(typ, tuple) else (typ,)
    ok = isinstance(value, allowed) and not (isinstance(value, bool) and bool not in allowed)
    if not ok:
        raise ScenarioError(f"{key}: expected {_type_name(typ)}, "
                            f"got {type(value).__name__} {short_repr(value)}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ScenarioError(f"{key}: must be finite, got {value}")
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 1e300:
        raise ScenarioError(f"{key}: must be finite, got an integer of {len(str(value))} digits")
    if check is not None:
        msg = check(value)
        if msg:
            raise ScenarioError(f"{key}: {msg}")


def _validate_tree(data: Any, schema: dict, prefix: str = "") -> None:
    if data is None and prefix:  # an empty section: report its first missing key
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(f"{prefix.rstrip('.') or 'scenario'}: expected a mapping, got "
                            f"{type(data).__name__}")
    unknown = sorted(set(data) - set(schema))
    if unknown:
        import difflib

        key = unknown[0]
        near = difflib.get_close_matches(str(key), list(schema), n=1)
        hint = f" (did you mean {prefix}{near[0]}?)" if near else ""
        raise ScenarioError(f"{prefix}{key}: unknown key{hint}")
    missing = [k for k in schema if k not in data and k != "description"]
    if missing:
        raise ScenarioError(f"{prefix}{missing[0]}: missing key")
    for key, spec in schema.items():
        if key not in data:
            continue
        if isinstance(spec, dict):
            _validate_tree(data[key], spec, f"{prefix}{key}.")
        else:
            _check_value(f"{prefix}{key}", data[key], spec)

