"""An evolution run's files and process plumbing: the checkpoint (written atomically, the previous
one kept, read back with a fallback to it; format in :mod:`repertoires.evolve`), ``log.csv``,
the progress bar and the SIGINT/SIGTERM guard that defers an interrupt until a checkpoint is
complete. Private: import the names from :mod:`repertoires.evolve`.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import signal
import sys
import threading
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from onboard.repfile import load_error_text
from repertoires._evolve_config import EvolveConfig, EvolveError, RunTotals
from repertoires.emitters import emitter_state
from repertoires.noise import NoiseStrategy, PlainStrategy
from repertoires.repertoire import atomic_write

CHECKPOINT_FORMAT = "mfswarm-evolve-checkpoint"
CHECKPOINT_VERSION = 1
CHECKPOINT = "checkpoint"
PREVIOUS = "checkpoint.prev"
LOG = "log.csv"
REPERTOIRE = "repertoire.npz"
FIGURE = "repertoire.png"
SUMMARY = "run.json"
PREDICTION_CHECKPOINT = ".predictions.npz"
LOG_COLUMNS = ("generation", "genomes", "simulations", "filled", "coverage_pct", "qd_score",
               "max_fitness", "mean_fitness", "new_cells", "eval_s", "generation_s",
               "sims_per_s", "resimulations")


# ------------------------------------------------------------------------------ checkpoint
def write_checkpoint(path: Path, config: EvolveConfig, next_generation: int,
                     strategy: NoiseStrategy, totals: RunTotals,
                     log: list[dict[str, Any]], predict: int | None = None) -> None:
    """Replace ``path`` atomically (temp file, fsync, rename) with the run's state.

    ``plain`` runs store the ribs archive (``archive_*`` arrays, its RNG in ``archive``) and the
    emitters; the robust strategies their deep archive (``deep_*`` arrays) and RNGs
    (``strategy``). ``predict``: the ``--predict`` of the run (what the end of the run writes;
    not part of the evolution's configuration), remembered for ``--resume``."""
    arrays, meta = strategy.state()
    state = {"format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION,
             "config": asdict(config), "next_generation": int(next_generation),
             "totals": asdict(totals), "log": log, "predict": predict}
    if isinstance(strategy, PlainStrategy):
        state["archive"] = meta
        state["emitters"] = emitter_state(strategy.scheduler.emitters)
    else:
        state["strategy"] = meta
    members = dict(arrays)
    members["state"] = np.array(json.dumps(state))

    def write(f: Any) -> None:
        np.savez(f, **members)

    if path.exists():
        _keep_previous(path)
    atomic_write(path, write)


def _keep_previous(path: Path) -> None:
    """``path`` -> ``path.prev``, atomically, leaving ``path`` in place (a hard link, or a copy
    where the file system has none): at every moment a complete checkpoint is at ``path``."""
    prev = path.with_name(PREVIOUS)
    tmp = path.with_name(f".{PREVIOUS}.{os.getpid()}.tmp")  # cleaned up like checkpoint temps
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    try:
        os.link(path, tmp)
    except OSError:
        import shutil

        shutil.copy2(path, tmp)
    os.replace(tmp, prev)


def read_resume_checkpoint(out: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """The checkpoint to resume ``out`` from: ``out/checkpoint``, or, if that one is missing or
    damaged, ``out/checkpoint.prev`` (one generation older; a note on stderr says so, and the
    damaged file is kept as ``checkpoint.damaged``)."""
    path = out / CHECKPOINT
    try:
        return read_checkpoint(path)
    except EvolveError as exc:
        prev = out / PREVIOUS
        if not prev.exists():
            raise
        state, arrays = read_checkpoint(prev)
        if path.exists():  # not to be kept as the next "previous" one
            os.replace(path, out / "checkpoint.damaged")
        print(f"mfswarm evolve: {exc}; resuming from the previous checkpoint {prev} "
              f"(at generation {int(state['next_generation'])})", file=sys.stderr, flush=True)
        return state, arrays


def read_checkpoint(path: Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(state dict, archive arrays) of a checkpoint; :class:`EvolveError` if unreadable."""
    try:
        with np.load(path, allow_pickle=False) as z:
            members = {k: z[k] for k in z.files}
        state = json.loads(str(members.pop("state")))
    except FileNotFoundError:
        raise EvolveError(f"no checkpoint at {path}: nothing to resume; start the run "
                          "without --resume") from None
    except Exception as exc:  # zipfile.BadZipFile, KeyError, ValueError, JSONDecodeError
        raise EvolveError(f"checkpoint {path} is unreadable ({load_error_text(exc)}); "
                          "delete the run directory and start again") from None
    if state.get("format") != CHECKPOINT_FORMAT:
        raise EvolveError(f"{path} is not an mfswarm evolve checkpoint")
    if state.get("version") != CHECKPOINT_VERSION:
        raise EvolveError(f"checkpoint {path} has version {state.get('version')}, this mfswarm "
                          f"reads version {CHECKPOINT_VERSION}; resume it with the mfswarm "
                          "that wrote it")
    return state, members


# ------------------------------------------------------------------------------ logging
def _row_text(row: dict[str, Any]) -> list[str]:
    out = []
    for k in LOG_COLUMNS:
        v = row.get(k, 0)  # rows of runs written before a column existed
        out.append(repr(float(v)) if isinstance(v, float) else str(v))
    return out


def rewrite_log(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write ``log.csv`` (header + rows) atomically."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(LOG_COLUMNS)
    for r in rows:
        w.writerow(_row_text(r))
    data = buf.getvalue().encode()
    atomic_write(path, lambda f: f.write(data))


def append_log(path: Path, row: dict[str, Any]) -> None:
    """Append one row to ``log.csv`` (write, flush, fsync)."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(_row_text(row))
    with open(path, "a", encoding="utf-8") as f:
        f.write(buf.getvalue())
        f.flush()
        os.fsync(f.fileno())


# ------------------------------------------------------------------------------ progress
def _fmt_time(s: float) -> str:
    if not math.isfinite(s) or s < 0:
        return "--:--"
    s = int(round(s))
    h, rem = divmod(s, 3600)
    m, sec = divmod(rem, 60)
    return f"{h}:{m:02d}:{sec:02d}" if h else f"{m:02d}:{sec:02d}"


class Progress:
    """A one-line progress bar on a stream (stderr), redrawn with carriage returns.

    Args:
        total_generations: generations including the initial batch (``generations + 1``).
        stream: where to draw; enabled: draw at all (off for ``--quiet`` or a non-TTY).
    """

    def __init__(self, total_generations: int, stream: TextIO | None = None,
                 enabled: bool | None = None) -> None:
        self._stream = stream if stream is not None else sys.stderr
        if enabled is None:
            enabled = bool(getattr(self._stream, "isatty", lambda: False)())
        self.enabled = enabled
        self._total = total_generations
        self._width = 0

    def update(self, done: int, genomes: int, filled: int, qd: float, max_fit: float,
               rate: float, eta_s: float, fraction: float | None = None) -> None:
        """Redraw: ``done`` of ``total_generations`` generations finished, or (robust
        strategies, whose generation count follows from the budget) ``fraction`` of the
        simulation budget spent."""
        if not self.enabled:
            return
        if fraction is None:
            frac = done / self._total if self._total else 1.0
            gen = f"gen {max(done - 1, 0)}/{self._total - 1}"
        else:
            frac = min(max(fraction, 0.0), 1.0)
            gen = f"gen {max(done - 1, 0)}  budget {100 * frac:.0f} %"
        n = 20
        bar = "#" * int(frac * n) + "-" * (n - int(frac * n))
        line = (f"[{bar}] {gen}  evals {genomes}  "
                f"cells {filled}  QD {qd:.2f}  max {max_fit:.3f}  {rate:.0f} sims/s  "
                f"ETA {_fmt_time(eta_s)}")
        pad = max(0, self._width - len(line))
        self._stream.write("\r" + line + " " * pad)
        self._stream.flush()
        self._width = len(line)

    def close(self) -> None:
        """End the line."""
        if self.enabled and self._width:
            self._stream.write("\n")
            self._stream.flush()


# ------------------------------------------------------------------------------ signals
class _InterruptGuard:
    """SIGINT/SIGTERM raise KeyboardInterrupt, except inside :meth:`critical` (checkpoint +
    log writing), where they are deferred to its end."""

    def __init__(self) -> None:
        self._critical = False
        self._pending = False
        self._old: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:
        if self._critical:
            self._pending = True
        else:
            raise KeyboardInterrupt

    def __enter__(self) -> _InterruptGuard:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handler)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)

    @contextlib.contextmanager
    def critical(self) -> Iterator[None]:
        self._critical = True
        try:
            yield
        finally:
            self._critical = False
        if self._pending:
            self._pending = False
            raise KeyboardInterrupt
