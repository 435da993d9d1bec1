"""Noise-robust evolution (``evolve --noise``): the strategies' rules on scripted simulations,
the deep archive, budget accounting, determinism, resume (also after kill -9) and the CLI."""

from __future__ import annotations

import json
import signal
from pathlib import Path

import numpy as np
import pytest
from test_evolve import _cli, _wait_rows, same_repertoire, small  # tests/ is on sys.path

from repertoires.backends import ProcessBackend
from repertoires.evolve import (
    CHECKPOINT,
    EvolutionInterrupted,
    EvolveError,
    evolve,
    read_checkpoint,
)
from repertoires.noise import (
    NOISE_DEFAULTS,
    NOISE_STRATEGIES,
    AdaptiveSampling,
    ArchiveSampling,
    DeepArchive,
    DeepGrid,
    Evaluated,
    NoiseError,
    resolve_noise_params,
)
from repertoires.repertoire import Repertoire
from sim import Scenario

ROBUST = [n for n in NOISE_STRATEGIES if n != "plain"]
#: evals must be a multiple of the 5 emitter cases for the robust strategies.
BUDGET = {"init": 20, "batch": 20, "generations": 3, "evals": 5, "seed": 5}


@pytest.fixture(scope="module")
def scn() -> Scenario:
    return small()


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory, scn: Scenario) -> dict[str, Repertoire]:
    """An uninterrupted run per strategy."""
    out = {}
    for noise in NOISE_STRATEGIES:
        d = tmp_path_factory.mktemp(f"ref_{noise}")
        out[noise] = evolve(d / "run", scn, noise=noise, progress=False, figure=False,
                            **BUDGET).repertoire
    return out


# ------------------------------------------------------------------------------ parameters
def test_params_are_validated_at_the_boundary() -> None:
    assert resolve_noise_params("adaptive", None) == NOISE_DEFAULTS["adaptive"]
    assert resolve_noise_params("deep-grid", {"depth": 3}) == {"depth": 3}
    assert resolve_noise_params("archive-sampling", {"depth": None}) == \
        NOISE_DEFAULTS["archive-sampling"]
    with pytest.raises(NoiseError, match="--noise must be one of"):
        resolve_noise_params("lucky", {})
    with pytest.raises(NoiseError, match="--depth does not apply to --noise adaptive "
                                         r"\(it takes --max-samples\)"):
        resolve_noise_params("adaptive", {"depth": 3})
    with pytest.raises(NoiseError, match="--max-samples must be a positive integer"):
        resolve_noise_params("adaptive", {"max_samples": 0})
    with pytest.raises(NoiseError, match=r"--reeval-share must be a number in \[0, 1\)"):
        resolve_noise_params("archive-sampling", {"reeval_share": 1.0})
    with pytest.raises(NoiseError, match="--depth does not apply to --noise plain"):
        resolve_noise_params("plain", {"depth": 2})


# ------------------------------------------------------------------------------ deep archive
def test_deep_archive_keeps_the_fittest_and_averages_every_simulation(scn: Scenario) -> None:
    arc = DeepArchive(scn, depth=2)
    g = np.zeros((4, 32))
    g[:, 0] = np.arange(4)
    slots = arc.new(g, np.array([0.5, 0.7, 0.5, 0.6]))
    x = np.array([0.55, 0.555, 0.55])
    arc.accumulate(slots, np.tile(x, (4, 5, 1)))
    assert arc.place(slots[0]) is None and arc.place(slots[1]) is None
    assert arc.place(slots[2]) == slots[2]  # equal to the weakest, newer: dropped
    assert arc.place(slots[3]) == slots[0]  # fitter than the weakest: takes its place
    cell = int(arc.cell_of([slots[1]])[0])
    assert arc.members(cell) == [slots[1], slots[3]] and arc.elite(cell) == slots[1]
    # more samples move the elite to another cell; the one below takes over
    per = np.tile(np.array([0.55, 0.9, 0.55]), (3, 5, 1))
    arc.accumulate([slots[1]] * 3, per)
    assert arc.count[slots[1]] == 20
    np.testing.assert_allclose(arc.mean([slots[1]])[0], (5 * x + 15 * per[0, 0]) / 20)
    assert arc.refile(slots[1]) is None
    assert arc.elite(cell) == slots[3] and int(arc.cell[slots[1]]) != cell
    e = arc.elites_sorted()
    assert e["index"].tolist() == sorted({cell, int(arc.cell[slots[1]])})
    assert e["n_evals"].tolist() == [5, 20]  # cell A (slot 3), then the moved elite
    # checkpoint round trip: only placed genomes, in slot order, each cell's order kept
    back = DeepArchive.from_state(scn, 2, arc.state())
    assert back.size == 2 and [back.members(c) for c in back.occupied()] == [[1], [0]]
    for k, v in e.items():
        np.testing.assert_array_equal(back.elites_sorted()[k], v, err_msg=k)
    with pytest.raises(ValueError, match="more genomes per cell"):
        DeepArchive.from_state(scn, 1, {**arc.state(), **_two_in_one_cell(arc)})


