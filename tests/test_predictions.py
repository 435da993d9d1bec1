"""Single-flight predictions: the file's prediction block, its validation, older files, the
random-stream domain, determinism and resuming of ``predict``, labels from prediction means."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_repertoire import _rewrite, make_rep  # tests/ is on sys.path (rootdir)

from onboard.repfile import PREDICTION_FIELDS, read_flight_repertoire
from repertoires import predictions as pr
from repertoires.backends import LocalBackend, ProcessBackend
from repertoires.evolve import generation_seed
from repertoires.labels import auto_labels
from repertoires.repertoire import (
    SCHEMA_VERSION,
    WIDE_BAND_FRACTION,
    Predictions,
    Repertoire,
    RepertoireError,
)
from sim.evaluate import evaluate

ROOT = Path(__file__).resolve().parents[1]
#: Written by the schema-1 code (mfswarm before predictions, commit 3aeefc6): 24 random elites
#: of the default scenario with 11 automatic labels, id 0xaf95f5.
SCHEMA1 = ROOT / "tests" / "data" / "repertoire-schema1.npz"


@pytest.fixture(scope="module")
def small_rep() -> Repertoire:
    return Repertoire.load(SCHEMA1)


@pytest.fixture(scope="module")
def predicted(small_rep: Repertoire) -> Repertoire:
    return pr.add_predictions(small_rep, evals=12, seed=3)


def _set(line: str, j: int, value: str) -> str:
    cells = line.split(",")
    cells[j] = value
    return ",".join(cells)


def block(n: int, rng: np.random.Generator | None = None, **change: object) -> Predictions:
    rng = rng or np.random.default_rng(0)
    q10 = rng.uniform(0.0, 0.4, (n, 3))
    q90 = q10 + rng.uniform(0.0, 0.4, (n, 3))
    args: dict[str, object] = dict(mean=(q10 + q90) / 2, q10=q10, q90=q90,
                                   evals=np.full(n, 100), seed=7)
    args.update(change)
    return Predictions(**args)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------ file format


def test_schema1_file_still_loads(small_rep: Repertoire, tmp_path: Path) -> None:
    with np.load(SCHEMA1) as z:
        assert int(z["schema_version"]) == 1 and not set(PREDICTION_FIELDS) & set(z.files)
    assert small_rep.predictions is None and small_rep.wide_bands is None
    assert small_rep.repertoire_id == 0xAF95F5 and len(small_rep.labels) == 11
    assert all(el.prediction is None for el in small_rep)
    np.testing.assert_array_equal(small_rep.expected_descriptors, small_rep.elites.descriptor)
    flight = read_flight_repertoire(SCHEMA1)
    assert flight.repertoire_id == 0xAF95F5
    # written again: the current schema, the same id
    p = small_rep.save(tmp_path / "again.npz")
    with np.load(p) as z:
        assert int(z["schema_version"]) == SCHEMA_VERSION == 2
    assert Repertoire.load(p) == small_rep


def test_round_trip_with_predictions_keeps_the_id(predicted: Repertoire, small_rep: Repertoire,
                                                  tmp_path: Path) -> None:
    assert predicted.repertoire_id == small_rep.repertoire_id  # predictions are not in the id
    assert predicted != small_rep  # but they are part of the content compared by ==
    p = predicted.save(tmp_path / "p.npz")
    back = Repertoire.load(p)
    assert back == predicted
    assert back.predictions.same_as(predicted.predictions)
    with np.load(p) as z:
        assert set(PREDICTION_FIELDS) <= set(z.files)
        assert z["prediction_mean"].shape == (24, 3) and z["prediction_evals"].dtype == np.int64
        assert int(z["prediction_seed"]) == 3 and z["prediction_seed"].shape == ()
    # the drone reads it, with the same id as the file without predictions
    assert read_flight_repertoire(p).repertoire_id == small_rep.repertoire_id
    # CSV: the block round-trips exactly
    csv = predicted.to_csv(tmp_path / "p.csv")
    text = csv.read_text()
    header = text.splitlines()[4].split(",")
    assert header[-2:] == ["pred_evals", "pred_seed"] and "pred_q90_localization" in header
    again = Repertoire.from_csv(csv)
    assert again == predicted
    # without its comment lines (a plain table) the block is still all there
    plain = tmp_path / "plain.csv"
    plain.write_text("\n".join(x for x in text.splitlines() if not x.startswith("#")) + "\n")
    assert Repertoire.from_csv(plain, scenario="default").predictions.same_as(
        predicted.predictions)
    # a CSV without them imports without predictions; a partial one is refused
    assert Repertoire.from_csv(small_rep.to_csv(tmp_path / "n.csv")).predictions is None
    lines = text.splitlines()
    j = header.index("pred_q10_network")
    cut = [",".join(c for k, c in enumerate(line.split(",")) if k != j) for line in lines[4:]]
    (tmp_path / "partial.csv").write_text("\n".join(lines[:4] + cut) + "\n")
    with pytest.raises(RepertoireError, match="incomplete prediction block.*pred_q10_network"):
        Repertoire.from_csv(tmp_path / "partial.csv")
    two = lines[:5] + [lines[5].rsplit(",", 1)[0] + ",4"] + lines[6:]
    (tmp_path / "twoseeds.csv").write_text("\n".join(two) + "\n")
    with pytest.raises(RepertoireError, match="pred_seed: one prediction block has one seed"):
        Repertoire.from_csv(tmp_path / "twoseeds.csv")
    bad = lines[:5] + [_set(lines[5], header.index("pred_evals"), "0")] + lines[6:]
    (tmp_path / "zero.csv").write_text("\n".join(bad) + "\n")
    with pytest.raises(RepertoireError, match="zero.csv: prediction_evals: must be >= 1"):
        Repertoire.from_csv(tmp_path / "zero.csv")


def test_predictions_follow_the_elites(predicted: Repertoire, small_rep: Repertoire) -> None:
    p = predicted.predictions
    e = predicted.elites
    for i, el in enumerate(predicted):
        assert el.prediction is not None and el.prediction.evals == 12
        np.testing.assert_array_equal(el.prediction.mean, p.mean[i])
        np.testing.assert_array_equal(el.expected, p.mean[i])
    np.testing.assert_array_equal(predicted.expected_descriptors, p.mean)
    # labels and provenance changes keep the block; with_predictions(None) drops it
    lab = predicted.with_labels({"X1": tuple(int(c) for c in e.cells[0])})
    assert lab.predictions.same_as(p)
    assert predicted.with_predictions(None) == small_rep.with_provenance(predicted.provenance)
    # given in another row order, the block is sorted with the elites
    rev = np.arange(len(e))[::-1]
    shuffled = Repertoire(scenario=predicted.scenario, index=e.index[rev], genome=e.genome[rev],
                          descriptor_mean=e.descriptor[rev], descriptor_std=e.descriptor_std[rev],
                          fitness=e.fitness[rev], n_evals=e.n_evals[rev], labels=e.label[rev],
                          provenance=predicted.provenance, predictions=p.take(rev))
    assert shuffled == predicted
    extra = predicted.provenance.extra["predictions"]
    assert extra["evals"] == 12 and extra["seed"] == 3 and extra["simulation_seed"] == "2**63 + 3"


def test_empty_repertoire_with_predictions(tmp_path: Path) -> None:
    from mfbase.scenario import Scenario
    from repertoires.cli_repertoire import format_info

    empty = Repertoire(scenario=Scenario.load("default"), index=np.zeros(0, int),
                       genome=np.zeros((0, 32)), descriptor_mean=np.zeros((0, 3)),
                       fitness=np.zeros(0), n_evals=np.zeros(0, int))
    rep = pr.add_predictions(empty, evals=3)
    assert len(rep.predictions) == 0 and rep.wide_bands.shape == (0, 3)
    assert Repertoire.load(rep.save(tmp_path / "e.npz")) == rep
    assert "predictions:  no elites" in format_info(rep)


def test_wide_bands_are_a_third_of_the_axis(small_rep: Repertoire) -> None:
    n = len(small_rep)
    q10 = np.full((n, 3), 0.2)
    q90 = q10.copy()
    q90[0, 1] = 0.2 + WIDE_BAND_FRACTION + 1e-9   # just wider than a third of [0, 1]
    q90[1, 2] = 0.2 + WIDE_BAND_FRACTION - 1e-9   # just narrower
    rep = small_rep.with_predictions(Predictions(mean=q10, q10=q10, q90=q90,
                                                 evals=np.full(n, 100), seed=0))
    wide = rep.wide_bands
    assert wide.shape == (n, 3) and wide.sum() == 1 and wide[0, 1]
    assert rep.flat(int(rep.elites.index[0])).prediction.wide.tolist() == [False, True, False]


# ------------------------------------------------------------------------------ validation


@pytest.mark.parametrize("change, match", [
    (dict(mean=np.zeros((24, 2))), "prediction_mean: expected shape"),
    (dict(mean=np.zeros(24)), "prediction_mean: expected 2-D"),
    (dict(q10=np.zeros((23, 3))), "prediction_q10: expected shape"),
    (dict(q90=np.zeros((24, 4))), "prediction_q90: expected shape"),
    (dict(evals=np.full(23, 100)), "prediction_evals: expected shape"),
    (dict(evals=np.full((24, 1), 100)), "prediction_evals: expected 1-D"),
    (dict(evals=np.full(24, 100.0)), "prediction_evals: expected integers"),
    (dict(mean=np.full((24, 3), np.nan)), "prediction_mean: contains NaN"),
    (dict(q10=np.full((24, 3), -np.inf)), "prediction_q10: contains NaN or infinite"),
    (dict(q90=np.full((24, 3), np.inf)), "prediction_q90: contains NaN or infinite"),
    (dict(mean=np.full((24, 3), -0.1)), "prediction_mean: elite 0 exploration .* negative"),
    (dict(q10=np.full((24, 3), 0.95)), "q10 .* > q90"),
    (dict(evals=np.zeros(24, dtype=int)), "prediction_evals: must be >= 1"),
    (dict(evals=np.full(24, -3)), "prediction_evals: must be >= 1"),
    (dict(seed=-1), "prediction_seed"),
    (dict(seed=2**63), "prediction_seed"),
    (dict(seed=1.5), "prediction_seed"),
    (dict(seed=np.zeros(2, dtype=np.int64)), "prediction_seed: expected a 0-d integer"),
])
def test_block_validation_names_the_field(change: dict, match: str) -> None:
    with pytest.raises(RepertoireError, match=match):
        block(24, **change)


def test_block_of_another_size_is_refused(small_rep: Repertoire) -> None:
    with pytest.raises(RepertoireError, match="prediction_mean: the prediction block has 23 rows "
                                              "for 24 elites"):
        small_rep.with_predictions(block(23))
    with pytest.raises(RepertoireError, match="predictions: expected a Predictions"):
        small_rep.with_predictions({"mean": 1})  # type: ignore[arg-type]


def test_mean_outside_the_band_is_not_an_error(small_rep: Repertoire) -> None:
    """A skewed single-flight distribution puts the mean outside q10-q90: 92 of 100 flights at
    0.2 and 8 at 0.9 give q10 = q90 = 0.2 and a mean of 0.256. That is data, not corruption."""
    x = np.full((24, 100, 3), 0.2)
    x[:, :8, :] = 0.9
    p = pr.summarize_predictions(x, seed=0)
    assert np.all(p.q10 == 0.2) and np.all(p.q90 == 0.2)
    assert np.allclose(p.mean, 0.256)
    assert small_rep.with_predictions(p).predictions.same_as(p)


@pytest.mark.parametrize("field", PREDICTION_FIELDS)
def test_file_with_a_partial_block_is_refused(predicted: Repertoire, tmp_path: Path,
                                              field: str) -> None:
    p = predicted.save(tmp_path / "p.npz")
    bad = tmp_path / "partial.npz"
    _rewrite(p, bad, drop=field)
    with pytest.raises(RepertoireError, match=f"partial\\.npz: incomplete prediction block: .*"
                                              f"not {field}"):
        Repertoire.load(bad)
    # the drone does not use predictions: its copy of the genomes is still the same repertoire
    assert read_flight_repertoire(bad).repertoire_id == predicted.repertoire_id


@pytest.mark.parametrize("field, value, match", [
    ("prediction_mean", np.zeros((24, 2)), "prediction_mean: expected shape"),
    ("prediction_q10", np.full((24, 3), np.nan), "prediction_q10: contains NaN"),
    ("prediction_q90", np.zeros((24, 3)), "prediction_q10 / prediction_q90: elite 0 .* q10 "
                                          r"0\.\d+ > q90 0\.0"),
    ("prediction_evals", np.zeros(24, dtype=np.int64), "prediction_evals: must be >= 1"),
    ("prediction_evals", np.full(20, 100, dtype=np.int64), "prediction_evals: expected shape"),
    ("prediction_seed", np.array("zero"), "prediction_seed: expected a 0-d integer"),
    ("prediction_mean", np.zeros((20, 3)), "prediction_q10: expected shape"),
])
def test_file_with_a_corrupt_block_is_refused(predicted: Repertoire, tmp_path: Path, field: str,
                                              value: np.ndarray, match: str) -> None:
    p = predicted.save(tmp_path / "p.npz")
    bad = tmp_path / "corrupt.npz"
    _rewrite(p, bad, replace={field: value})
    with pytest.raises(RepertoireError, match=f"corrupt\\.npz: {match}.*repertoire predict"):
        Repertoire.load(bad)


# ------------------------------------------------------------------------------ computing


def test_predict_is_the_documented_simulations(small_rep: Repertoire) -> None:
    """mean / q10 / q90 are the mean and numpy quantiles of simulations (2**63 + seed, row, e)."""
    pred = pr.predict(small_rep, evals=12, seed=3)
    ev = evaluate(np.array(small_rep.elites.genome), small_rep.scenario, evals=12,
                  seed=2**63 + 3)
    np.testing.assert_array_equal(pred.mean, ev.descriptors)
    np.testing.assert_array_equal(pred.q10, np.quantile(ev.per_eval, 0.1, axis=1))
    np.testing.assert_array_equal(pred.q90, np.quantile(ev.per_eval, 0.9, axis=1))
    assert pred.evals.tolist() == [12] * 24 and pred.seed == 3
    # deterministic, and prefix-consistent: the first R of N simulations are the R-prediction
    again = pr.predict(small_rep, evals=5, seed=3)
    np.testing.assert_array_equal(again.mean, ev.per_eval[:, :5].mean(axis=1))
    # another seed, other streams
    assert not np.array_equal(pr.predict(small_rep, evals=12, seed=4).mean, pred.mean)


def test_prediction_simulations_give_the_block_and_the_refiling(small_rep: Repertoire) -> None:
    """One set of prediction simulations is both the block (what predict summarises) and a
    re-evaluation with seed 2**63 + seed (what bench_noise re-files the shipped run by)."""
    from repertoires.reevaluate import reevaluate, refile_by_simulations

    sims = pr.predict_simulations(small_rep, evals=6, seed=3)
    assert sims.shape == (24, 6, 3)
    pred = pr.predict(small_rep, evals=6, seed=3)
    summ = pr.summarize_predictions(sims, 3)
    for f in ("mean", "q10", "q90", "evals"):
        np.testing.assert_array_equal(getattr(summ, f), getattr(pred, f))
    new, report = refile_by_simulations(small_rep, sims, pr.simulation_seed(3))
    ref, ref_report = reevaluate(small_rep, 6, seed=pr.simulation_seed(3))
    assert report == ref_report and new.repertoire_id == ref.repertoire_id
    np.testing.assert_array_equal(new.elites.descriptor, ref.elites.descriptor)
    with pytest.raises(ValueError, match=r"\(24, evals, 3\)"):
        refile_by_simulations(small_rep, sims[:5], 0)


def test_predict_same_on_worker_processes(small_rep: Repertoire) -> None:
    backend = ProcessBackend(small_rep.scenario, 2)
    try:
        a = pr.predict(small_rep, evals=4, seed=1, backend=backend)
    finally:
        backend.close()
    b = pr.predict(small_rep, evals=4, seed=1, backend=LocalBackend(small_rep.scenario))
    assert a.same_as(b)


class _Dies:
    """A backend that fails after ``ok`` calls (a killed run)."""

    def __init__(self, scn, ok: int) -> None:  # noqa: ANN001
        self.inner = LocalBackend(scn)
        self.ok = ok
        self.description = "dies"

    def evaluate(self, *a, **kw):  # noqa: ANN002, ANN003, ANN201
        if self.ok == 0:
            raise KeyboardInterrupt
        self.ok -= 1
        return self.inner.evaluate(*a, **kw)

    def close(self) -> None:
        pass


def test_predict_resumes_from_its_checkpoint(small_rep: Repertoire, tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(pr, "SLICE_ROWS", 5)
    ckpt = tmp_path / "c.npz"
    with pytest.raises(KeyboardInterrupt):
        pr.predict(small_rep, evals=6, seed=2, backend=_Dies(small_rep.scenario, 3),
                   checkpoint=ckpt)
    with np.load(ckpt) as z:
        assert z["per_eval"].shape == (15, 6, 3)
    resumed: list[int] = []
    got = pr.predict(small_rep, evals=6, seed=2, checkpoint=ckpt, on_resume=resumed.append)
    assert resumed == [15] and not ckpt.exists()
    assert got.same_as(pr.predict(small_rep, evals=6, seed=2))
    # a checkpoint of another run (seed) is not used
    with pytest.raises(KeyboardInterrupt):
        pr.predict(small_rep, evals=6, seed=2, backend=_Dies(small_rep.scenario, 1),
                   checkpoint=ckpt)
    resumed.clear()
    other = pr.predict(small_rep, evals=6, seed=9, checkpoint=ckpt, on_resume=resumed.append)
    assert resumed == [0] and other.same_as(pr.predict(small_rep, evals=6, seed=9))
    ckpt.write_bytes(b"garbage")
    with pytest.raises(RepertoireError, match="prediction checkpoint .* delete it"):
        pr.predict(small_rep, evals=6, seed=9, checkpoint=ckpt)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**63 - 1), master=st.integers(0, 2**32), gen=st.integers(0, 10**4))
def test_prediction_seeds_never_meet_evolution_seeds(seed: int, master: int, gen: int) -> None:
    """Every prediction simulation seed is >= 2**63; every evolution generation seed < 2**32."""
    assert pr.simulation_seed(seed) >= 2**63 > 2**32 > generation_seed(master, gen)


def test_bad_evals_and_seed(small_rep: Repertoire) -> None:
    for bad in (0, -1, 2.5, True):
        with pytest.raises(RepertoireError, match="--evals"):
            pr.predict(small_rep, evals=bad)  # type: ignore[arg-type]
    for bad in (-1, 2**63, 1.0):
        with pytest.raises(RepertoireError, match="--seed"):
            pr.predict(small_rep, evals=1, seed=bad)  # type: ignore[arg-type]


# ------------------------------------------------------------------------------ labels


def test_auto_labels_follow_the_prediction_means() -> None:
    """An elite that evolution filed at the low-exploration edge but that flies high gets the
    H label once predictions say so."""
    rep = make_rep(n=40, seed=4)
    before = auto_labels(rep)
    lll = rep.cell(before["LLL"])
    hhh = rep.cell(before["HHH"])
    mean = np.array(rep.elites.descriptor)
    i, j = (int(np.flatnonzero(rep.elites.index == x.index)[0]) for x in (lll, hhh))
    mean[[i, j]] = mean[[j, i]]  # the two corner elites fly each other's behaviour
    pred = Predictions(mean=mean, q10=mean * 0.9, q90=mean * 1.1, evals=np.full(40, 100), seed=0)
    after = auto_labels(rep.with_predictions(pred))
    assert after["LLL"] == hhh.cell and after["HHH"] == lll.cell


# ------------------------------------------------------------------------------ the bench


def _bench():  # noqa: ANN202
    import importlib.util

    spec = importlib.util.spec_from_file_location("bench_predictions",
                                                  ROOT / "bench" / "bench_predictions.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def test_bench_checks_the_file_and_its_in_memory_predictions_are_the_files(
        small_rep: Repertoire, predicted: Repertoire, tmp_path: Path) -> None:
    bench = _bench()
    rows = np.array([3, 0, 17])
    got = bench.labelled_predictions(small_rep, rows, 12, 3)
    assert got.same_as(predicted.predictions.take(rows))  # what `predict` stored for them
    f = predicted.save(tmp_path / "p.npz")
    out = tmp_path / "r.json"
    entry = bench.run(f, runs=6, seed=1, result=out)
    assert entry["labelled_primitives"] == len(predicted.labels) == 11
    import json

    data = json.loads(out.read_text())["repertoires"]["p.npz"]
    assert data["repertoire_id"] == f"0x{predicted.repertoire_id:06x}"
    r0 = data["primitives"][0]
    el = predicted[r0["label"]]
    x = evaluate(np.array(el.genome[None]), predicted.scenario, evals=6,
                 seed=2**62 + 1,
                 first_index=int(np.flatnonzero(predicted.elites.index == el.index)[0])).per_eval[0]
    np.testing.assert_allclose(r0["fresh_mean"], x.mean(axis=0).round(4))
    inside = ((x >= el.prediction.q10) & (x <= el.prediction.q90)).mean(axis=0)
    np.testing.assert_allclose(r0["inside_band"], inside.round(4))
    np.testing.assert_allclose(r0["below_q10"], (x < el.prediction.q10).mean(axis=0).round(4))
    np.testing.assert_allclose(r0["at_or_above_q90"],
                               (x >= el.prediction.q90).mean(axis=0).round(4))
    assert len(r0["quantiles_ok"]) == len(r0["band_goal_reachable"]) == 3
    with pytest.raises(SystemExit):
        bench.run(SCHEMA1, runs=2, result=None)  # no predictions, no --predict


def test_bench_says_when_no_band_can_hold_70_to_90_percent() -> None:
    """A lattice-valued descriptor: 93 % of runs at 0 and 7 % at 1/9 leave no interval with
    70-90 % of the runs (any interval holds 0, 7, 93 or 100 %); with three values one can be
    found, the one nearest 80 %; a continuous sample always has one."""
    reachable = _bench().reachable_band
    assert reachable(np.array([0.0] * 93 + [1 / 9] * 7)) is None
    assert reachable(np.array([0.0] * 50 + [1 / 9] * 35 + [2 / 9] * 15)) == [0.0, 0.1111, 0.85]
    a, b, share = reachable(np.random.default_rng(0).uniform(size=200))
    assert a < b and share == 0.8
