"""Behaviour transitions (``analyze transitions``; the paper's Figure 9).

A pair ``A:B`` flies primitive A for ``switch_s`` = 900 s and then B until 1800 s (the
scenario lengthened to 1800 s, without the stop after the last snapshot). Run ``r`` flies
emitter case ``r mod 5`` from stream ``(seed + r, 0, r mod 5)``. Every ``sample_s`` seconds
(t = sample_s, 2 sample_s, ..., < 1800) we record

* **exploration surrogate**: the rate of new cell visits since the previous sample, relative to
  a straight flight at full speed: (cell entries in (t - sample_s, t]) / (agents * v_max *
  sample_s / cell_size); 1 = every agent enters a new cell every cell_size / v_max seconds. It is
  not a maximum: an agent zig-zagging over a cell corner enters a cell at every physics step, so
  the surrogate is bounded only by cell_size / (v_max * dt) (10 in the presets);
* **network coverage**: the network descriptor of that instant (union area of the largest
  group's discs / (n pi R^2 / 2), capped at 1, with the scenario's grouping and disc rules);
* **localization spread**: the localization descriptor of that instant (mean distance of every
  agent's last ``history`` predictions, one every ``prediction_period_steps`` steps, from their
  mean / normaliser, capped at 1).

A run halted by the scenario's stall rule is padded to the full length (no new visits, network
and localization held; counted as ``stalled_runs``). Curves are averaged over the runs (mean and
population std per sample). Files:
``transitions.csv`` (pair, t_s, mean and std per metric), ``transitions.png`` (one column per
pair, dashed line at the switch), ``summary.json`` (per pair the means before and after).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mfbase.errors import MfswarmError
from repertoires.analysis.budgets import Budget
from repertoires.analysis.io import long_scenario, new_figure, save_figure, write_csv, write_json
from repertoires.repertoire import Repertoire
from sim import Scenario
from sim.descriptors import localization_value, network_percent
from sim.trace import Trace, simulate_trace

METRICS = ("exploration_surrogate", "network", "localization")
DEFAULT_PAIRS: tuple[tuple[str, str], ...] = (("LLL", "HHH"), ("HHH", "LLL"), ("LHL", "HLH"))
SWITCH_S = 900.0
DURATION_S = 1800.0


def parse_pairs(text: str | None) -> list[tuple[str, str]] | None:
    """``"A:B,C:D"`` -> [(A, B), (C, D)]; None -> None."""
    if text is None:
        return None
    pairs = []
    for part in text.split(","):
        a, sep, b = part.strip().partition(":")
        if not sep or not a or not b:
            raise MfswarmError(f"--pairs: {part!r} is not FROM:TO (e.g. LLL:HHH,HHH:LLL)")
        pairs.append((a, b))
    return pairs


def trace_curves(trace: Trace, scn: Scenario, sample_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The three metrics of one trace.

    Returns:
        (times (S,) [s], values (S, 3)) in the order of :data:`METRICS`.
    """
    dt = trace.dt_s
    every = max(1, int(round(sample_s / dt)))
    T = trace.positions.shape[0]
    steps = np.arange(every, T, every)
    d = scn.descriptors
    ffi = d.network_grouping == "ffi2020"
    poly = d.network_disc == "polygon64"
    n = trace.positions.shape[1]
    max_entries = n * scn.vehicle.max_speed_mps * every * dt / scn.cell_size_m
    total = trace.counts.reshape(T, -1).sum(axis=1).astype(np.float64)
    period = scn.localization.prediction_period_steps
    H = scn.localization.history
    out = np.zeros((steps.size, 3))
    for j, s in enumerate(steps):
        out[j, 0] = (total[s] - total[s - every]) / max_entries
        out[j, 1] = min(1.0, network_percent(np.ascontiguousarray(trace.positions[s]),
                                             scn.comm_radius_m, ffi, poly, d.network_pi))
        idx = s - period * np.arange(H)
        idx = idx[idx >= period]
        if idx.size:
            hist = np.ascontiguousarray(trace.predictions[idx].transpose(1, 0, 2))
            out[j, 2] = localization_value(hist, np.full(n, idx.size, dtype=np.int64),
                                           d.localization_normaliser_m)
    return steps * dt, out


def _pad(v: np.ndarray, S: int) -> np.ndarray:
    """Extend a stalled run's (s, 3) curves to S samples: the swarm has stopped, so no new visits
    (exploration 0) and network / localization held at their last values."""
    if v.shape[0] >= S:
        return v[:S]
    last = v[-1] if v.shape[0] else np.zeros(3)
    pad = np.tile(last, (S - v.shape[0], 1))
    pad[:, 0] = 0.0
    return np.concatenate([v, pad])


