"""``mfswarm repertoire`` subcommands through the parser, with exit codes."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mfbase.cliutil import standalone
from repertoires import Repertoire
from repertoires.cli_repertoire import main, register
from repertoires.published import SHIPPED_NPZ, published_csv_path

REPO = Path(__file__).resolve().parents[1]


def run(argv: list[str]) -> int:
    """As the mfswarm dispatcher runs it (MfswarmError -> one line, exit code 2)."""
    return standalone(register, argv)


@pytest.fixture()
def pubfile(tmp_path: Path) -> Path:
    p = tmp_path / "pub.npz"
    shutil.copy(SHIPPED_NPZ, p)
    return p


def test_info(pubfile: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["repertoire", "info", str(pubfile)]) == 0
    out = capsys.readouterr().out
    rep = Repertoire.load(pubfile)
    rid = rep.repertoire_id
    assert f"0x{rid:06x} ({rid})" in out
    for text in ("frontiers2020", "elites:       2742", "22.44 %", "QD-score:     1311.3",
                 "exploration:  0 .. 0.8", "localization: 0.16861 .. 0.98774", "\"runs\": 8",
                 f"labels ({len(rep.labels)}; predicted mean [q10-q90] of one flight", "HM7",
                 "LLL", "predictions:  100 simulations per elite, seed 0", "wide bands:"):
        assert text in out, text


def test_export_import_round_trip(pubfile: Path, tmp_path: Path) -> None:
    csv_out, npz_out = tmp_path / "p.csv", tmp_path / "p2.npz"
    assert run(["repertoire", "export", str(pubfile), "--csv", str(csv_out)]) == 0
    assert run(["repertoire", "import", str(csv_out), "--out", str(npz_out)]) == 0
    assert Repertoire.load(npz_out) == Repertoire.load(pubfile)


def test_import_published_csv_and_scenario(tmp_path: Path, pubfile: Path) -> None:
    out = tmp_path / "conv.npz"
    assert run(["repertoire", "import", str(published_csv_path()), "--out", str(out)]) == 0
    from repertoires.published import load_published

    conv = Repertoire.load(out)
    assert conv == load_published()  # the conversion, without the shipped file's predictions
    assert conv.repertoire_id == Repertoire.load(pubfile).repertoire_id
    assert run(["repertoire", "import", str(published_csv_path()), "--out", str(out),
                "--scenario", "default"]) == 2


def test_import_plain_csv_needs_scenario(tmp_path: Path, capsys) -> None:
    rep = Repertoire.load(SHIPPED_NPZ)
    plain = tmp_path / "plain.csv"
    lines = rep.to_csv(tmp_path / "full.csv").read_text().splitlines()
    plain.write_text("\n".join(x for x in lines if not x.startswith("#")) + "\n")
    out = tmp_path / "x.npz"
    assert run(["repertoire", "import", str(plain), "--out", str(out)]) == 2
    assert "--scenario" in capsys.readouterr().err
    assert run(["repertoire", "import", str(plain), "--out", str(out), "--scenario",
                "frontiers2020"]) == 0
    back = Repertoire.load(out)
    assert back.repertoire_id == rep.repertoire_id and back.labels == rep.labels


def test_label(pubfile: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from repertoires.labels import auto_labels

    rid = Repertoire.load(pubfile).repertoire_id
    assert run(["repertoire", "label", "--clear", str(pubfile), "HM7=6,60,6", "LL4=0,20,3"]) == 0
    two = Repertoire.load(pubfile)
    assert two.labels == {"LL4": (0, 20, 3), "HM7": (6, 60, 6)}
    assert run(["repertoire", "label", str(pubfile), "--digits", "4,7"]) == 0
    want = auto_labels(two, (4, 7), keep_existing=True)
    assert Repertoire.load(pubfile).labels == {**two.labels, **want} and len(want) >= 12
    assert run(["repertoire", "label", "--clear", str(pubfile), "HM7=6,60,6", "LL4=0,20,3"]) == 0
    rep = Repertoire.load(pubfile)
    assert rep.labels == {"LL4": (0, 20, 3), "HM7": (6, 60, 6)}
    assert rep.repertoire_id == rid
    assert run(["repertoire", "label", str(pubfile), "--auto"]) == 0
    rep = Repertoire.load(pubfile)
    want = auto_labels(two, keep_existing=True)
    assert rep.labels["HM7"] == (6, 60, 6) and len(rep.labels) == 2 + len(want) >= 12
    assert run(["repertoire", "label", str(pubfile), "HM7="]) == 0
    assert "HM7" not in Repertoire.load(pubfile).labels
    capsys.readouterr()
    before = pubfile.read_bytes()
    assert run(["repertoire", "label", str(pubfile), "XX=0,0,0"]) == 2  # empty cell
    err = capsys.readouterr().err
    assert "cell (0, 0, 0) is empty" in err and err.count("\n") == 1
    assert pubfile.read_bytes() == before
    for bad in (["XX=1,2"], ["XX"], ["bad name=6,60,6"], ["XX=99,0,0"], []):
        assert run(["repertoire", "label", str(pubfile), *bad]) == 2, bad
    assert pubfile.read_bytes() == before


def test_bad_files_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.npz"
    junk.write_bytes(np.random.default_rng(0).bytes(1000))
    half = tmp_path / "half.npz"
    half.write_bytes(SHIPPED_NPZ.read_bytes()[:50_000])
    for argv in (["info", str(tmp_path / "missing.npz")], ["info", str(junk)],
                 ["info", str(half)], ["export", str(half), "--csv", str(tmp_path / "o.csv")],
                 ["import", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "o.npz")]):
        capsys.readouterr()
        assert run(["repertoire", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("mfswarm repertoire: error: ") and err.count("\n") == 1, err
    assert not (tmp_path / "o.csv").exists()


def test_help_explains_every_flag(capsys: pytest.CaptureFixture[str]) -> None:
    for sub, flags in (("info", []), ("export", ["--csv"]),
                       ("import", ["--out", "--scenario", "--auto-labels"]),
                       ("label", ["--auto", "--digits", "--clear", "--out"]),
                       ("predict", ["--evals", "--seed", "--out", "--relabel", "--digits",
                                    "--force", "--dask", "--workers", "2**63"])):
        with pytest.raises(SystemExit) as exc:
            run(["repertoire", sub, "--help"])
        assert exc.value.code == 0
        out = capsys.readouterr().out
        for f in flags:
            assert f in out


def test_standalone_main(pubfile: Path, capsys) -> None:
    assert main(["info", str(pubfile)]) == 0
    assert main(["info", str(pubfile) + ".nope"]) == 2
    r = subprocess.run([sys.executable, "-m", "repertoires.cli_repertoire", "info",
                        str(pubfile)], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "frontiers2020" in r.stdout


SCHEMA1 = REPO / "tests" / "data" / "repertoire-schema1.npz"


def test_predict(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """predict adds the block in place (same id), says what it did, skips a repeat, writes
    --out, relabels with --relabel, and info shows the predictions."""
    f = tmp_path / "r.npz"
    shutil.copy(SCHEMA1, f)
    before = Repertoire.load(f)
    assert run(["repertoire", "info", str(f)]) == 0
    assert "predictions:  none" in capsys.readouterr().out
    assert run(["repertoire", "predict", str(f), "--evals", "4", "--seed", "2"]) == 0
    out, err = capsys.readouterr()
    assert "predictions for 24 elites x 4 simulations (seed 2)" in out
    assert f"id 0x{before.repertoire_id:06x} unchanged" in out
    assert "fewer than 100" in err  # a note, not an error
    rep = Repertoire.load(f)
    assert rep.repertoire_id == before.repertoire_id and rep.labels == before.labels
    assert rep.predictions.seed == 2 and set(rep.predictions.evals.tolist()) == {4}
    assert not list(tmp_path.glob(".*predicting*"))  # the checkpoint is gone
    assert run(["repertoire", "info", str(f)]) == 0
    info = capsys.readouterr().out
    assert "predictions:  4 simulations per elite, seed 2 (simulation seed 2**63 + 2)" in info
    assert "wide bands:" in info and "predicted mean [q10-q90] of one flight" in info
    el = rep[next(iter(rep.labels))]
    p = el.prediction
    assert f"E {p.mean[0]:.2f} [{p.q10[0]:.2f}-{p.q90[0]:.2f}]" in info
    # the same request again: nothing to simulate
    stamp = f.read_bytes()
    assert run(["repertoire", "predict", str(f), "--evals", "4", "--seed", "2"]) == 0
    assert "nothing to do" in capsys.readouterr().out and f.read_bytes() == stamp
    # --out, --relabel: automatic labels follow the prediction means, manual ones stay
    assert run(["repertoire", "label", str(f), "MINE=" + ",".join(map(str, el.cell))]) == 0
    g = tmp_path / "g.npz"
    assert run(["repertoire", "predict", str(f), "--evals", "4", "--seed", "2", "--force",
                "--relabel", "--out", str(g)]) == 0
    moved = capsys.readouterr().out
    relab = Repertoire.load(g)
    assert relab.labels["MINE"] == el.cell and relab.predictions.same_as(rep.predictions)
    from repertoires.labels import auto_labels

    want = auto_labels(relab.with_labels({k: None for k in relab.labels if k != "MINE"}),
                       keep_existing=True)
    assert {k: c for k, c in relab.labels.items() if k != "MINE"} == want
    assert ("moved" in moved) == (relab.labels != Repertoire.load(f).labels)


def test_predict_bad_input_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"PK nothing")
    f = tmp_path / "r.npz"
    shutil.copy(SCHEMA1, f)
    for argv in (["predict", str(junk)], ["predict", str(tmp_path / "missing.npz")],
                 ["predict", str(f), "--seed", str(2**63)],
                 ["predict", str(f), "--relabel", "--digits", "x"]):
        capsys.readouterr()
        assert run(["repertoire", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("mfswarm repertoire: error: ") and err.count("\n") == 1, err
    assert f.read_bytes() == SCHEMA1.read_bytes()
    with pytest.raises(SystemExit):
        run(["repertoire", "predict", str(f), "--evals", "0"])
