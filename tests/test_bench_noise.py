"""bench/bench_noise.py at a tiny budget: the Table 1 figures are the re-evaluation's, the fresh
simulations are reused, and ``--ship`` writes the run with the block of those same simulations."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from test_evolve import small  # tests/ is on sys.path (rootdir)

from repertoires.labels import refresh_auto_labels
from repertoires.predictions import add_predictions, simulation_seed
from repertoires.reevaluate import reevaluate
from repertoires.repertoire import Repertoire

ROOT = Path(__file__).resolve().parents[1]
BUDGET = (20, 20, 2, 5)  # init, batch, generations, evals
SPEC = "archive-sampling:final_share=0.3"


def _bench():  # noqa: ANN202
    spec = importlib.util.spec_from_file_location("bench_noise", ROOT / "bench" / "bench_noise.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("bench_noise")


@pytest.mark.parametrize("spec", ["plain", SPEC])
def test_entry_is_the_prediction_seed_reevaluation(work: Path, spec: str) -> None:
    bench = _bench()
    kw = dict(scenario=small(), budget=BUDGET, seed=2, refile=4, refile_seed=0, work=work,
              progress=False)
    row = bench.run_one(spec, **kw)
    rep = Repertoire.load(Path(row["run_dir"]) / "repertoire.npz")
    new, report = reevaluate(rep, 4, seed=simulation_seed(0))
    assert row["elites_before"] == len(rep) == report.elites_before
    assert row["elites_after"] == len(new) == report.elites_after
    assert row["retained"] == report.retained
    assert row["reproducibility_pct"] == round(100 * len(new) / len(rep), 2)
    assert row["qd_after"] == round(new.qd_score, 3)
    assert row["coverage_after_pct"] == round(100 * new.coverage, 3)
    assert row["simulations"] == row["budget_simulations"] == (20 + 20 * 2) * 5
    sh = row["split_half"]
    assert sh["half_simulations"] == 2
    assert 1 <= sh["elites_second_half"] <= sh["elites_first_half"] <= len(rep)
    # each filing keeps a subset of the genomes before it, one per cell
    assert 0 < sh["qd_second_half"] <= sh["qd_first_half"] <= round(rep.qd_score, 3)
    assert row["commit"] and row["evolve_load_average_1min"]["samples"] >= 1
    # a second call reuses the run and its fresh simulations (nothing simulated again)
    sims = Path(row["run_dir"]).parent / "refile4_pred0.npz"
    stamp = sims.stat().st_mtime_ns
    again = bench.run_one(spec, **kw)
    assert sims.stat().st_mtime_ns == stamp
    assert {k: v for k, v in again.items() if k != "evolve_load_average_1min"} == {
        k: v for k, v in row.items() if k != "evolve_load_average_1min"}


def test_ship_is_the_run_with_its_refiling_simulations_as_predictions(work: Path) -> None:
    bench = _bench()
    bench.run_one(SPEC, scenario=small(), budget=BUDGET, seed=2, refile=4, refile_seed=0,
                  work=work, progress=False)
    out = work / "shipped.npz"
    line = bench.ship(SPEC, work=work, refile=4, refile_seed=0, out=out)
    assert "elites" in line
    shipped = Repertoire.load(out)
    run = Repertoire.load(work / bench._label_dir(SPEC) / "run" / "repertoire.npz")
    assert shipped.repertoire_id == run.repertoire_id
    ref = add_predictions(run, evals=4, seed=0).predictions
    for f in ("mean", "q10", "q90", "evals"):
        np.testing.assert_array_equal(getattr(shipped.predictions, f), getattr(ref, f))
    assert shipped.labels and not refresh_auto_labels(shipped)[1]  # labels by prediction means
    with pytest.raises(SystemExit, match="does not exist"):
        bench.ship("deep-grid", work=work, refile=4, refile_seed=0, out=work / "no.npz")
