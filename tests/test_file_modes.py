"""Files the project writes atomically (temp file + rename) get the mode a plain ``open(path,
"w")`` would give them: ``0o666 & ~umask`` for a new file, the old file's mode when one is
replaced. ``tempfile.mkstemp`` creates its file 0600, so a writer that renames it into place
without setting the mode leaves results other users (and a web server, a CI artifact upload)
cannot read."""

from __future__ import annotations

import os
import stat
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from mfbase.atomic import atomic_write, write_json_atomic
from repertoires.repertoire import atomic_write as repertoire_atomic_write


def _trace():  # noqa: ANN202 - a tiny hand-made Trace (no simulation needed)
    from sim.trace import Trace

    return Trace(positions=np.zeros((3, 2, 2)), predictions=np.zeros((3, 2, 2)),
                 counts=np.zeros((3, 2, 2), dtype=np.int64), emitter=np.array([5.0, 5.0]),
                 descriptors=np.zeros(3), snapshots=1, dt_s=1.0, comm_radius_m=200.0,
                 cell_size_m=100.0, area_m=(200.0, 200.0))


def _write_trace(p: Path) -> None:
    _trace().save(p)


def _plot_trace(p: Path) -> None:
    from repertoires.trace_plot import plot_trace

    plot_trace(_trace(), p, dpi=20)


#: name -> a function that writes the file at the path it is given
WRITERS: dict[str, Callable[[Path], None]] = {
    "mfbase.atomic.atomic_write": lambda p: atomic_write(p, lambda f: f.write(b"x")),
    "write_json_atomic": lambda p: write_json_atomic(p, {"a": 1}),
    "sim.bench.write_json_atomic": lambda p: __import__(
        "sim.bench", fromlist=["write_json_atomic"]).write_json_atomic(p, {"a": 1}),
    "repertoires.repertoire.atomic_write": lambda p: repertoire_atomic_write(
        p, lambda f: f.write(b"x")),
    "Trace.save": _write_trace,
    "plot_trace": _plot_trace,
}


@pytest.fixture
def umask() -> Iterator[Callable[[int], None]]:
    old = os.umask(0o022)
    os.umask(old)

    def set_(mask: int) -> None:
        os.umask(mask)

    yield set_
    os.umask(old)


def mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


@pytest.mark.parametrize("writer", list(WRITERS))
@pytest.mark.parametrize("mask", [0o022, 0o002, 0o077])
def test_a_new_file_honours_the_umask(tmp_path: Path, umask, writer: str, mask: int) -> None:  # noqa: ANN001
    umask(mask)
    p = tmp_path / "out.bin"
    WRITERS[writer](p)
    assert mode(p) == 0o666 & ~mask, f"{writer}: {oct(mode(p))}"
    assert [x.name for x in tmp_path.iterdir()] == ["out.bin"]  # no temporary file left


@pytest.mark.parametrize("writer", list(WRITERS))
def test_a_replaced_file_keeps_its_mode(tmp_path: Path, umask, writer: str) -> None:  # noqa: ANN001
    umask(0o022)
    p = tmp_path / "out.bin"
    p.write_bytes(b"old")
    os.chmod(p, 0o640)
    WRITERS[writer](p)
    assert mode(p) == 0o640, f"{writer}: {oct(mode(p))}"
    assert p.read_bytes() != b"old"


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    p = tmp_path / "out.json"
    write_json_atomic(p, {"a": 1})
    with pytest.raises(TypeError):
        write_json_atomic(p, {"a": object()})  # not JSON
    assert p.read_text().strip() == '{\n  "a": 1\n}'
    assert [x.name for x in tmp_path.iterdir()] == ["out.json"]


def test_an_unwritable_directory_is_a_clear_error(tmp_path: Path) -> None:
    from mfbase.errors import MfswarmError
    from repertoires.repertoire import RepertoireError

    missing = tmp_path / "no" / "such" / "dir" / "f.bin"
    with pytest.raises(MfswarmError, match=r"cannot write .*f\.bin"):
        atomic_write(missing, lambda f: f.write(b"x"))
    with pytest.raises(RepertoireError, match=r"cannot write .*f\.bin"):
        repertoire_atomic_write(missing, lambda f: f.write(b"x"))
