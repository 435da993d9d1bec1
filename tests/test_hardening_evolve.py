"""Issue 16 item 11: ``evolve --resume`` never rewrites a run's history, and one damaged
checkpoint costs one generation, not the run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mfbase.cliutil import standalone
from repertoires import cli_evolve
from repertoires.evolve import CHECKPOINT, PREVIOUS, EvolutionInterrupted, evolve, read_checkpoint
from repertoires.repertoire import Repertoire
from sim import Scenario

BUDGET = {"init": 10, "batch": 10, "generations": 3, "evals": 1, "seed": 3}


@pytest.fixture(scope="module")
def scn_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    text = Scenario.load("default").yaml_text.replace("duration_s: 900", "duration_s: 200")
    text = text.replace("snapshot_period_s: 200", "snapshot_period_s: 100")
    p = tmp_path_factory.mktemp("scn") / "small.yaml"
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory, scn_path: Path) -> Path:
    d = tmp_path_factory.mktemp("runs") / "done"
    evolve(d, Scenario.load(scn_path), progress=False, figure=False, **BUDGET)
    return d


def snapshot(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.iterdir())}


def test_resume_with_fewer_generations_is_refused_and_changes_nothing(
        finished: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = snapshot(finished)
    assert standalone(cli_evolve.register, ["evolve", "--out", str(finished), "--resume",
                                            "--generations", "1", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "has already done 3 generations" in err
    assert "--generations 3 or more" in err and "nothing was changed" in err
    assert snapshot(finished) == before
    # the same budget (or none given) is a finished run: nothing to do, history unchanged
    assert standalone(cli_evolve.register, ["evolve", "--out", str(finished), "--resume",
                                            "--quiet"]) == 0
    rep = Repertoire.load(finished / "repertoire.npz")
    assert rep.provenance.budget["generations"] == 3
    assert rep.provenance.budget["simulations"] == (10 + 3 * 10) * 1


def test_previous_checkpoint_is_kept_one_generation_behind(finished: Path) -> None:
    now, _ = read_checkpoint(finished / CHECKPOINT)
    prev, _ = read_checkpoint(finished / PREVIOUS)
    assert now["next_generation"] == 4 and prev["next_generation"] == 3


@pytest.mark.parametrize("damage", ["truncate", "delete"])
def test_a_damaged_checkpoint_resumes_from_the_previous_one(
        damage: str, finished: Path, scn_path: Path, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    d = tmp_path / "run"
    with pytest.raises(EvolutionInterrupted):
        evolve(d, Scenario.load(scn_path), progress=False, figure=False, stop_after=2, **BUDGET)
    ck = d / CHECKPOINT
    if damage == "truncate":
        ck.write_bytes(ck.read_bytes()[: ck.stat().st_size // 2])
    else:
        ck.unlink()
    capsys.readouterr()
    res = evolve(d, resume=True, progress=False, figure=False)
    err = capsys.readouterr().err
    assert "resuming from the previous checkpoint" in err and "(at generation 1)" in err
    ref = Repertoire.load(finished / "repertoire.npz")
    assert res.repertoire.repertoire_id == ref.repertoire_id
    np.testing.assert_array_equal(res.repertoire.elites.genome, ref.elites.genome)
    assert res.totals.simulations == (10 + 3 * 10) * 1  # no generation counted twice
    rows = (d / "log.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == [0, 1, 2, 3]
    assert (d / "checkpoint.damaged").exists() == (damage == "truncate")
