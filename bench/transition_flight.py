"""A behaviour transition in closed loop: fly LHL (a still, spread-out network) with `mfswarm sim`
+ `mfswarm onboard --sim 10`, switch to HLH (roaming, low network) at t = 900 s as in the paper,
fly on to 1800 s, and plot speed, network coverage and exploration rate over time.

    python bench/transition_flight.py [--speed 10] [--out docs/figures/transition_flight.png]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=10.0)
    ap.add_argument("--first", default="LHL")
    ap.add_argument("--second", default="HLH")
    ap.add_argument("--switch-at", type=float, default=900.0)
    ap.add_argument("--duration", type=float, default=1800.0)
    ap.add_argument("--out", type=Path, default=ROOT / "docs/figures/transition_flight.png")
    a = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from onboard.coverage import enter_cells
    from sim.flighttest import fly, network_series

    rep = str(ROOT / "repertoires/frontiers2020-published.npz")
    # a 60-minute battery: the default 30-minute pack would call RTL before 1800 s of flight
    r = fly(10, a.speed, rep, a.first, seed=11, emitter=4, duration_s=a.duration,
            switch_to=a.second, switch_at_s=a.switch_at, sim_args=("--battery-minutes", "60"))
    scn = r["scenario"]
    t = np.arange(0.0, a.duration - 1.0, 1.0)
    pos = r["log"].sampled_positions(t, interpolate=True)  # speeds from telemetry
    speed = np.linalg.norm(np.diff(pos, axis=0), axis=2).mean(axis=1)
    net = network_series(pos[::10], scn)  # the scenario's descriptor rules
    nx, ny = scn.grid_shape
    counts = np.zeros((nx, ny), dtype=np.int64)
    prev = np.full((pos.shape[1], 2), -1, dtype=np.int64)
    visits = np.zeros(len(t))
    for k in range(len(t)):
        entered = np.zeros(pos.shape[1], dtype=bool)
        enter_cells(np.ascontiguousarray(pos[k]), scn.cell_size_m, counts, prev, entered)
        visits[k] = entered.sum()
    rate = np.convolve(visits, np.ones(60) / 60, mode="same") * 60
    fig, axes = plt.subplots(3, 1, figsize=(7.5, 6.5), sharex=True)
    axes[0].plot(t[1:], speed, lw=0.8)
    axes[0].set_ylabel("mean speed [m/s]")
    axes[1].plot(t[::10], net, lw=0.8, color="tab:green")
    axes[1].set_ylabel("network coverage")
    axes[2].plot(t, rate, lw=0.8, color="tab:orange")
    axes[2].set_ylabel("cell entries / min")
    axes[2].set_xlabel("time since engage [s]")
    for ax in axes:
        ax.axvline(a.switch_at, color="k", ls="--", lw=0.8)
    axes[0].set_title(f"closed loop (mfswarm sim + onboard, 10 drones): {a.first} -> "
                      f"{a.second} at {a.switch_at:g} s", fontsize=10)
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=120)
    print(f"before: speed {speed[int(a.switch_at) - 300:int(a.switch_at)].mean():.2f} m/s, "
          f"network {net[int(a.switch_at) // 10 - 30:int(a.switch_at) // 10].mean():.3f}; "
          f"after: speed {speed[-300:].mean():.2f} m/s, network {net[-30:].mean():.3f}")
    print(f"written {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
