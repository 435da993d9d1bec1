"""Re-evaluation (the paper's Table 1 procedure): retained counts, re-filing, CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from test_evolve import BUDGET, small  # tests/ is on sys.path (rootdir)

from repertoires.backends import LocalBackend
from repertoires.cli_evolve import main
from repertoires.evolve import evolve
from repertoires.reevaluate import reevaluate
from repertoires.repertoire import Repertoire


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("reev") / "run"
    evolve(d, small(), progress=False, figure=False, **dict(BUDGET, evals=1))
    return d / "repertoire.npz"


def test_reevaluate_refiles_and_counts(run: Path) -> None:
    rep = Repertoire.load(run)
    new, report = reevaluate(rep, 4, seed=3)
    e = rep.elites
    assert report.elites_before == len(rep) and report.elites_after == len(new)
    assert 0 <= report.retained <= len(rep) and len(new) <= len(rep)
    # brute force: the re-filed archive is the fittest (first on ties) per new cell
    res = LocalBackend(rep.scenario).evaluate(np.asarray(e.genome), 4, 3)
    cells = rep.scenario.archive.flat_index(rep.scenario.archive.index_of(res.descriptors))
    assert report.retained == int(np.sum(cells == e.index))
    best: dict[int, int] = {}
    for i, c in enumerate(cells.tolist()):
        if c not in best or e.fitness[i] > e.fitness[best[c]]:
            best[c] = i
    assert sorted(best) == new.elites.index.tolist()
    rows = [best[c] for c in sorted(best)]
    np.testing.assert_array_equal(new.elites.genome, e.genome[rows])
    np.testing.assert_array_equal(new.elites.descriptor, res.descriptors[rows])
    np.testing.assert_array_equal(new.elites.descriptor_std, res.descriptor_std[rows])
    assert set(new.elites.n_evals.tolist()) == {4}
    assert report.qd_after == pytest.approx(float(np.sum(e.fitness[rows])))
    assert report.qd_after <= report.qd_before + 1e-12
    assert new.provenance.extra["reevaluation"]["retained"] == report.retained
    # noise: a 1-evaluation repertoire loses elites when re-evaluated (paper Table 1)
    assert report.retained < len(rep)
    again, rep2 = reevaluate(rep, 4, seed=3, progress=True)  # in slices: same streams
    assert again.repertoire_id == new.repertoire_id and rep2 == report


def test_reevaluate_cli(run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r20.npz"
    assert main(["reevaluate", str(run), "--evals", "3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "retained:" in text and "QD-score:" in text and "corrected" in text
    rep = Repertoire.load(out)
    assert set(rep.elites.n_evals.tolist()) == {3}
    assert main(["reevaluate", str(run), "--evals", "3", "--out", str(run)]) == 2
    assert "input file" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"nope")
    assert main(["reevaluate", str(bad), "--evals", "3", "--out", str(tmp_path / "x.npz")]) == 2
    assert capsys.readouterr().err.startswith("mfswarm reevaluate: error:")