def _two_in_one_cell(arc: DeepArchive) -> dict[str, np.ndarray]:
    st = arc.state()
    return {k: np.concatenate([v, v]) for k, v in st.items()}


class Scripted:
    """A fake ``evaluate``: every simulation of genome g returns ``where[g[0]]`` (a queue per
    genome id, one entry per sample) and fitness g[31]; records what it was asked."""

    def __init__(self, where: dict[int, list[list[float]]], evals: int = 5) -> None:
        self.where = {k: list(v) for k, v in where.items()}
        self.evals = evals
        self.calls: list[tuple[list[int], int]] = []

    def __call__(self, genomes: np.ndarray, new: int) -> Evaluated:
        ids = [int(g[0]) for g in genomes]
        self.calls.append((ids, new))
        rows = []
        for i in ids:
            q = self.where.get(i, [A])  # offspring whose id gene mutated
            rows.append(q.pop(0) if len(q) > 1 else q[0])
        per = np.repeat(np.array(rows, dtype=np.float64)[:, None, :], self.evals, axis=1)
        return Evaluated(per_eval=per, fitness=genomes[:, 31].copy(),
                         descriptors=per.mean(axis=1), descriptor_std=per.std(axis=1))


def _adaptive(scn: Scenario, max_samples: int = 4) -> AdaptiveSampling:
    return AdaptiveSampling(scenario=scn, batch=4, init=4, evals=5, mutation="uniform",
                            rng=np.random.default_rng(0), init_rng=np.random.default_rng(1),
                            max_samples=max_samples)


def _genome(ident: int, fitness: float) -> np.ndarray:
    g = np.zeros(32)
    g[0], g[31] = ident, fitness
    return g


A = [0.55, 0.555, 0.55]  # one cell
B = [0.55, 0.805, 0.55]  # another


def _seed_elite(st: AdaptiveSampling, ident: int, fitness: float, samples: int,
                where: list[float]) -> int:
    arc = st.archive
    s = int(arc.new(_genome(ident, fitness)[None], np.array([fitness]))[0])
    arc.accumulate([s] * samples, np.tile(where, (samples, 5, 1)))
    arc.place(s)
    return s


def _challenge(st: AdaptiveSampling, fake: Scripted, ident: int, fitness: float,
               where: list[float], left: int) -> int:
    """A newcomer (genome ``ident``, ``fitness``) with one sample at ``where``, resolved against
    the archive by ``fake``'s simulations with ``left`` of the budget; its archive id."""
    (new,) = st.archive.new(_genome(ident, fitness)[None], np.array([fitness]))
    st.archive.accumulate([new], np.tile(where, (1, 5, 1)))
    st._resolve([int(new)], fake, left=left)
    return int(new)


def test_adaptive_challenger_needs_as_many_samples_as_the_elite(scn: Scenario) -> None:
    st = _adaptive(scn)
    inc = _seed_elite(st, 1, 0.5, 3, A)
    fake = Scripted({1: [A], 2: [A]})
    chal = _challenge(st, fake, 2, 0.6, A, left=100)
    # one round: the elite one more sample (4), the challenger 3 more (4); then it replaces
    assert fake.calls == [([1, 2, 2, 2], 0)]
    cell = int(st.archive.cell_of([chal])[0])
    assert st.archive.elite(cell) == chal and st.archive.cell[inc] == -1
    assert st.archive.count[chal] == 20 and st.archive.count[inc] == 20
    # a weaker newcomer is dropped without a simulation
    _challenge(st, fake, 3, 0.1, A, left=100)
    assert len(fake.calls) == 1 and st.archive.elite(cell) == chal


