"""Re-evaluation (the paper's Table 1 procedure): retained counts, re-filing, CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from test_evolve import BUDGET, small  # tests/ is on sys.path (rootdir)

from mfbase.errors import MfswarmError
from repertoires.backends import LocalBackend
from repertoires.cli_evolve import main
from repertoires.evolve import evolve
from repertoires.reevaluate import reevaluate, reevaluate_many
from repertoires.repertoire import Repertoire
from sim.evaluate import evaluate, summarize_evals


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


def test_fewer_evaluations_are_a_prefix_of_more(run: Path) -> None:
    """Simulation (b, e) does not depend on the number of evaluations: the first R of N
    simulations summarise to exactly the R-evaluation result (what reevaluate_many relies on)."""
    rep = Repertoire.load(run)
    g = np.array(rep.elites.genome[:3])
    few, many = evaluate(g, rep.scenario, 3, seed=7), evaluate(g, rep.scenario, 6, seed=7)
    np.testing.assert_array_equal(many.per_eval[:, :3], few.per_eval)
    mean, std = summarize_evals(many.per_eval[:, :3])
    np.testing.assert_array_equal(mean, few.descriptors)
    np.testing.assert_array_equal(std, few.descriptor_std)
    assert not np.array_equal(many.descriptors, few.descriptors)  # more simulations differ
    with pytest.raises(ValueError, match="per_eval"):
        summarize_evals(np.zeros((2, 0, 3)))


def test_reevaluate_many_equals_separate_reevaluations(run: Path) -> None:
    rep = Repertoire.load(run)
    both = reevaluate_many(rep, (2, 5, 3), seed=3)
    assert [r.evals for _, r in both] == [2, 5, 3]
    for R, (new, report) in zip((2, 5, 3), both, strict=True):
        alone, alone_report = reevaluate(rep, R, seed=3)
        assert new.repertoire_id == alone.repertoire_id and report == alone_report
    with pytest.raises(MfswarmError, match="positive integer"):
        reevaluate_many(rep, (2, 0))
    with pytest.raises(MfswarmError, match="at least one"):
        reevaluate_many(rep, ())


def test_reevaluate_cli(run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "r20.npz"
    assert main(["reevaluate", str(run), "--evals", "3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "retained:" in text and "QD-score:" in text and "corrected" in text
    rep = Repertoire.load(out)
    assert set(rep.elites.n_evals.tolist()) == {3}
    assert main(["reevaluate", str(run), "--evals", "3", "--out", str(run)]) == 2
    assert "input file" in capsys.readouterr().err
    # several counts in one run, one file each, identical to separate runs
    pattern = str(tmp_path / "r{evals}.npz")
    assert main(["reevaluate", str(run), "--evals", "3,2", "--out", pattern, "--json"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [json.loads(x)["evals"] for x in lines] == [3, 2]
    assert Repertoire.load(tmp_path / "r3.npz").repertoire_id == rep.repertoire_id
    assert main(["reevaluate", str(run), "--evals", "3,2", "--out", str(out)]) == 2
    assert "{evals}" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["reevaluate", str(run), "--evals", "3,3", "--out", pattern])
    assert "repeated" in capsys.readouterr().err
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"nope")
    assert main(["reevaluate", str(bad), "--evals", "3", "--out", str(tmp_path / "x.npz")]) == 2
    assert capsys.readouterr().err.startswith("mfswarm reevaluate: error:")
