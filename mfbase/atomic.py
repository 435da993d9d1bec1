"""Writing files atomically: the one temp-file + rename helper every package uses.

A reader (another process, a crash, Ctrl-C at the wrong moment) sees either the old file or the
complete new one, never a half-written file. The file gets the mode a plain ``open(path, "w")``
would give it (``0o666 & ~umask`` when new, the old file's mode when replaced) rather than the
0600 of :func:`tempfile.mkstemp`, so results stay readable by the other users, services and
CI steps a normal file would be readable by.
"""

from __future__ import annotations

import json
import os
import stat
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from mfbase.errors import MfswarmError


def _umask() -> int:
    """The process's umask (read by setting it, so set straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike[str], write: Callable[[IO[bytes]], Any]) -> None:
    """Write ``path`` atomically: ``write(f)`` fills a temporary binary file in the same
    directory, which is fsync'ed, given the file's mode and renamed over ``path``; then the
    directory is fsync'ed so the rename survives a power cut. On any error (``write`` raising
    included) the temporary file is removed and an existing ``path`` is untouched.

    Raises:
        MfswarmError: the temporary file cannot be created (directory missing or not
            writable); the message names ``path`` and the reason.
        OSError: writing, syncing or renaming failed (disk full, ...).
    """
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    except OSError as exc:
        raise MfswarmError(f"cannot write {path}: {exc.strerror}") from None
    try:
        try:
            mode = stat.S_IMODE(path.stat().st_mode)
        except OSError:
            mode = 0o666 & ~_umask()
        os.chmod(tmp, mode)
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:
        dfd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(dfd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(dfd)


def write_json_atomic(path: str | os.PathLike[str], data: Any, *, indent: int = 2) -> None:
    """Write ``data`` as JSON (UTF-8, ``indent``, a final newline) to ``path`` atomically
    (:func:`atomic_write`), creating missing parent directories. Nothing is written if
    ``data`` is not JSON-serialisable (TypeError)."""
    text = json.dumps(data, indent=indent) + "\n"  # fails before any file is touched
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: f.write(text.encode("utf-8")))