def test_adaptive_lucky_challenger_falls_back_and_moved_elite_competes(scn: Scenario) -> None:
    st = _adaptive(scn)
    inc = _seed_elite(st, 1, 0.5, 1, A)
    # the challenger's first sample said A; its next one says B (where it belongs): with the
    # two averaged it leaves A's cell and takes the empty cell of its mean instead
    fake = Scripted({1: [A], 2: [B]})
    chal = _challenge(st, fake, 2, 0.6, A, left=100)
    a_cell = int(st.archive.cell_of([inc])[0])
    assert st.archive.elite(a_cell) == inc and st.archive.count[inc] == 10
    assert st.archive.cell[chal] >= 0 and int(st.archive.cell[chal]) != a_cell
    # an elite whose new sample moves it out of its cell is re-filed where its mean now is
    st2 = _adaptive(scn)
    inc2 = _seed_elite(st2, 1, 0.5, 1, A)
    fake2 = Scripted({1: [B, B, B], 2: [A]})
    c2 = _challenge(st2, fake2, 2, 0.6, A, left=100)
    assert st2.archive.elite(a_cell) == c2
    assert st2.archive.cell[inc2] >= 0 and int(st2.archive.cell[inc2]) != a_cell


def test_adaptive_never_exceeds_the_budget(scn: Scenario) -> None:
    st = _adaptive(scn, max_samples=10)
    _seed_elite(st, 1, 0.5, 8, A)
    fake = Scripted({1: [A], 2: [A]})
    chal = _challenge(st, fake, 2, 0.6, A, left=3)
    assert sum(len(ids) for ids, _ in fake.calls) == 3
    assert st.archive.cell[chal] == -1  # could not be decided within the budget: dropped


def test_deep_grid_parents_fitness_proportional_within_a_cell(scn: Scenario) -> None:
    dg = DeepGrid(scenario=scn, batch=4, init=4, evals=5, mutation="uniform",
                  rng=np.random.default_rng(3), init_rng=np.random.default_rng(1), depth=3)
    arc = dg.archive
    s = arc.new(np.stack([_genome(i, f) for i, f in enumerate((0.6, 0.3, 0.1))]),
                np.array([0.6, 0.3, 0.1]))
    arc.accumulate(s, np.tile(A, (3, 5, 1)))
    for x in s:
        arc.place(int(x))
    picks = dg._deep_parents(20000)
    freq = np.bincount(picks, minlength=3) / picks.size
    np.testing.assert_allclose(freq, [0.6, 0.3, 0.1], atol=0.015)


def test_archive_sampling_reevaluates_the_least_sampled_elites(scn: Scenario) -> None:
    st = ArchiveSampling(scenario=scn, batch=2, init=2, evals=5, mutation="uniform",
                         rng=np.random.default_rng(0), init_rng=np.random.default_rng(1),
                         depth=2, reeval_share=0.5)
    arc = st.archive
    cells = [[0.55, 0.105 + 0.1 * i, 0.55] for i in range(4)]
    for i, (n, where) in enumerate(zip((4, 1, 3, 1), cells, strict=True)):
        s = int(arc.new(_genome(i, 0.5)[None], np.array([0.5]))[0])
        arc.accumulate([s] * n, np.tile(where, (n, 5, 1)))
        arc.place(s)
    fake = Scripted({i: [c] for i, c in enumerate(cells)})
    st.run_generation(1, fake, budget_samples=100)
    reeval = [ids for ids, new in fake.calls if new == 0]
    assert sorted(reeval[0]) == [1, 3]  # the two elites with one sample, one more each
    assert arc.count[1] == 10 and arc.count[3] == 10 and arc.count[0] == 20
    # the end of the budget (final_share): only re-evaluation, a generation's worth of
    # samples (2 offspring + 2), handed to the lowest counts first
    st._final, st.budget = 0.5, 20
    elites = arc.elite_slots()
    counts = {int(e): int(arc.count[e]) for e in elites}
    want = []
    for _ in range(4):  # water filling, ties to the lower cell (elites are in cell order)
        e = min(counts, key=lambda k: (counts[k], list(counts).index(k)))
        want.append(int(arc.genome[e, 0]))
        counts[e] += 5
    fake.calls.clear()
    st.run_generation(2, fake, budget_samples=10)
    assert fake.calls == [(want, 0)]


