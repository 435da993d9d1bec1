"""Scenario loading and validation; the CLI's answer to bad input."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from mfbase.scenario import BOUNDS_PAPER_TEXT, Scenario, ScenarioError

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_TEXT = Scenario.load("default").yaml_text


def flatten(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict) and k not in ("mutation_sigma",):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def test_presets_differ_only_in_named_keys():
    a = flatten(yaml.safe_load(Scenario.load("frontiers2020").yaml_text))
    b = flatten(yaml.safe_load(DEFAULT_TEXT))
    diff = sorted(k for k in a if a[k] != b[k])
    assert diff == sorted([
        "name", "description", "stall.reference", "descriptors.network_grouping",
        "descriptors.network_disc", "descriptors.network_pi", "archive.dims", "archive.ranges",
        "archive.binning", "evolution.mutation"])


def test_derived_constants():
    s = Scenario.load("frontiers2020")
    assert s.descriptors.exploration_normaliser == 9.0
    assert s.time.steps == 900 and s.time.ticks_per_step == 2 and s.time.n_snapshots == 5
    assert s.grid_shape == (10, 10)
    assert s.archive.dims == (11, 101, 11)


def test_archive_binning_rules():
    f = Scenario.load("frontiers2020").archive
    # the +1e-5 keeps the float mean of m/45 in its bin (MODEL 8)
    assert f.index_of([0.19999999999999998, 1.0, 0.35]).tolist() == [2, 100, 3]
    d = Scenario.load("default").archive
    assert d.index_of([1.0, 0.999, 0.0]).tolist() == [9, 99, 0]
    assert d.flat_index((6, 55, 6)) == (6 * 100 + 55) * 10 + 6


def test_paper_text_bounds_option():
    s = Scenario.from_yaml(DEFAULT_TEXT.replace("bounds: code", "bounds: paper_text"))
    assert s.genome_bounds == BOUNDS_PAPER_TEXT
    lo, hi = s.bounds_arrays()
    assert lo[:8].tolist() == [-2.0] * 8 and hi[:8].tolist() == [2.0] * 8


@pytest.mark.parametrize("old,new,message", [
    ("  duration_s: 900", "  duraton_s: 900", r"time.duraton_s: unknown key \(did you mean"),
    ("  duration_s: 900", "  duration_s: -5", r"time.duration_s: must be > 0, got -5"),
    ("  duration_s: 900", "  duration_s: long", r"time.duration_s: expected number, got str"),
    ("agents: 10", "agents: 10.5", r"agents: expected integer"),
    ("agents: 10", "agents: true", r"agents: expected integer"),
    ("  radius_m: 200", "", r"comm.radius_m: missing key"),
    ("  network_grouping: components", "  network_grouping: cliques",
     r"descriptors.network_grouping: must be one of"),
    ("emitters: [[200, 200]", "emitters: [[2000, 200]", r"emitters\[0\]: .* outside the area"),
    ("  controller_period_s: 0.5", "  controller_period_s: 0.3",
     r"controller_period_s: must divide"),
    ("  exponent_clip: 8", "  exponent_clip: 800",
     r"controller.exponent_clip: must be in \(0, 700\]"),
])
def test_bad_scenarios_name_the_key(old, new, message):
    assert old in DEFAULT_TEXT
    with pytest.raises(ScenarioError, match=message):
        Scenario.from_yaml(DEFAULT_TEXT.replace(old, new, 1))


def test_unknown_preset_lists_the_presets():
    with pytest.raises(ScenarioError, match="default, frontiers2020"):
        Scenario.load("frontiers2021")


def _cli(*args, cwd=None):
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-m", "mfswarm_cli", *args], capture_output=True,
                          text=True, cwd=cwd or ROOT, env=env, timeout=120)


@pytest.mark.parametrize("case", ["misspelt", "type", "negative"])
def test_cli_bad_scenario_exits_2_with_one_line(tmp_path, case):
    text = {"misspelt": DEFAULT_TEXT.replace("  max_speed_mps: 10", "  max_sped_mps: 10"),
            "type": DEFAULT_TEXT.replace("  cell_size_m: 100", "  cell_size_m: [100]"),
            "negative": DEFAULT_TEXT.replace("  duration_s: 900", "  duration_s: -900")}[case]
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    g = tmp_path / "g.txt"
    g.write_text(" ".join(["0.1"] * 32))
    r = _cli("simulate", "--genome", str(g), "--scenario", str(f), "--runs", "1")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in r.stderr
    key = {"misspelt": "vehicle.max_sped_mps", "type": "coverage.cell_size_m",
           "negative": "time.duration_s"}[case]
    assert key in lines[0]


@pytest.mark.parametrize("content,needle", [
    (" ".join(["0.5"] * 31), "expected 32 numbers"),
    (" ".join(["0.5"] * 31 + ["nan"]), "not finite"),
    ("k1,k2\nfoo,bar", "cannot read numbers"),
])
def test_cli_bad_genome_exits_2(tmp_path, content, needle):
    g = tmp_path / "g.csv"
    g.write_text(content)
    r = _cli("simulate", "--genome", str(g), "--runs", "1")
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_cli_genome_file_with_header_runs(tmp_path):
    g = tmp_path / "g.csv"
    cols = [f"{p}{i}" for p in "ktcs" for i in range(1, 9)]
    g.write_text(",".join(cols) + "\n" + ",".join(["0.3"] * 8 + ["-0.1"] * 8 + ["300"] * 8
                                                 + ["40"] * 8) + "\n")
    r = _cli("simulate", "--genome", str(g), "--runs", "2")
    assert r.returncode == 0, r.stderr
    assert "exploration" in r.stdout and "fitness" in r.stdout
