"""``mfswarm bench sim`` flags after the benchmark's name (argparse REMAINDER swallows them):
they must be honoured or refused, never ignored while the default benchmark overwrites
``bench/results/sim.json``."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from onboard.cliutil import standalone
from sim import cli_bench


def run(argv: list[str]) -> int:
    """As the mfswarm dispatcher runs it (MfswarmError -> one line, exit code 2)."""
    return standalone(cli_bench.register, argv)


@pytest.fixture()
def results_untouched():
    shipped = cli_bench.BENCH_DIR / "results" / "sim.json"
    before = shipped.read_bytes() if shipped.exists() else None
    yield
    after = shipped.read_bytes() if shipped.exists() else None
    assert after == before, "bench/results/sim.json was overwritten"


def test_flags_after_the_name_are_honoured(tmp_path: Path, results_untouched) -> None:
    out = tmp_path / "sim.json"
    assert run(["bench", "sim", "--genomes", "3", "--evals", "2", "--out", str(out),
                "--scenario", "frontiers2020"]) == 0
    r = json.loads(out.read_text())
    assert r["simulations"] == 6 and r["scenario"] == "frontiers2020"


def test_help_after_the_name_prints_help(capsys: pytest.CaptureFixture[str],
                                         results_untouched) -> None:
    with pytest.raises(SystemExit) as exc:
        run(["bench", "sim", "--help"])
    assert exc.value.code == 0
    assert "usage: mfswarm bench sim" in capsys.readouterr().out


def test_unknown_flag_is_refused(capsys: pytest.CaptureFixture[str], results_untouched) -> None:
    assert run(["bench", "sim", "--bogus"]) == 2
    assert "unrecognised arguments --bogus" in capsys.readouterr().err
