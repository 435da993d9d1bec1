"""Calibrate the closed-loop flight tests' thresholds on the batch simulator's single runs.

A flight test (tests/test_closed_loop.py) is one random draw: the nodes' asyncio timing is not
deterministic, so the same seed does not give the same flight. A threshold on one draw is only
a sound test if a correct system almost never crosses it and a broken one almost always does.
This script measures both on single runs of the batch simulator (the same controller code; the
closed loop agrees with it within the run-to-run spread, docs/closed_loop.md):

- HHH for 800 s: how often one run leaves the test's band (batch mean +- 3 std + 0.03 of 60
  evaluations), and the swarm's mean speed over the first 200 s (the "flies off" check).
- LHL switched to HLH at SWITCH_AT_S: the best network coverage over the 200 s before the
  switch (the "web formed" check), the mean network 100-200 s after it (the "web broke up"
  check), the mean speed then (the "keeps flying" check) — and LHL without the switch, to show
  the test notices a switch that never happened.

    python bench/flight_test_calibration.py [--runs 2000]

Prints the rates and writes bench/results/flight_test_calibration.json.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from sim.bench import write_json_atomic  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=2000, help="single runs per behaviour")
    ap.add_argument("--repertoire", default=str(ROOT / "repertoires/frontiers2020-published.npz"))
    ap.add_argument("--out", type=Path, default=ROOT / "bench/results/flight_test_calibration.json")
    a = ap.parse_args()

    from mfbase.scenario import Scenario
    from onboard.repfile import read_flight_repertoire
    from sim import evaluate
    from sim.flighttest import (
        BROKEN_MAX,
        FLIES_OFF_MPS,
        HHH_CELL,
        KEEPS_FLYING_MPS,
        SWITCH_AT_S,
        SWITCH_FROM,
        SWITCH_TO,
        WEB_MIN,
        mean_speed_mps,
        network_series,
    )
    from sim.trace import simulate_trace

    t_start = time.time()
    rep = read_flight_repertoire(a.repertoire)
    scn = Scenario.from_yaml(rep.scenario_yaml)
    hhh = rep.genome_of(rep.resolve(HHH_CELL))
    first, second = (rep.genome_of(rep.resolve(x)) for x in (SWITCH_FROM, SWITCH_TO))

    # HHH: the band the test draws (60 evaluations, seed 1) against many single runs
    band = evaluate(hhh, scn, evals=60, seed=1)
    mean, std = band.descriptors[0], band.descriptor_std[0]
    single = evaluate(hhh, scn, evals=a.runs, seed=777).per_eval[0]  # (runs, 3)
    outside = np.any(np.abs(single - mean) > 3.0 * std + 0.03, axis=1)

    sw = int(SWITCH_AT_S)
    flies_off, web, after, after_speed, control = [], [], [], [], []
    for s in range(a.runs):
        e = s % 5
        tr = simulate_trace(hhh, scn, seed=10_000 + s, emitter_index=e)
        flies_off.append(mean_speed_mps(tr.positions[0:200]))
        tr = simulate_trace(first, scn, seed=20_000 + s, emitter_index=e, genome_after=second,
                            switch_s=SWITCH_AT_S)
        web.append(network_series(tr.positions[sw - 200:sw:5], scn).max())
        after.append(network_series(tr.positions[sw + 100:sw + 200:5], scn).mean())
        after_speed.append(mean_speed_mps(tr.positions[sw + 100:sw + 200]))
        tr = simulate_trace(first, scn, seed=20_000 + s, emitter_index=e)
        control.append(network_series(tr.positions[sw + 100:sw + 200:5], scn).mean())
    flies_off, web, after = np.array(flies_off), np.array(web), np.array(after)
    after_speed, control = np.array(after_speed), np.array(control)

    def q(x: np.ndarray) -> dict:
        return {k: round(float(np.quantile(x, p)), 4)
                for k, p in (("min", 0), ("q0.1%", 0.001), ("q1%", 0.01), ("median", 0.5),
                             ("q99%", 0.99), ("max", 1))}

    res = {
        "runs": a.runs, "scenario": scn.name, "repertoire": Path(a.repertoire).name,
        "hhh_band": {"evals": 60, "mean": mean.tolist(), "std": std.tolist(),
                     "false_failure_rate": float(outside.mean())},
        "hhh_flies_off": {"threshold_mps": FLIES_OFF_MPS, "speed_0_200_mps": q(flies_off),
                          "false_failure_rate": float((flies_off <= FLIES_OFF_MPS).mean())},
        "switch": {
            "from": SWITCH_FROM, "to": SWITCH_TO, "at_s": SWITCH_AT_S,
            "web": {"threshold": WEB_MIN, "best_network_before": q(web),
                    "false_failure_rate": float((web < WEB_MIN).mean())},
            "broken": {"threshold": BROKEN_MAX, "mean_network_after": q(after),
                       "false_failure_rate": float((after > BROKEN_MAX).mean())},
            "keeps_flying": {"threshold_mps": KEEPS_FLYING_MPS, "speed_after_mps": q(after_speed),
                             "false_failure_rate": float((after_speed <= KEEPS_FLYING_MPS).mean())},
            "without_switch": {
                "mean_network_after": q(control),
                "pass_rate_if_never_switched": float((control <= BROKEN_MAX).mean())},
        },
        "wall_s": round(time.time() - t_start, 1),
    }
    any_fail = (outside | (flies_off <= FLIES_OFF_MPS)).mean()
    sw_fail = ((web < WEB_MIN) | (after > BROKEN_MAX) | (after_speed <= KEEPS_FLYING_MPS)).mean()
    res["false_failure_rate"] = {"hhh_test": float(any_fail), "switch_test": float(sw_fail)}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(a.out, res)
    print(f"{a.runs} single runs per behaviour ({res['wall_s']:.0f} s), scenario {scn.name}")
    print(f"HHH test: band {outside.mean():.2%} outside; speed 0-200 s {q(flies_off)} "
          f"(threshold {FLIES_OFF_MPS}); a correct run fails {any_fail:.2%}")
    print(f"{SWITCH_FROM}->{SWITCH_TO} at {SWITCH_AT_S:.0f} s: best network before {q(web)} "
          f"(>= {WEB_MIN}); network after {q(after)} (<= {BROKEN_MAX}); speed after "
          f"{q(after_speed)} (> {KEEPS_FLYING_MPS}); a correct run fails {sw_fail:.2%}")
    print(f"without the switch: network after {q(control)}; such a flight would pass "
          f"{(control <= BROKEN_MAX).mean():.2%} of the time")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
