"""The published FFI 2020 repertoire: conversion, shipped copy, automatic labels.

These tests read the CSV shipped in the repository, ``repertoires/data/ffi2020_repertoire.csv``
(or ``$MFSWARM_PUBLISHED_CSV``); they fail, not skip, if it is missing. Nothing here may read
outside the repository: a user's clone has nothing beside it.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from mfbase.scenario import Scenario
from repertoires import Repertoire, RepertoireError, load_published
from repertoires.labels import LEVELS, apply_auto_labels, auto_labels
from repertoires.published import (
    N_PUBLISHED,
    SHIPPED_NPZ,
    load_shipped,
    published_csv_path,
    published_genomes,
)


@pytest.fixture(scope="module")
def csv_rows() -> tuple[list[str], np.ndarray]:
    with published_csv_path().open(newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array(rows[1:], dtype=np.float64)


@pytest.fixture(scope="module")
def pub() -> Repertoire:
    return load_published()


def test_every_published_cell_is_reproduced(csv_rows, pub: Repertoire) -> None:
    header, a = csv_rows
    assert header[:7] == ["i_expl", "i_loc", "i_net", "exploration", "network", "localization",
                          "fitness"]
    assert a.shape == (N_PUBLISHED, 39)
    scn = Scenario.load("frontiers2020")
    assert scn.archive.dims == (11, 101, 11)
    orig = a[:, 0:3].astype(np.int64)  # i_expl, i_loc, i_net
    desc = a[:, 3:6]  # exploration, network, localization
    cells = scn.archive.index_of(desc)
    assert np.array_equal(cells, orig[:, [0, 2, 1]])  # all 2742
    # and the repertoire holds exactly those cells, with the CSV's numbers bit for bit
    assert len(pub) == N_PUBLISHED
    order = np.argsort(scn.archive.flat_index(orig[:, [0, 2, 1]]))
    e = pub.elites
    assert np.array_equal(e.cells, orig[order][:, [0, 2, 1]])
    assert np.array_equal(e.descriptor, desc[order])
    assert np.array_equal(e.genome, a[order, 7:])
    assert np.array_equal(e.fitness, a[order, 6])
    assert np.all(e.n_evals == 5) and np.all(np.isnan(e.descriptor_std))


def test_fitness_formula_matches(csv_rows) -> None:
    _, a = csv_rows
    g = a[:, 7:]
    f = 2.0 / (1.0 + np.sqrt(np.sum(g[:, :8] ** 2, axis=1)) + np.sqrt(np.sum(g[:, 8:16] ** 2,
                                                                              axis=1)))
    assert np.max(np.abs(f - a[:, 6])) <= 2.3e-16


def test_published_figures(pub: Repertoire) -> None:
    assert pub.scenario.name == "frontiers2020"
    assert pub.coverage == pytest.approx(2742 / 12221)
    assert pub.qd_score == pytest.approx(1311.3, abs=0.05)
    e = pub.elites
    assert e.cells[:, 0].min() == 0 and e.cells[:, 0].max() == 8
    assert e.cells[:, 1].min() == 19 and e.cells[:, 1].max() == 100
    assert e.cells[:, 2].min() == 1 and e.cells[:, 2].max() == 9
    assert int(np.sum(e.descriptor[:, 1] == 1.0)) == 10
    p = pub.provenance
    assert "7f76d27" in p.software_version and "7f76d27" in p.source
    assert "Engebraaten" in p.source and "8 evolutionary runs" in p.source
    assert p.budget["runs"] == 8 and p.budget["evals"] == 5


def test_shipped_file_equals_fresh_conversion(pub: Repertoire) -> None:
    """The shipped file is the conversion of the CSV plus its prediction block (100 fresh
    simulations per elite, seed 0), labelled from the prediction means."""
    shipped = load_shipped()
    p = shipped.predictions
    assert p is not None and set(p.evals.tolist()) == {100} and p.seed == 0
    fresh = load_published(predictions=p, prediction_info=shipped.provenance.extra["predictions"])
    assert shipped == fresh, ("repertoires/frontiers2020-published.npz is stale: regenerate it "
                              "with python -m repertoires.published")
    assert shipped.repertoire_id == pub.repertoire_id  # predictions are not part of the id
    assert shipped.with_predictions(None).with_provenance(pub.provenance).with_labels(
        {}, replace_all=True) == pub.with_labels({}, replace_all=True)
    assert shipped.labels == auto_labels(shipped.with_labels({}, replace_all=True),
                                         digits=(4, 7))
    assert SHIPPED_NPZ.stat().st_size < 700_000


def test_published_genomes(csv_rows) -> None:
    _, a = csv_rows
    g, d, c = published_genomes()
    assert g.shape == (N_PUBLISHED, 32) and d.shape == (N_PUBLISHED, 3) and c.shape == (
        N_PUBLISHED, 3)
    assert np.array_equal(c, a[:, 0:3].astype(np.int64))
    assert np.array_equal(d, a[:, 3:6]) and np.array_equal(g, a[:, 7:])
    g2, d2, c2 = published_genomes(published_csv_path())
    assert np.array_equal(g, g2) and np.array_equal(d, d2) and np.array_equal(c, c2)


def test_csv_ships_inside_the_repository() -> None:
    """Issue 15: a clone with nothing beside it has the CSV, byte-identical to the source."""
    import hashlib

    from repertoires.published import DEFAULT_CSV

    repo = Path(__file__).resolve().parents[1]
    assert DEFAULT_CSV.resolve().is_relative_to(repo / "repertoires" / "data")
    assert DEFAULT_CSV.is_file()
    readme = (DEFAULT_CSV.parent / "README.md").read_text()
    assert "7f76d27" in readme and "GPL-3.0" in readme
    digest = hashlib.sha256(DEFAULT_CSV.read_bytes()).hexdigest()
    assert digest in readme, "CSV changed: it must stay the published file (see its README)"


def test_missing_csv_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MFSWARM_PUBLISHED_CSV", str(tmp_path / "none.csv"))
    with pytest.raises(RepertoireError, match="none.csv: no such file.*MFSWARM_PUBLISHED_CSV"):
        load_published()
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(RepertoireError, match="unexpected header"):
        load_published(bad)


# ------------------------------------------------------------------------------ labels


def test_auto_labels_on_published(pub: Repertoire) -> None:
    labels = auto_labels(pub)
    combos = {a + b + c for a in LEVELS[0] for b in LEVELS[1] for c in LEVELS[2]}
    assert set(labels) == combos  # all 12 corners exist in the published repertoire
    assert len(set(labels.values())) == 12  # distinct elites
    for name, cell in labels.items():
        ie, inet, il = cell
        # the paper's scheme (MODEL 11 item 15): L exploration = bin 0, H = bins 4-6
        assert (ie == 0) if name[0] == "L" else (4 <= ie <= 7), name
        assert {"L": inet <= 35, "M": 40 <= inet <= 70, "H": inet >= 80}[name[1]], name
        assert (il <= 4) if name[2] == "L" else (il >= 6), name
    assert labels["LLL"] == (0, 21, 1)  # next to the paper's lowest network bins 19-20
    assert pub.labels == auto_labels(pub.with_labels({}, replace_all=True), digits=(4, 7))
    assert set(labels.items()) <= set(pub.labels.items())  # the conversion applies them


def test_auto_labels_digits_and_manual_override(pub: Repertoire) -> None:
    pub = pub.with_labels({}, replace_all=True)
    d = auto_labels(pub, digits=(4, 7))
    for name in ("HM7", "LL4"):
        assert name in d
    assert pub.cell(d["HM7"]).descriptor[2] >= 0.6 and pub.cell(d["HM7"]).descriptor[2] < 0.7
    assert len(set(d.values())) == len(d)
    manual = pub.with_labels({"LLL": (6, 60, 6)}, replace_all=True)
    auto = apply_auto_labels(manual)
    assert auto.labels["LLL"] == (6, 60, 6)  # manual wins
    assert len(auto.labels) == 12 and len(apply_auto_labels(manual, (4, 7)).labels) == 24
    # a manually labelled elite is not relabelled; its automatic label goes elsewhere
    hhh = auto_labels(pub)["HHH"]
    m2 = apply_auto_labels(pub.with_labels({"X1": hhh}, replace_all=True))
    assert m2.labels["X1"] == hhh and m2.labels["HHH"] != hhh
    with pytest.raises(RepertoireError, match="digit"):
        auto_labels(pub, digits=(0,))


def test_auto_labels_small_repertoire() -> None:
    scn = Scenario.load("default")
    g = np.zeros((2, 32))
    rep = Repertoire.from_arrays(scenario=scn, genome=g, descriptor_mean=[[0.1, 0.1, 0.1],
                                                                         [0.9, 0.9, 0.9]],
                                 fitness=[2.0, 2.0], n_evals=1)
    assert auto_labels(rep) == {"LLL": (1, 10, 1), "HHH": (9, 90, 9)}


def test_pyribs_grid_files_published_elites_in_the_same_cells(pub: Repertoire) -> None:
    from ribs.archives import GridArchive

    archive = GridArchive(solution_dim=32, dims=pub.dims, ranges=pub.ranges)
    assert np.array_equal(archive.index_of(pub.elites.descriptor), pub.elites.index)
