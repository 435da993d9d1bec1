"""The repertoire file: round trips, id, refusal of bad files, atomic save, CSV, API."""

from __future__ import annotations

import csv
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mfbase.scenario import Scenario
from repertoires import Repertoire, RepertoireError
from repertoires import repertoire as repmod
from repertoires.repertoire import GENOME_COLUMNS, SCHEMA_VERSION, Provenance


def _fitness(g: np.ndarray) -> np.ndarray:
    return 2.0 / (1.0 + np.linalg.norm(g[:, :8], axis=1) + np.linalg.norm(g[:, 8:16], axis=1))


def random_genomes(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 32) uniform within the code bounds (k, t, c, sigma)."""
    return np.concatenate([rng.uniform(-5, 5, (n, 8)), rng.uniform(-0.5, 0.5, (n, 8)),
                           rng.uniform(0, 1000, (n, 8)), rng.uniform(0, 100, (n, 8))], axis=1)


def make_rep(n: int = 50, seed: int = 0, scenario: str = "default") -> Repertoire:
    """A repertoire of ``n`` random elites in distinct cells."""
    rng = np.random.default_rng(seed)
    scn = Scenario.load(scenario)
    dims = scn.archive.dims
    flat = rng.choice(int(np.prod(dims)), size=n, replace=False)
    cells = np.stack(np.unravel_index(flat, dims), axis=-1)
    # descriptor means inside their cell (uniform binning on [0, 1])
    mean = (cells + rng.uniform(0.05, 0.95, (n, 3))) / np.asarray(dims)
    g = random_genomes(rng, n)
    std = rng.uniform(0, 0.1, (n, 3))
    std[0] = np.nan
    return Repertoire.from_arrays(
        scenario=scn, genome=g, descriptor_mean=mean, descriptor_std=std, fitness=_fitness(g),
        n_evals=rng.integers(1, 10, n),
        provenance=Provenance(seed=seed, budget={"init": 10, "batch": 10, "generations": 2,
                                                 "evals": 5},
                              software_version="test", date="2026-01-01", source="unit test"))


@pytest.fixture(scope="module")
def rep() -> Repertoire:
    return make_rep()


def assert_same(a: Repertoire, b: Repertoire) -> None:
    ea, eb = a.elites, b.elites
    for name in ("index", "cells", "genome", "descriptor", "descriptor_std", "fitness",
                 "n_evals", "label"):
        x, y = getattr(ea, name), getattr(eb, name)
        assert x.dtype == y.dtype or name == "label", name
        if x.dtype.kind == "f":
            assert np.array_equal(x.view(np.int64), y.view(np.int64)), name  # bit-identical
        else:
            assert np.array_equal(x, y), name
    assert a.scenario.yaml_text == b.scenario.yaml_text
    assert a.provenance == b.provenance
    assert a.repertoire_id == b.repertoire_id
    assert a == b


# ------------------------------------------------------------------------------ construction


def test_from_arrays_files_by_descriptor(rep: Repertoire) -> None:
    e = rep.elites
    assert len(rep) == 50 == len(e)
    assert np.all(np.diff(e.index) > 0)  # sorted, unique
    assert np.array_equal(rep.scenario.archive.index_of(e.descriptor), e.cells)
    assert np.array_equal(np.ravel_multi_index(e.cells.T, rep.dims), e.index)
    assert rep.dims == (10, 100, 10)
    assert rep.coverage == pytest.approx(50 / 10000)
    assert rep.qd_score == pytest.approx(float(np.sum(e.fitness)))
    with pytest.raises(ValueError):
        e.genome[0, 0] = 1.0  # read-only


def test_cell_flat_and_label_access(rep: Repertoire) -> None:
    e = rep.elites
    c = tuple(int(x) for x in e.cells[3])
    el = rep.cell(c)
    assert el.index == int(e.index[3]) and el.cell == c
    assert np.array_equal(el.genome, e.genome[3])
    assert rep.flat(el.index).cell == c
    empty = next(i for i in range(rep.n_cells) if i not in set(e.index.tolist()))
    with pytest.raises(KeyError, match="empty"):
        rep.flat(empty)
    with pytest.raises(KeyError, match="outside"):
        rep.cell((10, 0, 0))
    lab = rep.with_labels({"HM7": c})
    assert lab["HM7"].cell == c and "HM7" in lab and lab.labels == {"HM7": c}
    assert lab.repertoire_id == rep.repertoire_id  # labels are not part of the id
    with pytest.raises(KeyError, match="HM7"):
        lab["XX"]
    with pytest.raises(RepertoireError, match="empty"):
        rep.with_labels({"HM7": tuple(int(x) for x in np.unravel_index(empty, rep.dims))})
    moved = lab.with_labels({"HM7": int(e.index[4])})
    assert moved["HM7"].index == int(e.index[4]) and moved.labels == {"HM7": moved["HM7"].cell}
    assert moved.with_labels({"HM7": None}).labels == {}
    with pytest.raises(RepertoireError, match="label"):
        rep.with_labels({"bad label": c})


@pytest.mark.parametrize("change, match", [
    (dict(index=[0, 0]), "two elites"),
    (dict(index=[0, 10**6]), "outside"),
    (dict(genome=np.full((2, 31), 0.0)), "genome"),
    (dict(fitness=[np.nan, 1.0]), "fitness"),
    (dict(n_evals=[0, 1]), "n_evals"),
    (dict(descriptor_std=-np.ones((2, 3))), "descriptor_std"),
    (dict(genome=np.full((2, 32), 6.0)), "bounds"),
    (dict(labels=np.array(["A", "A"])), "twice"),
])
def test_constructor_validates(change: dict, match: str) -> None:
    scn = Scenario.load("default")
    args = dict(scenario=scn, index=[0, 1], genome=np.zeros((2, 32)),
                descriptor_mean=np.zeros((2, 3)), fitness=[1.0, 1.0], n_evals=[5, 5])
    args.update(change)
    with pytest.raises(RepertoireError, match=match):
        Repertoire(**args)


# ------------------------------------------------------------------------------ save / load


def test_save_load_round_trip_exact(rep: Repertoire, tmp_path: Path) -> None:
    lab = rep.with_labels({"LLL": tuple(rep.elites.cells[0]), "HM7": tuple(rep.elites.cells[1])})
    p = lab.save(tmp_path / "r.npz")
    back = Repertoire.load(p)
    assert_same(lab, back)
    assert back.labels == lab.labels
    # numpy alone, no pickle
    with np.load(p, allow_pickle=False) as z:
        assert int(z["schema_version"]) == SCHEMA_VERSION
        assert int(z["repertoire_id"]) == rep.repertoire_id
        assert z["genome"].shape == (50, 32) and z["label"].dtype.kind == "U"
        assert json.loads(str(z["provenance"]))["seed"] == 0
        assert str(z["scenario_yaml"]) == rep.scenario.yaml_text


def test_empty_repertoire_round_trip(tmp_path: Path) -> None:
    scn = Scenario.load("default")
    empty = Repertoire(scenario=scn, index=np.zeros(0, np.int64), genome=np.zeros((0, 32)),
                       descriptor_mean=np.zeros((0, 3)), fitness=np.zeros(0),
                       n_evals=np.zeros(0, np.int64))
    back = Repertoire.load(empty.save(tmp_path / "e.npz"))
    assert len(back) == 0 and back.qd_score == 0.0 and back == empty


def test_id_stable_distinct_and_float32_exact(rep: Repertoire, tmp_path: Path) -> None:
    rid = rep.repertoire_id
    assert 0 <= rid < 2**24 and int(np.float32(rid)) == rid
    p1 = rep.save(tmp_path / "a.npz")
    os.utime(p1, (1, 1))
    again = Repertoire.load(p1)
    p2 = again.save(tmp_path / "b.npz")
    assert Repertoire.load(p2).repertoire_id == rid == again.repertoire_id
    assert rep.with_provenance(Provenance(source="other")).repertoire_id == rid
    g = np.array(rep.elites.genome)
    g[0, 0] = np.nextafter(g[0, 0], 10.0)  # one ulp
    other = Repertoire(scenario=rep.scenario, index=rep.elites.index, genome=g,
                       descriptor_mean=rep.elites.descriptor,
                       descriptor_std=rep.elites.descriptor_std, fitness=rep.elites.fitness,
                       n_evals=rep.elites.n_evals)
    assert other.repertoire_id != rid
    assert make_rep(seed=1).repertoire_id != rid
    # the scenario counts by value, not by its comments
    scn2 = Scenario.from_yaml(rep.scenario.yaml_text + "\n# a comment\n")
    same = Repertoire(scenario=scn2, index=rep.elites.index, genome=rep.elites.genome,
                      descriptor_mean=rep.elites.descriptor,
                      descriptor_std=rep.elites.descriptor_std, fitness=rep.elites.fitness,
                      n_evals=rep.elites.n_evals)
    assert same.repertoire_id == rid
    # the given elite order does not matter
    perm = np.random.default_rng(3).permutation(len(rep))
    e = rep.elites
    shuffled = Repertoire(scenario=rep.scenario, index=e.index[perm], genome=e.genome[perm],
                          descriptor_mean=e.descriptor[perm], descriptor_std=e.descriptor_std[perm],
                          fitness=e.fitness[perm], n_evals=e.n_evals[perm])
    assert shuffled.repertoire_id == rid


def _rewrite(src: Path, dst: Path, drop: str = "", replace: dict | None = None) -> None:
    with np.load(src, allow_pickle=False) as z:
        members = {k: z[k] for k in z.files if k != drop}
    members.update(replace or {})
    np.savez_compressed(dst, **members)


def test_refuses_missing_file(tmp_path: Path) -> None:
    with pytest.raises(RepertoireError, match="no such file"):
        Repertoire.load(tmp_path / "nope.npz")


@pytest.mark.parametrize("cut", [0.1, 0.5, 0.9, 0.999])
def test_refuses_truncated(rep: Repertoire, tmp_path: Path, cut: float) -> None:
    p = rep.save(tmp_path / "r.npz")
    raw = p.read_bytes()
    bad = tmp_path / "t.npz"
    bad.write_bytes(raw[: int(len(raw) * cut)])
    with pytest.raises(RepertoireError, match=r"t\.npz.*(truncated or corrupt)"):
        Repertoire.load(bad)


def test_refuses_random_bytes_and_text(tmp_path: Path) -> None:
    p = tmp_path / "x.npz"
    p.write_bytes(np.random.default_rng(0).bytes(5000))
    with pytest.raises(RepertoireError, match=r"x\.npz.*not a repertoire file"):
        Repertoire.load(p)
    p.write_bytes(b"PK" + np.random.default_rng(1).bytes(5000))
    with pytest.raises(RepertoireError, match="truncated or corrupt"):
        Repertoire.load(p)
    q = tmp_path / "other.npz"
    np.savez(q, a=np.zeros(3))
    with pytest.raises(RepertoireError, match="not an mfswarm repertoire"):
        Repertoire.load(q)


def test_refuses_flipped_byte(rep: Repertoire, tmp_path: Path) -> None:
    p = rep.save(tmp_path / "r.npz")
    raw = bytearray(p.read_bytes())
    with zipfile.ZipFile(p) as zf:
        info = zf.getinfo("genome.npy")
    raw[info.header_offset + 30 + len(info.filename) + 100] ^= 0xFF  # inside the deflate data
    p.write_bytes(bytes(raw))
    with pytest.raises(RepertoireError, match="corrupt"):
        Repertoire.load(p)


@pytest.mark.parametrize("field", ["genome", "fitness", "label", "scenario_yaml", "provenance",
                                   "repertoire_id"])
def test_refuses_missing_field(rep: Repertoire, tmp_path: Path, field: str) -> None:
    p = rep.save(tmp_path / "r.npz")
    bad = tmp_path / "m.npz"
    _rewrite(p, bad, drop=field)
    with pytest.raises(RepertoireError, match=f"m\\.npz.*missing field.*{field}"):
        Repertoire.load(bad)


def test_refuses_newer_schema(rep: Repertoire, tmp_path: Path) -> None:
    p = rep.save(tmp_path / "r.npz")
    bad = tmp_path / "n.npz"
    _rewrite(p, bad, replace={"schema_version": np.array(SCHEMA_VERSION + 1)})
    with pytest.raises(RepertoireError, match=r"n\.npz.*newer mfswarm.*upgrade"):
        Repertoire.load(bad)


def test_refuses_edited_content(rep: Repertoire, tmp_path: Path) -> None:
    p = rep.save(tmp_path / "r.npz")
    bad = tmp_path / "e.npz"
    with np.load(p) as z:
        f = z["fitness"].copy()
    f[0] *= 0.5
    _rewrite(p, bad, replace={"fitness": f})
    with pytest.raises(RepertoireError, match="does not match its stored id"):
        Repertoire.load(bad)
    _rewrite(p, bad, replace={"genome": np.zeros((3, 32))})
    with pytest.raises(RepertoireError, match="genome"):
        Repertoire.load(bad)


def test_interrupted_save_leaves_old_file(rep: Repertoire, tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch) -> None:
    p = rep.save(tmp_path / "r.npz")
    before = p.read_bytes()
    real = np.savez_compressed

    def crash(f, **members):  # writes part of the archive, then "dies"
        real(f, **members)
        f.truncate(1000)
        raise KeyboardInterrupt("simulated crash mid-write")

    monkeypatch.setattr(repmod.np, "savez_compressed", crash)
    with pytest.raises(KeyboardInterrupt):
        make_rep(seed=5).save(p)
    assert p.read_bytes() == before
    assert Repertoire.load(p) == rep
    assert sorted(x.name for x in tmp_path.iterdir()) == ["r.npz"]  # temp file removed

    def crash_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(repmod.np, "savez_compressed", real)
    monkeypatch.setattr(repmod.os, "replace", crash_replace)
    with pytest.raises(OSError):
        make_rep(seed=5).save(p)
    assert p.read_bytes() == before
    assert sorted(x.name for x in tmp_path.iterdir()) == ["r.npz"]


def test_save_keeps_mode_and_writes_new(rep: Repertoire, tmp_path: Path) -> None:
    umask = os.umask(0o022)
    os.umask(umask)
    p = rep.save(tmp_path / "r.npz")
    assert p.stat().st_mode & 0o777 == 0o666 & ~umask
    os.chmod(p, 0o640)
    rep.save(p)
    assert p.stat().st_mode & 0o777 == 0o640


# ------------------------------------------------------------------------------ CSV


def test_csv_round_trip_bit_exact(rep: Repertoire, tmp_path: Path) -> None:
    lab = rep.with_labels({"HM7": tuple(rep.elites.cells[7])})
    p = lab.to_csv(tmp_path / "r.csv")
    back = Repertoire.from_csv(p)
    assert_same(lab, back)
    assert back.labels == lab.labels
    # and through the .npz again
    assert_same(lab, Repertoire.load(back.save(tmp_path / "r.npz")))


def test_csv_extremes_round_trip(tmp_path: Path) -> None:
    scn = Scenario.load("default")
    g = np.zeros((3, 32))
    g[0, :8] = 5.0
    g[1, 8:16] = -0.5
    g[2, 0] = 5e-324  # subnormal
    g[2, 1] = -0.0
    g[2, 2] = 0.1 + 0.2
    mean = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [1 / 3, 2 / 3, 0.999999999999]])
    r = Repertoire.from_arrays(scenario=scn, genome=g, descriptor_mean=mean, fitness=_fitness(g),
                               n_evals=5)
    back = Repertoire.from_csv(r.to_csv(tmp_path / "x.csv"))
    assert_same(r, back)
    row = int(np.flatnonzero(back.elites.genome[:, 2] == 0.1 + 0.2)[0])
    assert np.signbit(back.elites.genome[row, 1])  # -0.0 kept
    assert back.elites.genome[row, 0] == 5e-324


def test_csv_is_pandas_and_pyribs_friendly(rep: Repertoire, tmp_path: Path) -> None:
    p = rep.to_csv(tmp_path / "r.csv")
    lines = p.read_text().splitlines()
    assert lines[0].startswith("# mfswarm-repertoire-csv")
    header = next(x for x in lines if not x.startswith("#")).split(",")
    assert header[:13] == ["index", "i_e", "i_n", "i_l", "exploration", "network",
                           "localization", "exploration_std", "network_std", "localization_std",
                           "fitness", "n_evals", "label"]
    assert header[13:] == list(GENOME_COLUMNS)
    from ribs.archives import GridArchive

    rows = list(csv.DictReader(x for x in lines if not x.startswith("#")))
    sol = np.array([[float(r[c]) for c in GENOME_COLUMNS] for r in rows])
    obj = np.array([float(r["fitness"]) for r in rows])
    meas = np.array([[float(r[c]) for c in ("exploration", "network", "localization")]
                     for r in rows])
    archive = GridArchive(solution_dim=32, dims=rep.dims, ranges=rep.ranges)
    archive.add(sol, obj, meas)
    assert len(archive) == len(rep)
    assert np.array_equal(np.sort(archive.data("index")), rep.elites.index)
    try:
        import pandas as pd
    except ImportError:
        return
    df = pd.read_csv(p, comment="#", keep_default_na=False, na_values=["nan"])
    assert len(df) == len(rep) and np.array_equal(df["fitness"].to_numpy(), rep.elites.fitness)


def test_csv_minimal_columns_and_errors(rep: Repertoire, tmp_path: Path) -> None:
    e = rep.elites
    p = tmp_path / "min.csv"
    cols = ["exploration", "network", "localization", "fitness", *GENOME_COLUMNS]
    with p.open("w") as f:
        f.write(",".join(cols) + "\n")
        for i in range(len(rep)):
            vals = [*e.descriptor[i], e.fitness[i], *e.genome[i]]
            f.write(",".join(repr(float(v)) for v in vals) + "\n")
    with pytest.raises(RepertoireError, match="--scenario"):
        Repertoire.from_csv(p)
    r = Repertoire.from_csv(p, scenario="default")
    assert np.array_equal(r.elites.index, e.index) and np.all(r.elites.n_evals == 1)
    assert np.all(np.isnan(r.elites.descriptor_std))
    bad = tmp_path / "bad.csv"
    bad.write_text(p.read_text().replace("fitness", "fit", 1))
    with pytest.raises(RepertoireError, match="missing column.*fitness"):
        Repertoire.from_csv(bad, scenario="default")
    lines = p.read_text().splitlines()
    lines[2] = "oops" + lines[2]
    bad.write_text("\n".join(lines))
    with pytest.raises(RepertoireError, match="row 2, column exploration"):
        Repertoire.from_csv(bad, scenario="default")


_DEFAULT = Scenario.load("default")
_unit = st.floats(0.0, 1.0, allow_subnormal=True)


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_round_trips_property(tmp_path: Path, data: st.DataObject) -> None:
    """Any valid content survives .npz and CSV bit for bit, with the same id."""
    n = data.draw(st.integers(1, 6))
    g = np.array([[data.draw(_unit) for _ in range(32)] for _ in range(n)])
    lo, hi = np.array([-5.0] * 8 + [-0.5] * 8 + [0.0] * 16), np.array(
        [5.0] * 8 + [0.5] * 8 + [1000.0] * 8 + [100.0] * 8)
    g = np.clip(lo + g * (hi - lo), lo, hi)
    mean = np.array([[data.draw(_unit) for _ in range(3)] for _ in range(n)])
    std = np.array([[data.draw(st.one_of(st.just(np.nan), _unit)) for _ in range(3)]
                    for _ in range(n)])
    scn = _DEFAULT
    flat = scn.archive.flat_index(scn.archive.index_of(mean))
    _, keep = np.unique(flat, return_index=True)
    r = Repertoire.from_arrays(scenario=scn, genome=g[keep], descriptor_mean=mean[keep],
                               descriptor_std=std[keep], fitness=_fitness(g[keep]),
                               n_evals=data.draw(st.integers(1, 1000)),
                               provenance=Provenance(date="x", software_version="y"))
    d = Path(tempfile.mkdtemp(dir=tmp_path))
    assert_same(r, Repertoire.load(r.save(d / "r.npz")))
    assert_same(r, Repertoire.from_csv(r.to_csv(d / "r.csv")))


def test_sigkill_during_saves_leaves_a_valid_file(tmp_path: Path) -> None:
    """A process killed with SIGKILL while saving over and over leaves a loadable file: either
    the previous or the new version, never a mixture (at most a stray hidden .tmp file)."""
    import signal
    import subprocess
    import sys
    import time

    target = tmp_path / "r.npz"
    script = f"""
import sys
sys.path.insert(0, {str(Path(__file__).resolve().parent)!r})
from test_repertoire import make_rep
a, b = make_rep(2000, seed=1), make_rep(2000, seed=2)
a.save({str(target)!r})
print("ready", flush=True)
i = 0
while True:
    (a if i % 2 else b).save({str(target)!r})
    i += 1
"""
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                            cwd=Path(__file__).resolve().parents[1], text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
        time.sleep(0.7)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    ids = {make_rep(2000, seed=1).repertoire_id, make_rep(2000, seed=2).repertoire_id}
    assert Repertoire.load(target).repertoire_id in ids
    stray = [p.name for p in tmp_path.iterdir() if p.name != "r.npz"]
    assert all(n.startswith(".r.npz.") and n.endswith(".tmp") for n in stray), stray
