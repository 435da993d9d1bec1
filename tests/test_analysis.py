"""``mfswarm analyze``: every analysis at the quick budget, checking the numbers it writes."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from mfbase.errors import MfswarmError
from repertoires.analysis import (
    ablation,
    evolution,
    figures_extra,
    noise,
    report,
    traces,
    transitions,
)
from repertoires.analysis import uncertainty as unc
from repertoires.analysis.budgets import BUDGETS, get_budget
from repertoires.repertoire import Repertoire
from sim import Scenario, evaluate

QUICK = get_budget("quick")


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def default_scn() -> Scenario:
    return Scenario.load("default")


# ----------------------------------------------------------------------------- budgets
def test_budgets_grow_and_paper_matches_the_paper() -> None:
    names = list(BUDGETS)
    assert names == ["quick", "small", "medium", "paper"]
    sims = [BUDGETS[n].evolution.simulations for n in names]
    assert sims == sorted(sims)
    p = BUDGETS["paper"]
    assert p.uncertainty_runs == p.transition_runs == 1000
    assert (p.evolution.init, p.evolution.batch, p.evolution.generations) == (200, 200, 200)
    assert p.ablation_runs == 8 and p.noise_evals == (1, 5, 10) and p.reevals == (20, 50, 100)
    with pytest.raises(MfswarmError, match="quick"):
        get_budget("huge")


# ----------------------------------------------------------------------------- uncertainty
@pytest.fixture(scope="module")
def uncertainty_out(tmp_path_factory: pytest.TempPathFactory, published: Repertoire) -> Path:
    out = tmp_path_factory.mktemp("unc")
    unc.run_uncertainty(published, out, QUICK, seed=3, labels=["LLL", "HHH", "HM7"])
    return out


def test_uncertainty_histograms_and_stats(uncertainty_out: Path, published: Repertoire) -> None:
    h = rows(uncertainty_out / "histograms.csv")
    st = {r["label"]: r for r in rows(uncertainty_out / "stats.csv")}
    assert set(st) == {"LLL", "HHH", "HM7"}
    per = evaluate(np.stack([published[lab].genome for lab in ("LLL", "HHH", "HM7")]),
                   published.scenario, evals=QUICK.uncertainty_runs, seed=3).per_eval
    for p, lab in enumerate(("LLL", "HHH", "HM7")):
        for d, name in enumerate(unc.DESCRIPTORS):
            bins = [r for r in h if r["label"] == lab and r["descriptor"] == name]
            counts = np.array([int(r["count"]) for r in bins])
            assert len(bins) == 10 and counts.sum() == QUICK.uncertainty_runs
            mean = float(st[lab][f"{name}_mean"])
            std = float(st[lab][f"{name}_std"])
            assert mean == pytest.approx(per[p, :, d].mean(), abs=1e-12)
            assert std == pytest.approx(per[p, :, d].std(), abs=1e-12)
            occupied = [i for i, c in enumerate(counts) if c]
            lo = float(bins[occupied[0]]["lo"])
            hi = float(bins[occupied[-1]]["hi"])
            assert lo - 1e-12 <= min(mean, 1.0) <= hi + 1e-12
    ell = {r["label"]: r for r in rows(uncertainty_out / "ellipses.csv")}
    for lab in st:
        assert float(ell[lab]["radius_network"]) == pytest.approx(float(st[lab]["network_std"]))
        assert float(ell[lab]["radius_exploration"]) == pytest.approx(
            float(st[lab]["exploration_std"]))
    # LLL hardly explores; HHH roams
    assert float(st["LLL"]["exploration_mean"]) < float(st["HHH"]["exploration_mean"])
    s = json.loads((uncertainty_out / "summary.json").read_text())
    assert s["runs"] == QUICK.uncertainty_runs
    assert (uncertainty_out / "histograms.png").stat().st_size > 1000
    assert (uncertainty_out / "ellipses.png").stat().st_size > 1000


def test_histogram_counts_out_of_range_in_edge_bins() -> None:
    h = unc.histogram(np.array([-0.1, 0.0, 0.05, 0.999, 1.0, 1.3]), 0.0, 1.0)
    assert h.sum() == 6 and h[0] == 3 and h[9] == 3


def test_unknown_label_is_a_clear_error(published: Repertoire, tmp_path: Path) -> None:
    with pytest.raises(MfswarmError, match="XYZ"):
        unc.run_uncertainty(published, tmp_path, QUICK, labels=["XYZ"])


# ----------------------------------------------------------------------------- transitions
def test_transitions_curves(published: Repertoire, tmp_path: Path) -> None:
    s = transitions.run_transitions(published, tmp_path, QUICK, seed=1,
                                    pairs=[("LLL", "HHH")], runs=10)
    assert s["switch_s"] == 900.0 and s["runs"] == 10
    r = rows(tmp_path / "transitions.csv")
    t = np.array([float(x["t_s"]) for x in r])
    assert len(r) == 179 and t[0] == 10.0 and t[-1] == 1790.0  # every 10 s up to 1800 s
    assert np.all(np.diff(t) == 10.0)
    ex = np.array([float(x["exploration_surrogate_mean"]) for x in r])
    net = np.array([float(x["network_mean"]) for x in r])
    # the surrogate's "maximum" 1 is one entry per agent per cell_size / v_max seconds along an
    # axis; a diagonal path crosses column and row lines, up to (sqrt(2) v T + 2 cell) / cell
    # entries per agent in T = 10 s: 3.41 times the normaliser (HHH's 10-run mean reaches 1.04)
    assert np.all((ex >= 0) & (ex <= 3.42)) and np.all((net > 0.19) & (net <= 1))
    before, after = t <= 900, t > 900
    # the still primitive explores less than the roaming one, on both sides of the switch
    assert ex[before].mean() < ex[after].mean()
    p = s["pairs"]["LLL:HHH"]
    assert p["before"]["exploration_surrogate"] == pytest.approx(ex[before].mean())
    assert p["before"]["network"] < p["after"]["network"]


def test_transition_pairs_parse() -> None:
    assert transitions.parse_pairs("LLL:HHH, HHH:LLL") == [("LLL", "HHH"), ("HHH", "LLL")]
    with pytest.raises(MfswarmError, match="FROM:TO"):
        transitions.parse_pairs("LLL")


# ----------------------------------------------------------------------------- traces
def test_traces_16_boundary_primitives(published: Repertoire, tmp_path: Path) -> None:
    s = traces.run_traces(published, tmp_path, QUICK)
    from repertoires.analysis.primitives import BOUNDARY_16

    # the 16 kinds the published file has: its labels follow the prediction means, and three
    # kinds (HL4, HH4, HH7) have no elite whose one flight qualifies
    have = [lab for lab in BOUNDARY_16 if lab in published.labels]
    assert s["labels"] == have and len(have) >= 12
    r = {x["label"]: x for x in rows(tmp_path / "traces.csv")}
    assert len(r) == len(have)
    assert float(r["LLL"]["path_length_m"]) < float(r["HHH"]["path_length_m"])
    assert float(r["LLL"]["cells_visited_fraction"]) < float(r["HHH"]["cells_visited_fraction"])
    assert (tmp_path / "traces.png").stat().st_size > 10_000


# ----------------------------------------------------------------------------- repertoire
def test_repertoire_figures(published: Repertoire, default_scn: Scenario,
                            tmp_path: Path) -> None:
    s = figures_extra.run_repertoire(published, tmp_path, QUICK, seed=0, scenario=default_scn)
    assert s["heatmap"]["elites"] == 2742
    prog = rows(tmp_path / "progression.csv")
    assert [int(x["generation"]) for x in prog] == [0, 1, 3]
    el = [int(x["elites"]) for x in prog]
    assert el == sorted(el) and el[0] <= QUICK.evolution.init  # MAP-Elites never loses cells
    final = Repertoire.load(tmp_path / "runs" / "quick-seed0" / "repertoire.npz")
    assert el[-1] == len(final)
    comb = rows(tmp_path / "combined.csv")
    per_run = [int(x["elites"]) for x in comb[:-1]]
    c = Repertoire.load(tmp_path / "combined.npz")
    assert comb[-1]["run"] == "combined" and int(comb[-1]["elites"]) == len(c)
    assert max(per_run) <= len(c) <= sum(per_run)
    assert len(rows(tmp_path / "curve.csv")) == QUICK.evolution.generations + 1
    cum = rows(tmp_path / "cumulative.csv")
    assert [int(x["runs_combined"]) for x in cum] == [1, 2]
    assert int(cum[0]["elites"]) == per_run[0] and int(cum[-1]["elites"]) == len(c)
    assert float(cum[-1]["qd_score"]) == pytest.approx(float(c.qd_score))
    assert s["reference"] is None  # the published repertoire is not of the `default` world
    for f in ("heatmap.png", "progression.png", "combined.png", "cumulative.png"):
        assert (tmp_path / f).stat().st_size > 1000
    # --runs 3: the two runs are reused, a third (seed 2) is evolved and merged
    s3 = figures_extra.run_repertoire(None, tmp_path, QUICK, seed=0, scenario=default_scn,
                                      runs=3)
    assert [r["elites"] for r in s3["runs"][:2]] == per_run and len(s3["runs"]) == 3
    assert (tmp_path / "runs" / "quick-seed2" / "repertoire.npz").exists()
    assert s3["combined"]["elites"] >= max(per_run)
    cum3 = [c["elites"] for c in s3["cumulative"]]
    assert cum3[:2] == [int(x["elites"]) for x in cum] and cum3 == sorted(cum3)
    # a reference repertoire of the evolutions' world is drawn and reported
    s4 = figures_extra.run_repertoire(final, tmp_path, QUICK, seed=0, scenario=default_scn,
                                      runs=3)
    assert s4["reference"]["elites"] == len(final)
    assert "reference (--repertoire)" in report.section(tmp_path)


def test_combine_keeps_the_fittest(published: Repertoire) -> None:
    e = published.elites
    half = Repertoire.from_arrays(scenario=published.scenario, genome=e.genome[:10],
                                  descriptor_mean=e.descriptor[:10], fitness=e.fitness[:10] / 2,
                                  n_evals=5)
    c = evolution.combine([half, published])
    assert len(c) == len(published)
    assert np.allclose(np.sort(c.elites.fitness), np.sort(e.fitness))


# ----------------------------------------------------------------------------- noise
def test_noise_table1(default_scn: Scenario, tmp_path: Path) -> None:
    s = noise.run_noise(default_scn, tmp_path, QUICK, seed=0)
    t = rows(tmp_path / "table1.csv")
    assert len(t) == len(QUICK.noise_evals) * len(QUICK.reevals)
    for r in t:
        assert 0 <= int(r["retained"]) <= int(r["elites"])
        assert 0 < int(r["elites_after"]) <= int(r["elites"])
        assert float(r["retained_pct"]) == pytest.approx(
            100 * int(r["retained"]) / int(r["elites"]))
    assert [(x["evolve_evals"], x["reeval_evals"]) for x in s["table1"]] == [
        (E, R) for E in QUICK.noise_evals for R in QUICK.reevals]
    for E in QUICK.noise_evals:
        assert (tmp_path / f"before_after_E{E}.png").stat().st_size > 1000
    from repertoires.analysis.report import section

    md = section(tmp_path)
    assert md.count("\n| ") == 1 + len(t) and f"| {t[0]['retained']} |" in md


# ----------------------------------------------------------------------------- ablation
def test_ablation(default_scn: Scenario, tmp_path: Path) -> None:
    s = ablation.run_ablation(default_scn, tmp_path, QUICK, seed=0, inputs=(0, 6, 7))
    counts = rows(tmp_path / "counts.csv")
    assert len(counts) == 4 * QUICK.ablation_runs
    tests = rows(tmp_path / "ranksum.csv")
    assert [r["condition"] for r in tests] == ["no0", "no6", "no7"]
    for r in tests:
        p, pb = float(r["p"]), float(r["p_bonferroni"])
        assert 0 <= p <= 1 and pb == pytest.approx(min(1.0, 3 * p))
    # disabling an input changes what is evolved
    params = rows(tmp_path / "params.csv")
    a_all = [float(r["mean_a100"]) for r in params if r["condition"] == "all" and r["mean_a100"]]
    a_no7 = [float(r["mean_a100"]) for r in params if r["condition"] == "no7" and r["mean_a100"]]
    assert a_all != a_no7
    # same seed, same genomes: with the emitter input off they fly (and land) differently
    r_all = Repertoire.load(tmp_path / "runs" / "quick-all-seed0" / "repertoire.npz")
    r_no7 = Repertoire.load(tmp_path / "runs" / "quick-no7-seed0" / "repertoire.npz")
    assert r_all != r_no7
    assert sorted(map(int, s["counts"]["all"])) == sorted(
        int(r["elites"]) for r in counts if r["condition"] == "all")
    assert (tmp_path / "boxplot.png").stat().st_size > 1000
    assert (tmp_path / "params_a100.png").stat().st_size > 1000


def test_rank_sum_test_is_exact_for_small_samples() -> None:
    # 8 runs vs 8, fully separated: exact two-sided p = 2 / C(16, 8)
    u, p = ablation.rank_sum_test(np.arange(8), np.arange(8) + 100)
    assert u == 0.0 and p == pytest.approx(2 / 12870)
    # 2 vs 2 can never reach 0.05 (exact 1/3; the normal approximation would say 0.12)
    assert ablation.rank_sum_test(np.array([1, 2]), np.array([5, 6]))[1] == pytest.approx(1 / 3)
    assert ablation.rank_sum_test(np.array([3, 3]), np.array([3, 3])) == (2.0, 1.0)
    # ties: the tie-corrected normal approximation, still a probability
    u, p = ablation.rank_sum_test(np.array([1, 1, 2, 9]), np.array([1, 4, 4, 8]))
    assert 0.0 < p <= 1.0 and 0.0 <= u <= 16.0


def test_force_at_matches_the_force_law() -> None:
    from onboard.controller import controller_constants

    g = np.zeros((1, 32))
    g[0, 0:8] = 1.0  # k
    g[0, 16:24] = 100.0  # c = 100 m: the sigmoid is 0 at r = c, the well term too
    g[0, 24:32] = 10.0
    a = ablation.force_at(g, controller_constants())
    assert np.allclose(a[0, [0, 1, 2, 3, 4, 5, 7]], 0.0) and a[0, 6] == 1.0
    assert ablation.bonferroni(np.array([0.01, 0.5]), 8).tolist() == [0.08, 1.0]


# ----------------------------------------------------------------------------- CLI
def test_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mfswarm_cli import main

    assert main(["analyze", "traces", "--budget", "quick", "--out", str(tmp_path / "t"),
                 "--labels", "LLL,HHH"]) == 0
    assert json.loads((tmp_path / "t" / "summary.json").read_text())["labels"] == ["LLL",
                                                                                  "HHH"]
    assert main(["analyze", "uncertainty", "--out", str(tmp_path / "u"), "--labels",
                 "NOPE"]) == 2
    assert "NOPE" in capsys.readouterr().err
    (tmp_path / "f").write_text("x")
    assert main(["analyze", "traces", "--out", str(tmp_path / "f")]) == 2


def test_run_evolution_reuses_and_refuses(default_scn: Scenario, tmp_path: Path) -> None:
    from repertoires.analysis.budgets import EvolutionBudget

    eb = EvolutionBudget(6, 6, 1, 1)
    a, stages = evolution.run_evolution(tmp_path, default_scn, eb, seed=2, stages=(0,))
    assert sorted(stages) == [0, 1] and len(stages[0]) <= len(a)
    b, _ = evolution.run_evolution(tmp_path, default_scn, eb, seed=2, stages=(0,))
    assert a == b
    with pytest.raises(MfswarmError, match="evals"):
        evolution.run_evolution(tmp_path, default_scn, eb, seed=2, evals=2)


def test_stalled_transition_runs_are_padded() -> None:
    v = np.array([[0.5, 0.3, 0.2], [0.1, 0.4, 0.25]])
    p = transitions._pad(v, 4)
    assert p.shape == (4, 3) and np.all(p[2:, 0] == 0) and np.all(p[2:, 1:] == v[-1, 1:])