def run_transitions(rep: Repertoire, out: Path, budget: Budget, *, seed: int = 0,
                    pairs: list[tuple[str, str]] | None = None,
                    runs: int | None = None) -> dict[str, Any]:
    """Average the transition curves of each pair over the runs (module docstring)."""
    from repertoires.analysis.primitives import labelled

    out.mkdir(parents=True, exist_ok=True)
    rep = labelled(rep)
    have = rep.labels
    if pairs is None:
        pairs = [p for p in DEFAULT_PAIRS if p[0] in have and p[1] in have]
        if not pairs:
            raise MfswarmError("none of the default transition pairs (LLL:HHH, HHH:LLL, "
                               "LHL:HLH) exist in the repertoire; give --pairs FROM:TO")
    for a, b in pairs:
        for lab in (a, b):
            if lab not in have:
                raise MfswarmError(f"--pairs: label {lab!r} not in the repertoire; it has "
                                   f"{', '.join(sorted(have))}")
    runs = int(runs or budget.transition_runs)
    scn = long_scenario(rep.scenario, DURATION_S)
    n_em = len(scn.emitters)
    rows = []
    curves: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    summary_pairs = {}
    for a, b in pairs:
        ga, gb = rep[a].genome, rep[b].genome
        vals = []
        times = np.zeros(0)
        for r in range(runs):
            tr = simulate_trace(ga, scn, seed=seed + r, emitter_index=r % n_em, genome_after=gb,
                                switch_s=SWITCH_S)
            times, v = trace_curves(tr, scn, budget.transition_sample_s)
            vals.append(v)
        S = max(v.shape[0] for v in vals)
        times = np.arange(1, S + 1) * budget.transition_sample_s
        stalled = sum(v.shape[0] < S for v in vals)
        arr = np.stack([_pad(v, S) for v in vals])
        m, s = arr.mean(axis=0), arr.std(axis=0)
        name = f"{a}:{b}"
        curves[name] = (times, m, s)
        for j in range(S):
            rows.append([name, float(times[j]), *(x for k in range(3) for x in (m[j, k],
                                                                                s[j, k]))])
        before = times <= SWITCH_S
        summary_pairs[name] = {
            "samples": int(S), "stalled_runs": int(stalled),
            "before": {METRICS[k]: float(m[before, k].mean()) for k in range(3)},
            "after": {METRICS[k]: float(m[~before, k].mean()) for k in range(3)}}
    header = ["pair", "t_s"] + [f"{k}_{x}" for k in METRICS for x in ("mean", "std")]
    write_csv(out / "transitions.csv", header, rows)
    _figure(out / "transitions.png", curves, runs)
    summary = {"analysis": "transitions", "budget": budget.name, "seed": seed, "runs": runs,
               "switch_s": SWITCH_S, "duration_s": DURATION_S,
               "sample_s": budget.transition_sample_s, "scenario": rep.scenario.name,
               "pairs": summary_pairs, "files": ["transitions.csv", "transitions.png"]}
    write_json(out / "summary.json", summary)
    return summary


def _figure(path: Path, curves: dict[str, Any], runs: int) -> None:
    names = list(curves)
    fig = new_figure((3.4 * len(names), 6.0))
    axes = fig.subplots(3, len(names), squeeze=False, sharex=True)
    for c, name in enumerate(names):
        t, m, s = curves[name]
        for k in range(3):
            ax = axes[k, c]
            ax.plot(t, m[:, k], color="tab:blue", lw=1)
            ax.fill_between(t, m[:, k] - s[:, k], m[:, k] + s[:, k], color="tab:blue",
                            alpha=0.2, lw=0)
            ax.axvline(SWITCH_S, color="k", ls="--", lw=0.8)
            ax.set_ylim(bottom=0)
            ax.tick_params(labelsize=7)
            if c == 0:
                ax.set_ylabel(METRICS[k].replace("_", " "), fontsize=8)
            if k == 0:
                ax.set_title(f"{name.replace(':', ' -> ')}", fontsize=9)
            if k == 2:
                ax.set_xlabel("time [s]", fontsize=8)
    fig.suptitle(f"behaviour transitions at t = {SWITCH_S:g} s, mean +- std over {runs} runs",
                 fontsize=9)
    save_figure(fig, path, dpi=100)
