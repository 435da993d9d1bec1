"""``mfswarm bench sim`` flags after the benchmark's name (argparse REMAINDER swallows them):
they must be honoured or refused, never ignored while the default benchmark overwrites
``bench/results/sim.json``."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mfbase.cliutil import standalone
from mfbase.errors import MfswarmError
from sim import cli_bench


def run(argv: list[str]) -> int:
    """As the mfswarm dispatcher runs it (MfswarmError -> one line, exit code 2)."""
    return standalone(cli_bench.register, argv)


@pytest.fixture()
def results_untouched():
    shipped = cli_bench.checkout_bench_dir() / "results" / "sim.json"
    before = shipped.read_bytes() if shipped.exists() else None
    yield
    after = shipped.read_bytes() if shipped.exists() else None
    assert after == before, "bench/results/sim.json was overwritten"


def test_flags_after_the_name_are_honoured(tmp_path: Path, results_untouched) -> None:
    out = tmp_path / "sim.json"
    assert run(["bench", "sim", "--genomes", "3", "--evals", "2", "--out", str(out),
                "--scenario", "frontiers2020", "--no-baseline"]) == 0
    r = json.loads(out.read_text())
    assert r["simulations"] == 6 and r["scenario"] == "frontiers2020"
    assert r["side_by_side"] is None


def test_help_after_the_name_prints_help(capsys: pytest.CaptureFixture[str],
                                         results_untouched) -> None:
    with pytest.raises(SystemExit) as exc:
        run(["bench", "sim", "--help"])
    assert exc.value.code == 0
    assert "usage: mfswarm bench sim" in capsys.readouterr().out


def test_unknown_flag_is_refused(capsys: pytest.CaptureFixture[str], results_untouched) -> None:
    assert run(["bench", "sim", "--bogus"]) == 2
    assert "unrecognised arguments --bogus" in capsys.readouterr().err


def test_the_scripts_are_found_in_the_checkout() -> None:
    """Run from this checkout, every script the command names is there (and nowhere else is
    looked at: the package does not import bench/)."""
    for name in cli_bench.SCRIPTS:
        assert (cli_bench.checkout_bench_dir(name) / f"bench_{name}.py").is_file()


@pytest.mark.parametrize("layout", ["site-packages", "no bench", "another project"])
def test_installed_without_a_checkout_is_a_clear_error(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
        layout: str, results_untouched) -> None:
    """Installed (the packages under site-packages, no bench/ beside them) or next to someone
    else's bench/: one line naming the fix, exit code 2, nothing run or written."""
    if layout != "site-packages":
        (tmp_path / "pyproject.toml").write_text('[project]\nname = "other"\n'
                                                 if layout == "another project"
                                                 else '[project]\nname = "mfswarm"\n')
    if layout == "another project":
        (tmp_path / "bench").mkdir()
        (tmp_path / "bench" / "bench_gcs.py").write_text("raise SystemExit(7)\n")
    monkeypatch.setattr(cli_bench, "_PACKAGE_ROOT", tmp_path)
    assert run(["bench", "gcs"]) == 2
    err = capsys.readouterr().err
    assert "source checkout" in err and "pip install -e ." in err and str(tmp_path) in err
    assert run(["bench", "sim", "--no-baseline", "--genomes", "2"]) == 2
    assert "give --out FILE" in capsys.readouterr().err


def test_missing_baseline_commit_is_a_clear_error(capsys: pytest.CaptureFixture[str],
                                                  results_untouched) -> None:
    assert run(["bench", "sim", "--baseline", "0123456789abcdef", "--genomes", "2"]) == 2
    err = capsys.readouterr().err
    assert "0123456789abcdef" in err and "--no-baseline" in err


def test_baseline_tree_is_extracted_once(tmp_path: Path) -> None:
    from sim.bench import baseline_tree

    repo = tmp_path / "repo"
    repo.mkdir()
    git = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run(["git", "init", "-q", str(repo)], check=True)
    (repo / "sim").mkdir()
    (repo / "sim" / "kernel.py").write_text("OLD = 1\n")
    subprocess.run([*git, "add", "-A"], check=True)
    subprocess.run([*git, "commit", "-q", "-m", "old"], check=True)
    commit = subprocess.run([*git, "rev-parse", "HEAD"], check=True, capture_output=True,
                            text=True).stdout.strip()
    (repo / "sim" / "kernel.py").write_text("NEW = 2\n")
    tree = baseline_tree(commit[:7], repo=repo, into=tmp_path / "baseline")
    assert (tree / "sim" / "kernel.py").read_text() == "OLD = 1\n"
    (tree / "marker").write_text("kept")
    assert baseline_tree(commit, repo=repo, into=tmp_path / "baseline") == tree
    assert (tree / "marker").exists()  # reused, not extracted again
    not_a_clone = tmp_path / "tarball"
    not_a_clone.mkdir()
    with pytest.raises(MfswarmError, match="not a git clone"):
        baseline_tree(commit, repo=not_a_clone, into=tmp_path / "b2")


def test_side_by_side_alternates_two_kernels() -> None:
    """The side-by-side machinery on the current tree against itself: both workers run the same
    batches (same descriptors, bit for bit, from two processes) and every pair is timed."""
    from mfbase.scenario import Scenario
    from sim.bench import REPO_ROOT, side_by_side

    lo, hi = Scenario.load("default").bounds_arrays()
    g = np.random.default_rng(0).uniform(lo, hi, (4, 32))
    r = side_by_side(REPO_ROOT, REPO_ROOT, "default", g, evals=1, pairs=2)
    m = r["first_batch_mean_descriptors"]
    assert m["old"] == m["new"]
    for key in ("all_threads", "one_thread"):
        x = r[key]
        assert len(x["old_wall_s"]) == len(x["new_wall_s"]) == len(x["ratio_per_pair"]) == 2
        assert all(t > 0 for t in x["old_wall_s"] + x["new_wall_s"])
    assert r["one_thread"]["simulations"] == 1 and r["all_threads"]["simulations"] == 4


@pytest.mark.parametrize(("text", "problem"), [
    ('{"runs": {"a": 1}', "is not JSON"),        # cut short
    ('[1, 2, 3]\n', "holds a JSON list, not an object"),
    (b"\xff\xfe\x00".decode("latin-1"), "cannot be read"),  # not UTF-8
])
def test_read_results_sets_a_corrupt_file_aside_instead_of_losing_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, problem: str) -> None:
    """A results file that is not a JSON object is renamed beside itself, byte for byte, with
    a warning naming it and the problem, and the benchmark starts a new one; a good file is
    read, a missing one is an empty start."""
    from sim.bench import read_results

    good = tmp_path / "good.json"
    good.write_text('{"flight": {"wall_s": 21.7}}\n')
    assert read_results(good) == {"flight": {"wall_s": 21.7}}
    assert read_results(tmp_path / "none.json") == {}
    bad = tmp_path / "lockstep.json"
    bad.write_bytes(text.encode("latin-1"))
    assert read_results(bad) == {}
    assert not bad.exists()
    [kept] = tmp_path.glob("lockstep.json.corrupt-*")
    assert kept.read_bytes() == text.encode("latin-1")
    err = capsys.readouterr().err
    assert f"results file {bad} {problem}" in err and kept.name in err
