"""MAP-Elites evolution: operator, archive semantics and binning, determinism, resume, CLI."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from repertoires.archive import ScenarioArchive
from repertoires.emitters import (
    FFI2020_GENE_MAP,
    FFI2020_GENE_PROBABILITY,
    PaperEmitter,
    gene_sigmas,
    mutate,
)
from repertoires.evolve import (
    CHECKPOINT,
    EvolutionInterrupted,
    EvolveError,
    evolve,
    generation_seed,
    read_checkpoint,
)
from repertoires.repertoire import Repertoire
from sim import Scenario

ROOT = Path(__file__).resolve().parents[1]
BUDGET = {"init": 20, "batch": 20, "generations": 3, "evals": 2, "seed": 5}


def small(name: str = "default") -> Scenario:
    """The preset with a 300 s flight (3 snapshots) so simulations are cheap."""
    text = Scenario.load(name).yaml_text
    text = text.replace("duration_s: 900", "duration_s: 300")
    text = text.replace("snapshot_period_s: 200", "snapshot_period_s: 100")
    scn = Scenario.from_yaml(text)
    assert scn.time.duration_s == 300
    return scn


@pytest.fixture(scope="module")
def scn() -> Scenario:
    return small()


@pytest.fixture(scope="module")
def scn_path(tmp_path_factory: pytest.TempPathFactory, scn: Scenario) -> Path:
    p = tmp_path_factory.mktemp("scn") / "small.yaml"
    p.write_text(scn.yaml_text)
    return p


def same_repertoire(a: Repertoire, b: Repertoire) -> None:
    ea, eb = a.elites, b.elites
    np.testing.assert_array_equal(ea.index, eb.index)
    for f in ("genome", "descriptor", "descriptor_std", "fitness", "n_evals"):
        np.testing.assert_array_equal(getattr(ea, f), getattr(eb, f), err_msg=f)
    assert a.repertoire_id == b.repertoire_id


# ------------------------------------------------------------------------------ operator
def test_ffi2020_gene_probabilities() -> None:
    p = FFI2020_GENE_PROBABILITY
    assert p[16] == 0 and p[24] == 0  # c_1 and s_1 never mutate
    assert p[8] == pytest.approx(3 / 32)  # t_1: g = 8, 16, 24
    others = np.delete(np.arange(32), [8, 16, 24])
    np.testing.assert_allclose(p[others], 1 / 32)
    blocks = [p[0:8].sum(), p[8:16].sum(), p[16:24].sum(), p[24:32].sum()]
    np.testing.assert_allclose(np.array(blocks) * 32, [8, 10, 7, 7])  # MODEL 7 totals
    assert FFI2020_GENE_MAP[9] == 17 and FFI2020_GENE_MAP[25] == 25 and FFI2020_GENE_MAP[23] == 15


@pytest.mark.parametrize("mode", ["ffi2020", "uniform"])
def test_mutation_one_gene_clipped(scn: Scenario, mode: str) -> None:
    lo, hi = scn.bounds_arrays()
    rng = np.random.default_rng(1)
    n = 64000
    parents = np.tile((lo + hi) / 2, (n, 1))
    parents[:, 0] = 4.9  # near the k bound: clipping must hold
    kids, gene = mutate(parents, rng, mode, gene_sigmas(scn.evolution.mutation_sigma), lo, hi)
    changed = kids != parents
    assert changed.sum(axis=1).max() == 1  # at most one gene (exactly one unless step == 0)
    assert np.all(kids >= lo) and np.all(kids <= hi)
    freq = np.bincount(gene, minlength=32) / n
    if mode == "ffi2020":
        assert not changed[:, 16].any() and not changed[:, 24].any()
        assert abs(freq[8] - 3 / 32) < 0.005
        np.testing.assert_allclose(freq, FFI2020_GENE_PROBABILITY, atol=0.004)
    else:
        np.testing.assert_allclose(freq, 1 / 32, atol=0.004)
    # step sizes: the c genes move by N(0, 100) before clipping
    c_rows = np.flatnonzero((gene >= 17) & (gene < 24))
    steps = kids[c_rows, gene[c_rows]] - parents[c_rows, gene[c_rows]]
    assert 90 < np.std(steps) < 110


def test_paper_emitter_samples_occupied_cells(scn: Scenario) -> None:
    arc = ScenarioArchive(scn, seed=3)
    lo, hi = scn.bounds_arrays()
    em = PaperEmitter(arc, lower_bounds=lo, upper_bounds=hi,
                      sigmas=gene_sigmas(scn.evolution.mutation_sigma), batch_size=50,
                      init_size=7, seed=1)
    first = em.ask()  # empty archive: the initial population
    assert first.shape == (7, 32) and np.all(first >= lo) and np.all(first <= hi)
    g = np.tile((lo + hi) / 2, (2, 1))
    g[1, 0] = 1.0
    arc.add(g, np.array([1.0, 0.5]), np.array([[0.05, 0.05, 0.05], [0.95, 0.95, 0.95]]),
            descriptor_std=np.zeros((2, 3)), n_evals=np.ones(2, dtype=np.int64))
    kids = em.ask()
    # every offspring differs from one of the two elites in at most one gene
    d = np.minimum((kids != g[0]).sum(axis=1), (kids != g[1]).sum(axis=1))
    assert kids.shape == (50, 32) and d.max() <= 1


# ------------------------------------------------------------------------------ archive
def _add(arc: ScenarioArchive, fit: list[float], desc: list[list[float]]) -> None:
    n = len(fit)
    g = np.zeros((n, 32))
    g[:, 0] = np.arange(n) + 1  # identify which genome got in
    arc.add(g, np.array(fit), np.array(desc), descriptor_std=np.zeros((n, 3)),
            n_evals=np.ones(n, dtype=np.int64))


def test_strict_improvement_replacement(scn: Scenario) -> None:
    arc = ScenarioArchive(scn)
    cell = [0.55, 0.555, 0.55]
    _add(arc, [0.5], [cell])
    _add(arc, [0.5, 0.5], [cell, cell])  # equal fitness: the incumbent stays
    e = arc.elites_sorted()
    assert len(arc) == 1 and e["solution"][0, 0] == 1
    arc2 = ScenarioArchive(scn)
    _add(arc2, [0.4, 0.6, 0.6, 0.3], [cell] * 4)  # in-batch: the first of the fittest wins
    assert arc2.elites_sorted()["solution"][0, 0] == 2
    _add(arc2, [0.6000000001], [cell])  # strictly greater replaces
    assert arc2.elites_sorted()["solution"][0, 0] == 1 and len(arc2) == 1


@pytest.mark.parametrize("preset", ["default", "frontiers2020"])
def test_binning_agrees_with_scenario(preset: str) -> None:
    scn = Scenario.load(preset)
    arc = ScenarioArchive(scn)
    rng = np.random.default_rng(0)
    d = rng.random((20000, 3)) * 1.2 - 0.05
    # edge values: multiples of 1/45 (exploration), bin edges, 1.0, 0.2 computed inexactly
    k = np.arange(0, 46) / 45
    edges = np.concatenate([k, np.arange(0, 102) / 100, np.arange(0, 12) / 10, [1.0, 0.3 - 0.1,
                                                                                0.7 + 0.1]])
    e = np.stack([edges, edges[::-1], np.roll(edges, 7)], axis=1)
    d = np.concatenate([d, e, np.clip(d, 0, 1)])
    want = scn.archive.flat_index(scn.archive.index_of(d))
    got = arc.index_of(d)
    np.testing.assert_array_equal(got, want)
    for row in d[:50]:
        assert arc.index_of_single(row) == scn.archive.flat_index(scn.archive.index_of(row))
    # and elites stored by the archive sit in those cells
    n = 300
    g = np.zeros((n, 32))
    arc.add(g, rng.random(n), d[:n], descriptor_std=np.zeros((n, 3)),
            n_evals=np.ones(n, dtype=np.int64))
    s = arc.elites_sorted()
    np.testing.assert_array_equal(s["index"], scn.archive.flat_index(
        scn.archive.index_of(s["measures"])))


def test_archive_state_roundtrip(scn: Scenario) -> None:
    arc = ScenarioArchive(scn, seed=9)
    rng = np.random.default_rng(2)
    for _ in range(3):
        n = 40
        arc.add(rng.random((n, 32)), rng.random(n), rng.random((n, 3)),
                descriptor_std=rng.random((n, 3)), n_evals=np.full(n, 2, dtype=np.int64))
    arc.sample_elites(5)
    arrays, meta = arc.state()
    back = ScenarioArchive.from_state(scn, arrays, meta)
    np.testing.assert_array_equal(back.sample_elites(30)["solution"],
                                  arc.sample_elites(30)["solution"])


def test_generation_seed() -> None:
    assert generation_seed(1, 0) == generation_seed(1, 0)
    assert len({generation_seed(s, g) for s in range(3) for g in range(50)}) == 150


# ------------------------------------------------------------------------------ runs
@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory, scn: Scenario) -> dict[str, Repertoire]:
    """Uninterrupted runs, one per emitter."""
    out = {}
    for em in ("paper", "iso_line", "cma_me"):
        d = tmp_path_factory.mktemp(f"ref_{em}")
        out[em] = evolve(d / "run", scn, emitter=em, progress=False, figure=em == "paper",
                         **BUDGET).repertoire
    return out


def test_run_outputs(reference: dict[str, Repertoire], scn: Scenario,
                     tmp_path: Path) -> None:
    res = evolve(tmp_path / "r", scn, progress=False, **BUDGET)
    same_repertoire(res.repertoire, reference["paper"])  # deterministic
    files = sorted(p.name for p in (tmp_path / "r").iterdir())
    assert files == ["checkpoint", "checkpoint.prev", "log.csv", "repertoire.npz", "repertoire.png",
                     "run.json"]
    lines = (tmp_path / "r" / "log.csv").read_text().splitlines()
    assert lines[0].startswith("generation,genomes,simulations,filled")
    assert [int(x.split(",")[0]) for x in lines[1:]] == [0, 1, 2, 3]
    assert int(lines[-1].split(",")[2]) == (20 + 3 * 20) * 2
    rep = Repertoire.load(tmp_path / "r" / "repertoire.npz")
    same_repertoire(rep, res.repertoire)
    assert set(rep.elites.n_evals.tolist()) == {2}
    assert rep.provenance.seed == 5 and rep.provenance.budget["generations"] == 3
    np.testing.assert_allclose(rep.elites.fitness, 2 / (1 + np.linalg.norm(
        rep.elites.genome[:, :8], axis=1) + np.linalg.norm(rep.elites.genome[:, 8:16], axis=1)))
    assert len(res.log) == 4 and res.log[-1]["filled"] == len(rep)


@pytest.mark.parametrize("emitter", ["paper", "iso_line", "cma_me"])
def test_stop_and_resume_equals_uninterrupted(reference: dict[str, Repertoire], scn: Scenario,
                                              tmp_path: Path, emitter: str) -> None:
    d = tmp_path / "run"
    with pytest.raises(EvolutionInterrupted) as ei:
        evolve(d, scn, emitter=emitter, progress=False, figure=False, stop_after=2, **BUDGET)
    assert ei.value.completed == 2 and "--resume" in str(ei.value)
    state, _ = read_checkpoint(d / CHECKPOINT)
    assert state["next_generation"] == 2 and len(state["log"]) == 2
    res = evolve(d, resume=True, progress=False, figure=False)  # settings from the checkpoint
    same_repertoire(res.repertoire, reference[emitter])
    assert res.totals.genomes == 80
    assert len((d / "log.csv").read_text().splitlines()) == 1 + 4


def test_resume_after_kill_in_initial_batch(reference: dict[str, Repertoire], scn: Scenario,
                                            tmp_path: Path) -> None:
    d = tmp_path / "run"
    with pytest.raises(EvolutionInterrupted) as ei:
        evolve(d, scn, progress=False, figure=False, stop_after=0, **BUDGET)
    assert ei.value.completed == 0
    (d / ".checkpoint.abc.tmp").write_bytes(b"partial write")  # as left by kill -9
    res = evolve(d, resume=True, progress=False, figure=False)
    same_repertoire(res.repertoire, reference["paper"])
    assert not (d / ".checkpoint.abc.tmp").exists()


def test_extend_run(reference: dict[str, Repertoire], scn: Scenario, tmp_path: Path) -> None:
    d = tmp_path / "run"
    b = dict(BUDGET, generations=1)
    evolve(d, scn, progress=False, figure=False, **b)
    res = evolve(d, scn, resume=True, generations=3, progress=False, figure=False)
    same_repertoire(res.repertoire, reference["paper"])


def _cli(*args: str, **kw: object) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.setdefault("NUMBA_CACHE_DIR", str(ROOT / ".numba_cache"))  # make test's, if set
    return subprocess.Popen([sys.executable, "-m", "repertoires.cli_evolve", *args], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **kw)


def _wait_rows(log: Path, rows: int, proc: subprocess.Popen, timeout: float = 60) -> None:
    t = time.monotonic()
    while time.monotonic() - t < timeout:
        if log.exists() and len(log.read_text().splitlines()) >= 1 + rows:
            return
        if proc.poll() is not None:
            raise AssertionError(f"run ended early: {proc.communicate()}")
        time.sleep(0.01)
    raise AssertionError("no progress")


def test_interrupted_and_killed_subprocess_resumes_exactly(scn: Scenario, scn_path: Path,
                                                          tmp_path: Path) -> None:
    """Ctrl-C (SIGINT) a real run, resume it, kill -9 the resumed run, resume again: the result
    equals an uninterrupted run with the same seed, and the log has every generation once."""
    b = dict(BUDGET, generations=30, batch=10)
    ref = evolve(tmp_path / "ref", scn, progress=False, figure=False, **b).repertoire
    d = tmp_path / "run"
    args = ["evolve", "--scenario", str(scn_path), "--out", str(d), "--quiet"]
    args += [f"--{k}={v}" for k, v in b.items()]
    proc = _cli(*args)
    _wait_rows(d / "log.csv", 3, proc)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "--resume" in err and str(d) in err
    first = read_checkpoint(d / CHECKPOINT)[0]["next_generation"]
    assert 3 <= first < 31 and not (d / "repertoire.npz").exists()

    proc = _cli("evolve", "--out", str(d), "--resume", "--quiet")
    _wait_rows(d / "log.csv", first + 3, proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert not (d / "repertoire.npz").exists(), "the run finished before kill -9"
    second = read_checkpoint(d / CHECKPOINT)[0]["next_generation"]
    assert first + 3 <= second < 31

    res = evolve(d, resume=True, progress=False, figure=False)
    same_repertoire(res.repertoire, ref)
    same_repertoire(Repertoire.load(d / "repertoire.npz"), ref)
    rows = (d / "log.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == list(range(31))


# ------------------------------------------------------------------------------ bad input
def test_bad_input(scn: Scenario, scn_path: Path, tmp_path: Path,
                   capsys: pytest.CaptureFixture[str]) -> None:
    from repertoires.cli_evolve import main

    d = tmp_path / "run"
    base = ["evolve", "--scenario", str(scn_path), "--out", str(d), "--quiet", "--init", "5",
            "--batch", "5", "--generations", "1", "--evals", "1"]
    assert main(base) == 0
    capsys.readouterr()
    assert main(base) == 2  # refuse to overwrite
    err = capsys.readouterr().err
    assert "already holds a run" in err and "--resume" in err
    assert main(["evolve", "--out", str(d), "--resume", "--evals", "3"]) == 2
    err = capsys.readouterr().err
    assert "different configuration" in err and "--evals (1 in the checkpoint, 3 given)" in err
    assert main(["evolve", "--out", str(d), "--resume", "--scenario", "frontiers2020"]) == 2
    assert "scenario" in capsys.readouterr().err
    assert main(["evolve", "--out", str(tmp_path / "none"), "--resume"]) == 2
    assert "no checkpoint" in capsys.readouterr().err
    assert main(["evolve", "--scenario", "nosuch", "--out", str(tmp_path / "x")]) == 2
    assert "unknown scenario 'nosuch'" in capsys.readouterr().err
    assert main(["evolve", "--out", str(tmp_path / "y")]) == 2
    assert "--scenario is required" in capsys.readouterr().err
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / CHECKPOINT).write_bytes(b"garbage")
    assert main(["evolve", "--out", str(tmp_path / "bad"), "--resume"]) == 2
    assert "unreadable" in capsys.readouterr().err
    with pytest.raises(EvolveError, match="--init must be a positive"):
        evolve(tmp_path / "z", scn, init=0)
    assert main(["evolve", "--out", str(d), "--resume"]) == 0  # finished run: nothing to do


def test_disabled_inputs_are_part_of_the_run(tmp_path):
    """The ablation study's switch: every simulation of the run flies without the inputs, the
    result differs from the full controller's, and a resume must not change it."""
    import pytest as _pytest

    from repertoires.evolve import EvolveError, evolve
    from sim import Scenario

    scn = Scenario.from_yaml(Scenario.load("default").yaml_text.replace(
        "duration_s: 900", "duration_s: 420").replace("snapshot_period_s: 200",
                                                      "snapshot_period_s: 100"))
    kw = dict(init=12, batch=12, generations=1, evals=2, seed=3, progress=False, figure=False)
    full = evolve(tmp_path / "full", scn, **kw).repertoire
    abl = evolve(tmp_path / "abl", scn, disabled_inputs=(7, 0), **kw)
    assert abl.config.disabled_inputs == (0, 7)
    assert full.repertoire_id != abl.repertoire.repertoire_id
    with _pytest.raises(EvolveError, match="disabled_inputs"):
        evolve(tmp_path / "abl", scn, resume=True, disabled_inputs=(1,), generations=2,
               progress=False, figure=False)