# ------------------------------------------------------------------------------ runs
@pytest.mark.parametrize("noise", ROBUST)
def test_budget_is_spent_exactly_and_counted(reference: dict[str, Repertoire], scn: Scenario,
                                             noise: str, tmp_path: Path) -> None:
    res = evolve(tmp_path / "r", scn, noise=noise, progress=False, figure=False, **BUDGET)
    same_repertoire(res.repertoire, reference[noise])  # deterministic
    sims = (20 + 20 * 3) * 5
    assert res.totals.simulations == sims == res.config.simulations
    assert res.totals.resimulations > 0 and res.totals.genomes < 80
    assert res.totals.simulations == 5 * res.totals.genomes + res.totals.resimulations
    rep = res.repertoire
    assert np.all(rep.elites.n_evals % 5 == 0) and rep.elites.n_evals.max() > 5
    assert rep.provenance.extra["noise"] == noise
    assert rep.provenance.extra["budget_simulations"] == sims
    assert f"--noise {noise}" in rep.provenance.source
    summary = json.loads((tmp_path / "r" / "run.json").read_text())
    assert summary["budget_simulations"] == sims == summary["totals"]["simulations"]
    assert summary["config"]["noise"] == noise
    rows = (tmp_path / "r" / "log.csv").read_text().splitlines()
    assert rows[0].endswith(",resimulations") and int(rows[-1].split(",")[2]) == sims
    # every elite sits in the cell of its stored mean
    cells = scn.archive.flat_index(scn.archive.index_of(rep.elites.descriptor))
    np.testing.assert_array_equal(cells, rep.elites.index)


@pytest.mark.parametrize("noise", ROBUST)
def test_stop_and_resume_equals_uninterrupted(reference: dict[str, Repertoire], scn: Scenario,
                                              tmp_path: Path, noise: str) -> None:
    d = tmp_path / "run"
    with pytest.raises(EvolutionInterrupted):  # before the initial batch
        evolve(d, scn, noise=noise, progress=False, figure=False, stop_after=0, **BUDGET)
    with pytest.raises(EvolutionInterrupted):
        evolve(d, resume=True, progress=False, figure=False, stop_after=2)
    state, arrays = read_checkpoint(d / CHECKPOINT)
    assert state["next_generation"] == 2 and "strategy" in state
    assert "deep_genome" in arrays
    res = evolve(d, resume=True, progress=False, figure=False)
    same_repertoire(res.repertoire, reference[noise])
    assert res.totals.simulations == (20 + 20 * 3) * 5


@pytest.fixture(scope="module")
def workers(scn: Scenario):
    b = ProcessBackend(scn, 2)
    yield b
    b.close()


@pytest.mark.parametrize("noise", ROBUST)
def test_worker_processes_equal_in_process(reference: dict[str, Repertoire], scn: Scenario,
                                           tmp_path: Path, noise: str,
                                           workers: ProcessBackend) -> None:
    """Another backend, one numba thread per worker, other chunks: the same result."""
    res = evolve(tmp_path / "p", scn, noise=noise, backend=workers, progress=False,
                 figure=False, **BUDGET)
    same_repertoire(res.repertoire, reference[noise])


def test_seed_changes_the_result(reference: dict[str, Repertoire], scn: Scenario,
                                 tmp_path: Path) -> None:
    res = evolve(tmp_path / "s", scn, noise="archive-sampling", progress=False, figure=False,
                 **dict(BUDGET, seed=6))
    assert res.repertoire.repertoire_id != reference["archive-sampling"].repertoire_id


def test_extend_robust_run(reference: dict[str, Repertoire], scn: Scenario,
                           tmp_path: Path) -> None:
    """Raising --generations on resume raises the budget; the run continues from there (not
    the uninterrupted result: the last generation of the shorter run was sized to its budget,
    so only the total is checked)."""
    d = tmp_path / "run"
    evolve(d, scn, noise="deep-grid", progress=False, figure=False, **dict(BUDGET,
                                                                           generations=1))
    res = evolve(d, resume=True, generations=3, progress=False, figure=False)
    assert res.totals.simulations == (20 + 20 * 3) * 5


@pytest.mark.parametrize("noise", ROBUST)
def test_killed_subprocess_resumes_exactly(scn: Scenario, tmp_path: Path, noise: str) -> None:
    """kill -9 a real robust run mid-way, resume it: the uninterrupted run's result."""
    b = dict(BUDGET, generations=30, batch=10)
    ref = evolve(tmp_path / "ref", scn, noise=noise, progress=False, figure=False,
                 **b).repertoire
    p = tmp_path / "small.yaml"
    p.write_text(scn.yaml_text)
    d = tmp_path / "run"
    args = ["evolve", "--scenario", str(p), "--out", str(d), "--quiet", "--noise", noise]
    args += [f"--{k}={v}" for k, v in b.items()]
    proc = _cli(*args)
    _wait_rows(d / "log.csv", 3, proc)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)
    assert proc.returncode == -signal.SIGKILL
    assert not (d / "repertoire.npz").exists(), "the run finished before kill -9"
    res = evolve(d, resume=True, progress=False, figure=False)
    same_repertoire(res.repertoire, ref)


