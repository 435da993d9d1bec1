"""Issue 16, items 7-9 and 13: hostile or careless scenario files, genomes and output paths get a
one-line error (exit 2) before any work, through the project's one error mechanism."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from mfbase.cliutil import standalone
from mfbase.errors import MfswarmError
from mfbase.scenario import Scenario, ScenarioError
from repertoires import cli_evolve, cli_simulate
from sim import cli_mavsim, evaluate
from sim.trace import simulate_trace

BASE = Scenario.load("default").yaml_text


def variant(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def bomb(levels: int = 9, width: int = 9) -> str:
    """Nested anchors: ``width ** levels`` values once expanded (387 M for 9 x 9), 100 bytes."""
    parts = ["&a0 [" + ",".join(["1"] * width) + "]"]
    parts += [f"&a{i} [" + ",".join([f"*a{i - 1}"] * width) + "]" for i in range(1, levels + 1)]
    return "[" + ", ".join(parts) + "]"


def one_line_error(capsys: pytest.CaptureFixture[str], *words: str) -> str:
    cap = capsys.readouterr()
    err = cap.err
    assert err.count("\n") == 1 and "error:" in err and "Traceback" not in err, err
    for w in words:
        assert w in err, (w, err)
    return cap.out


GENOME = "0.1 " * 32


@pytest.fixture()
def genome_file(tmp_path: Path) -> Path:
    p = tmp_path / "g.txt"
    p.write_text(GENOME)
    return p


# ------------------------------------------------------------------ item 7: the YAML loader


@pytest.mark.timeout(30)
@pytest.mark.parametrize("where", ["emitters", "agents", "description"])
def test_alias_bomb_is_refused_at_once(where: str, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str],
                                       genome_file: Path) -> None:
    if where == "description":
        text = BASE.replace("description: >-", f"description: {bomb()}\nxdescription: >-")
    else:
        text = re.sub(rf"^{where}:.*$", f"{where}: {bomb()}", BASE, flags=re.M)
    p = variant(tmp_path, "bomb.yaml", text)
    with pytest.raises(ScenarioError, match="alias bomb"):
        Scenario.load(p)
    assert standalone(cli_simulate.register, ["simulate", "--genome", str(genome_file),
                                              "--scenario", str(p)]) == 2
    one_line_error(capsys, "alias bomb", str(p))
    assert standalone(cli_evolve.register, ["evolve", "--scenario", str(p), "--out",
                                            str(tmp_path / "run")]) == 2
    one_line_error(capsys, "alias bomb")
    # a few aliases are fine: a YAML feature, not an attack
    ok = BASE.replace("emitters: [[200, 200]", "emitters: [&e [200, 200], *e").replace(
        "agents: 10", "agents: &n 10\nxx: *n").replace("\nxx: *n", "")
    assert Scenario.from_yaml(ok).emitters[:2] == ((200.0, 200.0), (200.0, 200.0))


@pytest.mark.timeout(30)
def test_deep_nesting_and_recursive_aliases_are_refused(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str],
                                                         genome_file: Path) -> None:
    deep = variant(tmp_path, "deep.yaml",
                   BASE.replace("agents: 10 ", "agents: " + "[" * 20000 + "]" * 20000 + " "))
    with pytest.raises(ScenarioError, match="nested deeper than 32"):
        Scenario.load(deep)
    assert standalone(cli_simulate.register, ["simulate", "--genome", str(genome_file),
                                              "--scenario", str(deep)]) == 2
    one_line_error(capsys, "nested deeper")
    with pytest.raises(ScenarioError, match="refers to its own anchor"):
        Scenario.from_yaml(BASE.replace("emitters: [[200, 200]", "emitters: &r [*r"))


def test_file_that_is_not_utf8_text_or_too_large(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str],
                                                 genome_file: Path) -> None:
    latin = tmp_path / "latin1.yaml"
    latin.write_bytes(BASE.replace("Frontiers", "Fr\xf6ntiers").encode("latin-1"))
    with pytest.raises(ScenarioError, match=r"not UTF-8 text \(byte 0xf6"):
        Scenario.load(latin)
    assert standalone(cli_simulate.register, ["simulate", "--genome", str(genome_file),
                                              "--scenario", str(latin)]) == 2
    one_line_error(capsys, "not UTF-8")
    big = variant(tmp_path, "big.yaml", BASE + ("# padding\n" * 110_000))
    with pytest.raises(ScenarioError, match="more than a scenario's 1,000,000"):
        Scenario.load(big)
    with pytest.raises(ScenarioError, match="more than a scenario's 1,000,000"):
        Scenario.from_yaml(BASE + ("# padding\n" * 110_000))


def test_yaml_errors_are_one_line_with_the_position() -> None:
    with pytest.raises(ScenarioError) as e:
        Scenario.from_yaml(BASE.replace("agents: 10", "agents: [10"), source="s.yaml")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith("s.yaml: not valid YAML at line")


def test_exponent_without_a_dot_is_a_number() -> None:
    """Item 16: YAML 1.1 reads ``1e-9`` as a string; scenarios read it as the number it is."""
    s = Scenario.from_yaml(BASE.replace("min_spread_m: 1.0e-5", "min_spread_m: 1e-9")
                           .replace("duration_s: 900", "duration_s: 9e2"))
    assert s.controller.min_spread_m == 1e-9 and s.time.duration_s == 900.0
    with pytest.raises(ScenarioError, match="expected number, got str 'long'"):
        Scenario.from_yaml(BASE.replace("duration_s: 900", "duration_s: long"))


def test_error_messages_quote_values_briefly() -> None:
    with pytest.raises(ScenarioError) as e:
        Scenario.from_yaml(BASE.replace("agents: 10", "agents: [" + ", ".join(["1"] * 5000)
                                        + "]"))
    assert len(str(e.value)) < 200


# ------------------------------------------------------------------ item 8: durations, sizes


@pytest.mark.parametrize("old,new,message", [
    ("duration_s: 900", "duration_s: 1e12", r"time.duration_s: at most 86400 s"),
    ("duration_s: 900", "duration_s: 86401", r"time.duration_s: at most 86400 s"),
    ("snapshot_period_s: 200", "snapshot_period_s: 1e12",
     r"time.snapshot_period_s: must be <= time.duration_s"),
    ("physics_dt_s: 1.0\n  controller_period_s: 0.5",
     "physics_dt_s: 0.0005\n  controller_period_s: 0.0005",
     r"time.physics_dt_s: 900 s in steps of 0.0005 s is 1,800,000 physics steps"),
    ("controller_period_s: 0.5", "controller_period_s: 0.0005",
     r"2,000 controller updates per physics step; at most 1,000"),
    ("cell_size_m: 100", "cell_size_m: 0.5", r"grid of 4,000,000 cells"),
    ("dims: [10, 100, 10]", "dims: [1000, 1000, 10]", r"archive.dims: 10,000,000 cells"),
    ("history: 20", "history: 100000", r"localization.history: at most 10,000"),
    ("duration_s: 900", "duration_s: " + "9" * 400, r"time.duration_s: must be finite"),
    ("ranges: [[0.0, 1.0]", "ranges: [[0.0, .inf]", r"archive.ranges: expected three"),
])
def test_sizes_beyond_what_the_kernels_hold_are_refused(old: str, new: str,
                                                        message: str) -> None:
    assert old in BASE
    with pytest.raises(ScenarioError, match=message):
        Scenario.from_yaml(BASE.replace(old, new, 1))


def test_the_limits_themselves_are_accepted() -> None:
    s = Scenario.from_yaml(BASE.replace("duration_s: 900", "duration_s: 86400")
                           .replace("snapshot_period_s: 200", "snapshot_period_s: 86400"))
    assert s.time.steps == 86_400 and s.time.n_snapshots == 1


def test_huge_duration_on_the_command_line_is_one_line(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str],
                                                       genome_file: Path) -> None:
    p = variant(tmp_path, "long.yaml", BASE.replace("duration_s: 900", "duration_s: 1e12"))
    for register, argv in ((cli_simulate.register, ["simulate", "--genome", str(genome_file)]),
                           (cli_evolve.register, ["evolve", "--out", str(tmp_path / "r")]),
                           (cli_mavsim.register, ["sim"])):
        assert standalone(register, [*argv, "--scenario", str(p)]) == 2
        one_line_error(capsys, "time.duration_s: at most 86400 s")


def test_a_trace_too_large_for_memory_is_refused_before_the_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], genome_file: Path) -> None:
    p = variant(tmp_path, "fine.yaml", BASE.replace("duration_s: 900", "duration_s: 86400")
                .replace("physics_dt_s: 1.0", "physics_dt_s: 0.1")
                .replace("controller_period_s: 0.5", "controller_period_s: 0.1")
                .replace("cell_size_m: 100", "cell_size_m: 10"))
    scn = Scenario.load(p)
    with pytest.raises(MfswarmError, match="needs .* GB"):
        simulate_trace(np.full(32, 0.1), scn)
    assert standalone(cli_simulate.register, ["simulate", "--genome", str(genome_file),
                                              "--scenario", str(p), "--trace",
                                              str(tmp_path / "t.npz")]) == 2
    assert one_line_error(capsys, "too long to trace") == ""


# ------------------------------------------------------------------ item 9: genome bounds


def test_out_of_bounds_genes_are_refused_everywhere(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    g = tmp_path / "g300.txt"
    g.write_text("0.1 " * 31 + "1e300")
    assert standalone(cli_simulate.register, ["simulate", "--genome", str(g)]) == 2
    out = one_line_error(capsys, f"genome file {g}: gene s8 = 1e+300 lies outside the "
                         "scenario 'default' bounds [0, 100]", "--scenario")
    assert out == ""  # nothing simulated
    scn = Scenario.load("default")
    bad = np.full((2, 32), 0.1)
    bad[1, 2] = -5.5
    with pytest.raises(ScenarioError, match=r"genome 1: gene k3 = -5.5 lies outside"):
        evaluate(bad, scn, evals=1)
    with pytest.raises(ScenarioError, match=r"genome: gene k3 = -5.5 lies outside"):
        simulate_trace(bad[1], scn)
    # the repertoire file check is the same one
    from repertoires import Repertoire, RepertoireError

    with pytest.raises(RepertoireError, match=r"genome: elite 1: gene k3 = -5.5 lies outside "
                       r"the scenario 'default' bounds \[-5, 5\]; wrong scenario\?"):
        Repertoire.from_arrays(scenario=scn, genome=bad, descriptor_mean=[[0.1] * 3, [0.5] * 3],
                               fitness=[1.0, 1.0], n_evals=1)
    # inside the bounds, and at them: fine
    edge = np.array([5.0] * 8 + [-0.5] * 8 + [1000.0] * 8 + [0.0] * 8)
    scn.check_genomes(edge)


# ------------------------------------------------------------------ item 13: output paths


@pytest.mark.parametrize("flag", ["--trace", "--plot"])
def test_missing_output_directory_is_refused_before_the_work(
        flag: str, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        genome_file: Path) -> None:
    target = tmp_path / "missing" / "dir" / "t.npz"
    assert standalone(cli_simulate.register, ["simulate", "--genome", str(genome_file),
                                              flag, str(target)]) == 2
    assert one_line_error(capsys, f"{flag} {target}: directory", "does not exist",
                          "mkdir -p") == ""
    assert standalone(cli_simulate.register, ["simulate", "--genome", str(genome_file),
                                              flag, str(tmp_path)]) == 2
    one_line_error(capsys, "is a directory")


def test_sim_stats_and_reevaluate_outputs_are_checked_first(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert standalone(cli_mavsim.register, ["sim", "--stats", str(tmp_path / "no" / "s.json"),
                                            "--gcs", "none"]) == 2
    one_line_error(capsys, "--stats", "does not exist")
    from repertoires.published import SHIPPED_NPZ

    assert standalone(cli_evolve.register, ["reevaluate", str(SHIPPED_NPZ), "--evals", "3",
                                            "--out", str(tmp_path / "no" / "r.npz")]) == 2
    assert one_line_error(capsys, "--out", "does not exist") == ""


@pytest.mark.timeout(30)
def test_repertoire_id_of_an_alias_bomb_scenario_does_not_expand_it(tmp_path: Path) -> None:
    """A repertoire file's scenario text is hashed for its id before it is validated: the
    hash reads it with the same bounded loader (and YAML 1.1, so no id changes)."""
    import dataclasses

    from onboard.repfile import canonical_scenario
    from repertoires import Repertoire, RepertoireError
    from repertoires.published import SHIPPED_NPZ

    text = re.sub(r"^emitters:.*$", f"emitters: {bomb()}", BASE, flags=re.M)
    assert canonical_scenario(text) == "raw:" + text
    assert canonical_scenario(BASE).startswith("{")
    rep = Repertoire.load(SHIPPED_NPZ)
    hostile = rep._replace(scenario=dataclasses.replace(rep.scenario, yaml_text=text))
    path = hostile.save(tmp_path / "hostile.npz")
    with pytest.raises(RepertoireError, match="alias bomb"):
        Repertoire.load(path)
