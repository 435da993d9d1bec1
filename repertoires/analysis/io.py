"""Atomic output helpers shared by the analyses: CSV tables, ``summary.json``, PNG figures."""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from repertoires.repertoire import atomic_write
from sim import Scenario


def _plain(v: Any) -> Any:
    if isinstance(v, dict):
        return {str(k): _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return _plain(v.tolist())
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, Path):
        return str(v)
    return v


def write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temp file + rename)."""
    data = text.encode()
    atomic_write(Path(path), lambda f: f.write(data))
    return Path(path)


def write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    """Write a CSV table atomically; floats with repr precision, NaN as empty."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow(["" if isinstance(x, float) and not math.isfinite(x) else
                    (repr(float(x)) if isinstance(x, (float, np.floating)) else x) for x in r])
    return write_text(path, buf.getvalue())


def write_json(path: Path, obj: dict[str, Any]) -> Path:
    """Write ``obj`` as indented JSON atomically (numpy scalars/arrays converted, NaN -> null)."""
    return write_text(path, json.dumps(_plain(obj), indent=2, sort_keys=False) + "\n")


def save_figure(fig: Any, path: Path, dpi: int = 110) -> Path:
    """Save a matplotlib ``Figure`` (created without pyplot) as PNG atomically."""
    atomic_write(Path(path), lambda f: fig.savefig(f, format="png", dpi=dpi))
    return Path(path)


def new_figure(figsize: tuple[float, float]) -> Any:
    """A pyplot-free matplotlib Figure (Agg canvas, constrained layout)."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def long_scenario(scn: Scenario, duration_s: float) -> Scenario:
    """``scn`` with ``time.duration_s`` replaced and no early stop after the last snapshot (for
    transitions: the run must continue past the first behaviour's 900 s)."""
    lines = []
    done = False
    for line in scn.yaml_text.splitlines():
        s = line.lstrip()
        ind = line[: len(line) - len(s)]
        if s.startswith("duration_s:") and not done:
            comment = s[s.index("#"):] if "#" in s else ""
            line = f"{ind}duration_s: {duration_s:g} {comment}".rstrip()
            done = True
        elif s.startswith("stop_after_last_snapshot:"):
            line = f"{ind}stop_after_last_snapshot: false"
        lines.append(line)
    from mfbase.errors import MfswarmError

    if not done:
        raise MfswarmError(f"scenario {scn.name!r}: no 'duration_s:' line in its YAML; cannot "
                           "lengthen it for the transition study")
    return Scenario.from_yaml("\n".join(lines) + "\n", source=f"{scn.source} (lengthened)")