# ------------------------------------------------------------------------------ bad input
def test_cli_noise_flags_and_refusals(scn: Scenario, tmp_path: Path,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    from repertoires.cli_evolve import main

    p = tmp_path / "small.yaml"
    p.write_text(scn.yaml_text)
    d = tmp_path / "run"
    base = ["evolve", "--scenario", str(p), "--quiet", "--init", "5", "--batch", "5",
            "--generations", "1"]
    assert main([*base, "--out", str(d), "--noise", "archive-sampling", "--depth", "2",
                 "--reeval-share", "0.25"]) == 0
    cfg = json.loads((d / "run.json").read_text())["config"]
    assert cfg["noise"] == "archive-sampling"
    assert cfg["noise_params"] == {"depth": 2, "reeval_share": 0.25, "final_share": 0.0}
    capsys.readouterr()
    for extra, msg in (
            (["--noise", "adaptive", "--depth", "3"], "--depth does not apply to --noise "
                                                      "adaptive"),
            (["--noise", "deep-grid", "--evals", "2"], "multiple of the scenario's 5 emitter "
                                                       "cases"),
            (["--noise", "deep-grid", "--emitter", "cma_me"], "works with --noise plain"),
            (["--max-samples", "3"], "does not apply to --noise plain")):
        assert main([*base, "--out", str(tmp_path / "x"), *extra]) == 2, extra
        assert msg in capsys.readouterr().err
    assert main(["evolve", "--out", str(d), "--resume", "--noise", "adaptive"]) == 2
    assert "--noise (archive-sampling in the checkpoint, adaptive given)" in \
        capsys.readouterr().err
    assert main(["evolve", "--out", str(d), "--resume", "--depth", "3"]) == 2
    assert "--depth (2 in the checkpoint, 3 given)" in capsys.readouterr().err
    with pytest.raises(EvolveError, match="--noise must be one of"):
        evolve(tmp_path / "z", scn, noise="nosuch")


def test_checkpoint_without_noise_fields_still_resumes(scn: Scenario, tmp_path: Path) -> None:
    """A plain checkpoint written before --noise existed (no noise config, no resimulations,
    13-column log rows) continues as a plain run."""
    import io
    import zipfile

    d = tmp_path / "run"
    b = dict(BUDGET, evals=2)
    ref = evolve(tmp_path / "ref", scn, progress=False, figure=False, **b).repertoire
    with pytest.raises(EvolutionInterrupted):
        evolve(d, scn, progress=False, figure=False, stop_after=2, **b)
    with np.load(d / CHECKPOINT) as z:
        members = {k: z[k] for k in z.files}
    state = json.loads(str(members["state"]))
    for key in ("noise", "noise_params"):
        del state["config"][key]
    del state["totals"]["resimulations"]
    for row in state["log"]:
        del row["resimulations"]
    members["state"] = np.array(json.dumps(state))
    buf = io.BytesIO()
    np.savez(buf, **members)
    (d / CHECKPOINT).write_bytes(buf.getvalue())
    assert zipfile.is_zipfile(d / CHECKPOINT)
    res = evolve(d, resume=True, progress=False, figure=False)
    same_repertoire(res.repertoire, ref)
    assert res.config.noise == "plain"


# ------------------------------------------------------------------------------ predictions
class _InterruptAt:
    """A backend that raises KeyboardInterrupt (as Ctrl-C would) on its ``at``-th call."""

    def __init__(self, inner, at: int) -> None:
        self._inner, self._at, self.calls = inner, at, 0
        self.description = inner.description
        self.disabled_inputs = inner.disabled_inputs

    def evaluate(self, *a, **kw):
        self.calls += 1
        if self.calls == self._at:
            raise KeyboardInterrupt
        return self._inner.evaluate(*a, **kw)

    def close(self) -> None:
        pass


def test_predict_at_the_end_and_after_an_interruption(reference: dict[str, Repertoire],
                                                      scn: Scenario, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    import repertoires.predictions
    from repertoires.backends import LocalBackend
    from repertoires.evolve import PREDICTION_CHECKPOINT
    from repertoires.predictions import add_predictions

    want = add_predictions(reference["deep-grid"], evals=8, seed=0)
    res = evolve(tmp_path / "a", scn, noise="deep-grid", predict=8, progress=False,
                 figure=False, **BUDGET)
    p = Repertoire.load(tmp_path / "a" / "repertoire.npz").predictions
    assert p is not None and set(p.evals.tolist()) == {8}
    for f in ("mean", "q10", "q90"):
        np.testing.assert_array_equal(getattr(p, f), getattr(want.predictions, f), err_msg=f)
    assert res.repertoire.repertoire_id == reference["deep-grid"].repertoire_id
    summary = json.loads((tmp_path / "a" / "run.json").read_text())
    assert summary["predictions"]["simulations"] == 8 * len(want)
    assert summary["totals"]["simulations"] == (20 + 20 * 3) * 5  # not in the budget
    # Ctrl-C during the predictions (the evolution is finished, 16 elites per prediction
    # slice): --resume finishes them from their checkpoint
    monkeypatch.setattr(repertoires.predictions, "SLICE_ROWS", 16)
    local = LocalBackend(scn)
    probe = _InterruptAt(local, at=10**9)  # counts the evolution's backend calls
    evolve(tmp_path / "probe", scn, noise="deep-grid", backend=probe, progress=False,
           figure=False, **BUDGET)
    calls = probe.calls
    d = tmp_path / "b"
    with pytest.raises(EvolutionInterrupted):
        evolve(d, scn, noise="deep-grid", predict=8, backend=_InterruptAt(local, calls + 2),
               progress=False, figure=False, **BUDGET)
    assert (d / PREDICTION_CHECKPOINT).exists() and not (d / "repertoire.npz").exists()
    back = evolve(d, resume=True, progress=False, figure=False)  # --predict from the checkpoint
    for f in ("mean", "q10", "q90"):
        np.testing.assert_array_equal(getattr(back.repertoire.predictions, f),
                                      getattr(want.predictions, f), err_msg=f)
    assert not (d / PREDICTION_CHECKPOINT).exists()


# ------------------------------------------------------------------------------ iso_line
def test_iso_line_operator_is_ribs_and_fixed_by_the_generator(scn: Scenario) -> None:
    """emitters.iso_line: ribs' Iso+LineDD with a seed from the generator (so the strategy's
    checkpointed generator state fixes the offspring), clipped to the genome bounds."""
    from ribs.emitters.operators import IsoLineOperator

    from repertoires.emitters import ISO_SIGMA_SHARE, LINE_SIGMA, iso_line

    lo, hi = scn.bounds_arrays()
    g = np.random.default_rng(1)
    a, b = lo + g.random((50, 32)) * (hi - lo), lo + g.random((50, 32)) * (hi - lo)
    r1, r2 = np.random.default_rng(7), np.random.default_rng(7)
    out = iso_line(a, b, r1, lo, hi)
    np.testing.assert_array_equal(out, iso_line(a, b, r2, lo, hi))
    assert out.shape == (50, 32) and np.all(out >= lo) and np.all(out <= hi)
    seed = int(np.random.default_rng(7).integers(0, 2**63 - 1))
    raw = IsoLineOperator(iso_sigma=ISO_SIGMA_SHARE * (hi - lo), line_sigma=LINE_SIGMA,
                          seed=seed).ask(np.stack([a, b]))
    np.testing.assert_array_equal(out, np.clip(raw, lo, hi))
    assert not np.array_equal(out, iso_line(a, b, r1, lo, hi))  # the generator moved on


@pytest.mark.parametrize("noise", ROBUST)
def test_robust_strategies_breed_with_iso_line(reference: dict[str, Repertoire],
                                               scn: Scenario, tmp_path: Path,
                                               noise: str) -> None:
    """--emitter iso_line with a robust strategy: the same budget, another repertoire than the
    paper operator's, deterministic, and a stopped run resumes to the same result."""
    kw = dict(BUDGET, noise=noise, emitter="iso_line", progress=False, figure=False)
    full = evolve(tmp_path / "full", scn, **kw)
    rep = full.repertoire
    assert full.totals.simulations == (20 + 20 * 3) * 5
    assert rep.provenance.extra["emitter"] == "iso_line"
    assert "--emitter iso_line" in rep.provenance.source
    assert rep.repertoire_id != reference[noise].repertoire_id
    lo, hi = scn.bounds_arrays()
    assert np.all(rep.elites.genome >= lo) and np.all(rep.elites.genome <= hi)
    d = tmp_path / "stopped"
    with pytest.raises(EvolutionInterrupted):
        evolve(d, scn, stop_after=2, **kw)
    same_repertoire(evolve(d, resume=True, progress=False, figure=False).repertoire, rep)
