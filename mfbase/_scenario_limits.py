"""What a scenario file may be: the limits on its size and on the simulation it describes, the
bounded YAML reader every scenario text goes through (:func:`load_yaml`) and the error type. The
base of :mod:`mfbase.scenario`; private: import the names from there.
"""

from __future__ import annotations

import re
import reprlib
from typing import Any

import yaml

from mfbase.errors import MfswarmError


class ScenarioError(MfswarmError, ValueError):
    """A scenario file is unreadable or invalid. The message names the offending key."""


# --------------------------------------------------------------------------------------------
# Limits. No real scenario comes near them (the presets are 3 kB, nested 3 deep, no aliases, 900
# physics steps); they stop a hostile or broken file before it costs unbounded memory or time.
# Documented in docs/limits.md.

#: A scenario YAML file: at most this many bytes, ...
YAML_MAX_BYTES = 1_000_000
#: ... collections nested at most this deep, ...
YAML_MAX_DEPTH = 32
#: ... and at most this many YAML nodes once every alias is expanded (an "alias bomb" of nested
#: anchors is refused here instead of growing without bound in memory).
YAML_MAX_NODES = 100_000
#: Simulated time of one simulation [s] (24 h) ...
MAX_DURATION_S = 86_400.0
#: ... and its physics steps (duration / physics_dt) ...
MAX_STEPS = 1_000_000
#: ... controller updates per physics step ...
MAX_TICKS_PER_STEP = 1_000
#: ... and descriptor snapshots.
MAX_SNAPSHOTS = 10_000
#: Cells of the shared coverage grid, of the MAP-Elites archive, and the prediction history.
MAX_GRID_CELLS = 1_000_000
MAX_ARCHIVE_CELLS = 1_000_000
MAX_HISTORY = 10_000
#: One line for --help texts.
LIMITS_HELP = (f"scenario YAML files are bounded: <= {YAML_MAX_BYTES // 1000} kB, nesting <= "
               f"{YAML_MAX_DEPTH}, <= {YAML_MAX_NODES:,} nodes after aliases; duration <= "
               f"{MAX_DURATION_S:g} s and <= {MAX_STEPS:,} physics steps (docs/limits.md)")

_short = reprlib.Repr()
_short.maxlevel, _short.maxlist, _short.maxdict, _short.maxstring, _short.maxother = 2, 4, 4, 40, 40


def short_repr(value: Any) -> str:
    """``repr`` cut to a few dozen characters: error messages quote user values, and a hostile
    value (a huge or alias-shared structure) must not make the message itself huge."""
    return _short.repr(value)


class _Yaml11Loader(yaml.SafeLoader):
    """PyYAML's safe loader (YAML 1.1 scalars) with the limits above enforced while composing,
    before any Python object is built."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._sizes: dict[int, int] = {}  # id(node) -> nodes in its full expansion

    def compose_node(self, parent: Any, index: Any) -> Any:
        alias = self.check_event(yaml.AliasEvent)
        self._depth += 1
        try:
            if self._depth > YAML_MAX_DEPTH:
                raise _YamlLimit(f"nested deeper than {YAML_MAX_DEPTH} levels")
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if alias:
            if id(node) not in self._sizes:
                raise _YamlLimit("an alias refers to its own anchor (a recursive structure)")
            return node
        if isinstance(node, yaml.SequenceNode):
            size = 1 + sum(self._sizes[id(c)] for c in node.value)
        elif isinstance(node, yaml.MappingNode):
            size = 1 + sum(self._sizes[id(k)] + self._sizes[id(v)] for k, v in node.value)
        else:
            size = 1
        if size > YAML_MAX_NODES:
            raise _YamlLimit(f"more than {YAML_MAX_NODES:,} values once its aliases are "
                             "expanded (nested anchors: an alias bomb?)")
        self._sizes[id(node)] = size
        return node


class _BoundedLoader(_Yaml11Loader):
    """The bounded loader with YAML 1.2 floats: ``1e-9`` is a number, as in every other YAML
    and JSON reader (YAML 1.1 needs ``1.0e-9``)."""


_FLOAT_12 = re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
    |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
    |\.[0-9_]+(?:[eE][-+]?[0-9]+)?
    |[-+]?\.(?:inf|Inf|INF)
    |\.(?:nan|NaN|NAN))$""", re.X)
_BoundedLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12,
                                     list("-+0123456789."))


class _YamlLimit(Exception):
    pass


def load_yaml(text: str | bytes, source: str = "<string>", *, yaml11: bool = False) -> Any:
    """Parse untrusted YAML with the limits above: the one YAML reader for scenario text.

    Args:
        text: the document (bytes must be UTF-8).
        source: named in error messages (a path, or ``FILE:scenario``).
        yaml11: PyYAML's YAML 1.1 scalars (``1e-9`` stays a string); default YAML 1.2 floats.
    Raises:
        ScenarioError: one line naming ``source`` and the problem (not UTF-8, too large, too
            deep, an alias bomb, a YAML syntax error with its line and column).
    """
    if isinstance(text, bytes | bytearray):
        text = _decode_utf8(bytes(text), source)
    if len(text) > YAML_MAX_BYTES:
        raise ScenarioError(f"{source}: {len(text):,} characters, more than a scenario's "
                            f"{YAML_MAX_BYTES:,}; is it the right file?")
    try:
        return yaml.load(text, Loader=_Yaml11Loader if yaml11 else _BoundedLoader)  # noqa: S506
    except _YamlLimit as exc:
        raise ScenarioError(f"{source}: refused: {exc}") from None
    except RecursionError:
        raise ScenarioError(f"{source}: refused: nested too deeply") from None
    except yaml.YAMLError as exc:
        where = ""
        mark = getattr(exc, "problem_mark", None)
        if mark is not None:
            where = f" at line {mark.line + 1}, column {mark.column + 1}"
        problem = getattr(exc, "problem", None) or str(exc)
        raise ScenarioError(f"{source}: not valid YAML{where}: {' '.join(problem.split())}"
                            ) from None


def _decode_utf8(raw: bytes, source: str) -> str:
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{source}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                            f"{exc.start}); a scenario is a YAML text file") from None

