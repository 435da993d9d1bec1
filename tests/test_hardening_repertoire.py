"""Issue 16 item 10: ``mfswarm repertoire import`` refuses what is not a repertoire (a header
without rows, descriptors outside what the descriptors can be, elites filed in a cell their
descriptors do not bin to, shifted rows), with one line and exit code 2."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import pytest

from mfbase.cliutil import standalone
from repertoires import Repertoire
from repertoires.cli_repertoire import register
from repertoires.published import DEFAULT_CSV, SHIPPED_NPZ


def run(argv: list[str]) -> int:
    return standalone(register, argv)


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[str], list[list[str]],
                                                                 list[str]]:
    """The shipped repertoire as CSV: (comment lines, header + rows)."""
    p = tmp_path_factory.mktemp("csv") / "pub.csv"
    Repertoire.load(SHIPPED_NPZ).to_csv(p)
    lines = p.read_text().splitlines()
    comments = [x for x in lines if x.startswith("#")]
    rows = list(csv.reader(x for x in lines if not x.startswith("#")))
    return comments, rows[0], rows[1:]


def write(path: Path, comments: list[str], header: list[str], rows: list[list[str]]) -> Path:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows(rows)
    path.write_text("\n".join(comments) + "\n" + buf.getvalue())
    return path


def refused(capsys: pytest.CaptureFixture[str], path: Path, out: Path, *words: str) -> None:
    assert run(["repertoire", "import", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)
    assert not out.exists()


def test_header_only_csv_is_refused(tmp_path: Path, exported, capsys) -> None:
    comments, header, _ = exported
    out = tmp_path / "x.npz"
    refused(capsys, write(tmp_path / "h.csv", comments, header, []), out, "no data rows")
    pub_header = DEFAULT_CSV.read_text().splitlines()[0]
    (tmp_path / "p.csv").write_text(pub_header + "\n")
    refused(capsys, tmp_path / "p.csv", out, "no data rows")


def test_descriptors_that_disagree_with_their_cell_are_refused(tmp_path: Path, exported,
                                                               capsys) -> None:
    comments, header, rows = exported
    col = {h: j for j, h in enumerate(header)}
    out = tmp_path / "x.npz"
    first = [r for r in rows if r[col["i_e"]] == "0"][0]
    for value, words in (("5.0", ["bin to cell", "not the row's cell"]),
                         ("0.55", ["bin to cell [5,", "not the row's cell [0,"])):
        bad = [list(r) for r in rows]
        i = rows.index(first)
        bad[i][col["exploration"]] = value
        refused(capsys, write(tmp_path / "d.csv", comments, header, bad), out, *words,
                f"data row {i + 1}")


def test_descriptor_values_outside_what_descriptors_can_be_are_refused(tmp_path: Path, exported,
                                                                       capsys) -> None:
    comments, header, rows = exported
    keep = [j for j, h in enumerate(header) if h not in ("index", "i_e", "i_n", "i_l")]
    plain_header = [header[j] for j in keep]
    plain = [[r[j] for j in keep] for r in rows]
    col = {h: j for j, h in enumerate(plain_header)}
    out = tmp_path / "x.npz"
    for name, value, expect in (("exploration", "-3", ">= 0"), ("network", "1.5", "in 0 .. 1"),
                                ("localization", "nan", "in 0 .. 1")):
        bad = [list(r) for r in plain]
        bad[2][col[name]] = value
        refused(capsys, write(tmp_path / "v.csv", comments, plain_header, bad), out,
                f"data row 3: {name} = ", f"expected {expect}")
    # without cell columns the cells are computed; a whole file still imports
    assert run(["repertoire", "import", str(write(tmp_path / "ok.csv", comments, plain_header,
                                                  plain)), "--out", str(out)]) == 0
    assert Repertoire.load(out) == Repertoire.load(SHIPPED_NPZ)


def test_rows_with_extra_or_missing_fields_are_refused(tmp_path: Path, exported,
                                                       capsys) -> None:
    comments, header, rows = exported
    out = tmp_path / "x.npz"
    for n_fields, edit in ((len(header) + 1, lambda r: [*r, "7"]),
                           (len(header) - 1, lambda r: r[:-1])):
        bad = [list(r) for r in rows]
        bad[4] = edit(bad[4])
        refused(capsys, write(tmp_path / "f.csv", comments, header, bad), out,
                f"data row 5 has {n_fields} fields, the header {len(header)}")
    pub = DEFAULT_CSV.read_text().splitlines()
    (tmp_path / "p.csv").write_text("\n".join([pub[0], pub[1] + ",0.5", *pub[2:]]) + "\n")
    refused(capsys, tmp_path / "p.csv", out, "data row 1 has 40 fields, the header 39")
