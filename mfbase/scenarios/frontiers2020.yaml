# The published model of Engebraaten et al. (2020), reproduced faithfully, quirks included.
# Every constant of the model lives here; docs/model.md (MODEL x.y = its section x.y).
schema: 1
name: frontiers2020
description: >-
  Faithful reproduction of the Frontiers 2020 model, including the evaluation quirks
  (network grouping bug, 64-gon discs, 3.14, stall-check aliasing, 11x101x11 archive).
agents: 10                       # MODEL 0
area:                            # x east, y north, metres from the south-west corner
  width_m: 1000
  height_m: 1000
  origin_lat_deg: 59.8900        # south-west corner, WGS84 (used by the MAVLink simulator)
  origin_lon_deg: 10.6200
  origin_alt_m: 0.0
start:
  positions: integer_uniform     # each coordinate a uniform integer in 0..size (MODEL 2.2)
time:
  duration_s: 900                # MODEL 0, 1.3
  physics_dt_s: 1.0
  controller_period_s: 0.5
  snapshot_period_s: 200         # snapshots at 0, 200, ..., 800
  stop_after_last_snapshot: true # nothing after the last snapshot affects a descriptor
vehicle:
  max_speed_mps: 10
  max_accel_mps2: 1
coverage:
  cell_size_m: 100               # 10 x 10 shared count grid (MODEL 4.1)
comm:
  radius_m: 200                  # links at distance strictly < 200 m (MODEL 4.2)
rf:                              # MODEL 4.3: 10 log10(100) - 10 alpha log10(d) + N(0, 2^2)
  tx_power_db: 20
  path_loss_exponent: 2
  noise_std_db: 2
emitters: [[200, 200], [200, 800], [800, 800], [800, 200], [500, 500]]   # case i -> E[i mod 5]
localization:
  prediction_period_steps: 5
  samples_per_prediction: 3
  candidates: 60
  history: 20
controller:                      # MODEL 5; the same in every preset
  neighbours: 6
  setpoint_gain_mps: 10
  input_divisor: 8
  exponent_clip: 8
  min_spread_m: 1.0e-5
  least_visited_min_weight: 0.01
stall:                           # MODEL 1.5
  period_s: 10
  min_displacement_m: 0.1
  reference: ffi2020_aliased     # the reference is the raw position of the step after a check
descriptors:                     # MODEL 6
  exploration_normaliser: auto   # agents * v_max * duration / cell / cells = 9
  network_grouping: ffi2020      # drops the agent that bridges two groups
  network_disc: polygon64        # shapely's 64-gon buffer
  network_pi: 3.14
  localization_normaliser_m: 500
genome:
  bounds: code                   # k [-5, 5], t [-0.5, 0.5], c [0, 1000], sigma [0, 100]
archive:                         # MODEL 8: the original 11 x 11 x 101 grid, in our axis order
  dims: [11, 101, 11]            # (exploration, network, localization)
  ranges: [[0.0, 1.1], [0.0, 1.01], [0.0, 1.1]]
  binning: ffi2020               # trunc(v / (1 / (D - 1)) + 1e-5), clipped
evolution:                       # MODEL 7, 8
  mutation: ffi2020              # the gene-index bug: c1 and s1 never mutate
  mutation_sigma: {k: 1.0, t: 0.1, c: 100.0, sigma: 10.0}
  init: 200
  batch: 200
  generations: 200
  evals: 5
