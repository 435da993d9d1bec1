"""The batch swarm simulator: one numba kernel that runs whole simulations (MODEL 1-6, 10).

A simulation follows MODEL 10's synchronous reference algorithm with MODEL 1.4's recommended
convention: controllers run on the complete post-step state; at each integer time the controller
ticks (history appends) come first, then the stall check, then the snapshot ("after step t-1"),
then all agents move; relay links and RSS samples use the post-move positions of all agents.
Start-up at t = 0 is strictly sequential over agents (MODEL 1.2).

The controller, coverage and PDOA functions are the ``onboard`` ones; the kernel only owns the
world (dynamics, RSS, schedule, snapshots) and the descriptors. Scenario constants arrive as a
float64 vector whose slots are the ``P_*`` constants below (see :func:`kernel_params`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from onboard.controller import (
    decode_genome,
    neighbour_orders,
    scenario_constants,
    swarm_lane_params,
    swarm_lanes,
    swarm_setpoints,
)
from onboard.coverage import enter_cell, least_visited_direction
from onboard.fastmath import fdiv
from onboard.pdoa import SEARCH_WORDS, pdoa_choose_at, pdoa_search_into, search_scratch_len
from onboard.rng import normal_pair_from_words, rng_advance, rng_new, rng_uniform, rng_word_at
from sim.descriptors import exploration_value, localization_value, network_percent
from sim.dynamics import step_agent
from sim.rf import rss_db

# Slots of the scenario parameter vector.
(P_AGENTS, P_WIDTH, P_HEIGHT, P_START_INTEGER, P_STEPS, P_DT, P_TICKS, P_SNAP_EVERY, P_N_SNAPS,
 P_STOP_AFTER_LAST, P_VMAX, P_AMAX, P_CELL, P_COMM_R, P_TX_DB, P_ALPHA, P_NOISE_DB, P_PRED_EVERY,
 P_PRED_USE, P_PRED_CAND, P_HIST, P_STALL_EVERY, P_STALL_MIN, P_STALL_ALIASED, P_EXPL_NORM,
 P_GROUPING_FFI, P_DISC_POLY, P_NET_PI, P_LOC_NORM, P_LEN) = range(30)


def kernel_params(scn) -> tuple[np.ndarray, np.ndarray]:
    """The scenario as (params (P_LEN,) float64, ctrl (CTRL_LEN,) float64) for the kernels."""
    p = np.zeros(P_LEN, dtype=np.float64)
    t = scn.time
    p[P_AGENTS] = scn.agents
    p[P_WIDTH] = scn.area.width_m
    p[P_HEIGHT] = scn.area.height_m
    p[P_START_INTEGER] = 1.0 if scn.start_positions == "integer_uniform" else 0.0
    p[P_STEPS] = t.steps
    p[P_DT] = t.physics_dt_s
    p[P_TICKS] = t.ticks_per_step
    p[P_SNAP_EVERY] = t.snapshot_every
    p[P_N_SNAPS] = t.n_snapshots
    p[P_STOP_AFTER_LAST] = 1.0 if t.stop_after_last_snapshot else 0.0
    p[P_VMAX] = scn.vehicle.max_speed_mps
    p[P_AMAX] = scn.vehicle.max_accel_mps2
    p[P_CELL] = scn.cell_size_m
    p[P_COMM_R] = scn.comm_radius_m
    p[P_TX_DB] = scn.rf.tx_power_db
    p[P_ALPHA] = scn.rf.path_loss_exponent
    p[P_NOISE_DB] = scn.rf.noise_std_db
    loc = scn.localization
    p[P_PRED_EVERY] = loc.prediction_period_steps
    p[P_PRED_USE] = loc.samples_per_prediction
    p[P_PRED_CAND] = loc.candidates
    p[P_HIST] = loc.history
    p[P_STALL_EVERY] = round(scn.stall.period_s / t.physics_dt_s)
    p[P_STALL_MIN] = scn.stall.min_displacement_m
    p[P_STALL_ALIASED] = 1.0 if scn.stall.reference == "ffi2020_aliased" else 0.0
    d = scn.descriptors
    p[P_EXPL_NORM] = d.exploration_normaliser
    p[P_GROUPING_FFI] = 1.0 if d.network_grouping == "ffi2020" else 0.0
    p[P_DISC_POLY] = 1.0 if d.network_disc == "polygon64" else 0.0
    p[P_NET_PI] = d.network_pi
    p[P_LOC_NORM] = d.localization_normaliser_m
    return p, scenario_constants(scn)


@njit(cache=True)
def predict_all(pos: np.ndarray, ex: float, ey: float, P: np.ndarray, rng: np.ndarray,
                rss: np.ndarray, z: np.ndarray, idx: np.ndarray, ux: np.ndarray,
                ux_y: np.ndarray, up: np.ndarray, scratch: np.ndarray, cs: np.ndarray,
                out: np.ndarray) -> None:
    """Every agent's prediction at one prediction step (MODEL 4.3): each agent offers a noisy
    RSS sample at its current position, and each predicting agent chooses
    ``samples_per_prediction`` of them and runs the PDOA search. Nothing moves between the
    agents' predictions, so the noise-free RSS of each position is computed once for all.

    Only the chosen samples' noise is drawn: the others' noise is independent of them and
    unused, so each prediction's distribution is the model's. The step's draws are one block
    of the generator's words, addressed by position (the generator is counter-based): n n_use
    choices (agent a's at a n_use + j), then the Box-Muller pairs of the n n_use noise values
    (both outputs of a pair used, drawn in one vectorised loop), then one word per agent (its
    search's candidate key, :data:`onboard.pdoa.SEARCH_WORDS`); the generator moves on past the
    block.

    Args:
        pos: (n, 2) positions [m]; ex, ey: emitter [m]; P: scenario vector; rng: (1,) state.
        rss: (n,), z: (n n_use rounded up to even,) float64, idx: (n,) int64, ux, ux_y, up:
            (n_use,) float64, scratch: float32 (pdoa's ``search_scratch_len``), cs: (1,) uint64
            scratch.
        out: (n, 2) predictions [m], written.
    """
    n = pos.shape[0]
    n_use = ux.shape[0]
    n_cand = int(P[P_PRED_CAND])
    tx = P[P_TX_DB]
    alpha = P[P_ALPHA]
    noise = P[P_NOISE_DB]
    for b in range(n):
        rss[b] = rss_db(pos[b, 0], pos[b, 1], ex, ey, tx, alpha)
    s = rng[0]
    w_noise = n * n_use
    n_pairs = z.shape[0] // 2
    for k in range(n_pairs):
        z0, z1 = normal_pair_from_words(rng_word_at(s, np.uint64(w_noise + 2 * k)),
                                        rng_word_at(s, np.uint64(w_noise + 2 * k + 1)))
        z[2 * k] = z0
        z[2 * k + 1] = z1
    w_cand = w_noise + 2 * n_pairs
    for a in range(n):
        pdoa_choose_at(n, n_use, s, a * n_use, idx)
        for j in range(n_use):
            b = idx[j]
            ux[j] = pos[b, 0]
            ux_y[j] = pos[b, 1]
            up[j] = rss[b] + noise * z[a * n_use + j]
        cs[0] = s
        rng_advance(cs, w_cand + a * SEARCH_WORDS)
        px, py = pdoa_search_into(ux, ux_y, up, n_cand, P[P_WIDTH], P[P_HEIGHT], alpha, cs,
                                  scratch)
        out[a, 0] = px
        out[a, 1] = py
    rng_advance(rng, w_cand + n * SEARCH_WORDS)


@njit(cache=True)
def simulate_one(genome: np.ndarray, genome_after: np.ndarray, switch_step: int,
                 enabled: np.ndarray, ex: float, ey: float, P: np.ndarray, ctrl: np.ndarray,
                 rng: np.ndarray, trace: bool, run_to_end: bool, tr_pos: np.ndarray,
                 tr_pred: np.ndarray,
                 tr_counts: np.ndarray) -> tuple[float, float, float, int, int]:
    """One simulation of a swarm flying ``genome``.

    Args:
        genome: (32,) float64. genome_after: (32,) flown from physics step ``switch_step`` on
            (pass the same genome and switch_step = -1 for none; the transitions experiment).
        enabled: (8,) bool controller inputs. ex, ey: emitter position [m].
        P: (P_LEN,) scenario vector. ctrl: (CTRL_LEN,) controller constants. rng: (1,) uint64 state.
        trace: record per-step positions (tr_pos (steps, n, 2)), latest predictions
            (tr_pred (steps, n, 2)) and cell counts (tr_counts (steps, nx, ny)) at t = 0..steps-1.
        run_to_end: keep simulating after the last snapshot (for traces).
    Returns:
        (exploration, network, localization, snapshots taken, steps recorded). Fewer than the
        scenario's snapshots means the stall rule halted the run (MODEL 6.1); the trace holds
        t = 0 .. steps recorded - 1.
    """
    n = int(P[P_AGENTS])
    width = P[P_WIDTH]
    height = P[P_HEIGHT]
    cell = P[P_CELL]
    nx = int(round(width / cell))
    ny = int(round(height / cell))
    steps = int(P[P_STEPS])
    dt = P[P_DT]
    ticks = int(P[P_TICKS])
    snap_every = int(P[P_SNAP_EVERY])
    n_snaps = int(P[P_N_SNAPS])
    pred_every = int(P[P_PRED_EVERY])
    hist_len = int(P[P_HIST])
    stall_every = int(P[P_STALL_EVERY])
    aliased = P[P_STALL_ALIASED] > 0.5
    vmax = P[P_VMAX]
    amax = P[P_AMAX]

    params = decode_genome(genome)
    pos = np.empty((n, 2))
    vel = np.zeros((n, 2))
    vsp = np.zeros((n, 2))
    counts = np.zeros((nx, ny), dtype=np.int64)
    prev = np.full((n, 2), -1, dtype=np.int64)  # each agent's cell
    newcell = np.zeros(n, dtype=np.bool_)
    lv = np.zeros((n, 2))
    lv_ok = np.zeros(n, dtype=np.bool_)
    pred = np.zeros((n, 2))
    hist = np.zeros((n, hist_len, 2))
    h_count = np.zeros(n, dtype=np.int64)
    h_next = np.zeros(n, dtype=np.int64)
    # each agent's emitter estimate is the mean of its predictions (MODEL 5): every agent
    # appends at the same ticks, so the count is one for all, a float64 (exact); sums and
    # means as flat (2 n,) views, (x, y) per agent, so that the per-step update vectorises
    emit_sum = np.zeros(2 * n)
    emit_n = 0.0
    stall_ref = np.empty((n, 2))
    snap_pos = np.zeros((n_snaps, n, 2))
    snap_expl = np.zeros(n_snaps)
    snap_loc = np.zeros(n_snaps)
    em = np.empty((n, 2))
    em_flat = em.reshape(2 * n)
    pred_flat = pred.reshape(2 * n)
    lanes = swarm_lanes(n)
    swarm_lane_params(params, n, ctrl, lanes)
    nb_d2 = np.empty(n)
    nb_i = neighbour_orders(n)  # kept sorted from step to step
    n_use = int(P[P_PRED_USE])
    idx = np.empty(n, dtype=np.int64)
    ux_ = np.empty(n_use)
    uy_ = np.empty(n_use)
    up_ = np.empty(n_use)
    search_ = np.empty(search_scratch_len(int(P[P_PRED_CAND]), n_use), dtype=np.float32)
    rss_ = np.empty(n)
    z_ = np.empty(2 * ((n * n_use + 1) // 2))
    cs_ = np.empty(1, dtype=np.uint64)

    # start positions (MODEL 2.2): each coordinate uniform
    for a in range(n):
        if P[P_START_INTEGER] > 0.5:
            pos[a, 0] = float(min(int(rng_uniform(rng) * (width + 1.0)), int(width)))
            pos[a, 1] = float(min(int(rng_uniform(rng) * (height + 1.0)), int(height)))
        else:
            pos[a, 0] = rng_uniform(rng) * width
            pos[a, 1] = rng_uniform(rng) * height

    # ---- start-up at t = 0, strictly sequential (MODEL 1.2). Nothing moves during it and the
    # predictions do not depend on the coverage counts, so all agents' predictions are made
    # first, in one block (their draws come before the least-visited tie-breaks').
    predict_all(pos, ex, ey, P, rng, rss_, z_, idx, ux_, uy_, up_, search_, cs_, pred)
    for a in range(n):
        enter_cell(pos[a, 0], pos[a, 1], cell, counts, prev, a)  # the start cell counts
        px = pred[a, 0]
        py = pred[a, 1]
        hist[a, 0, 0] = px
        hist[a, 0, 1] = py
        h_count[a] = 1
        h_next[a] = 1 % hist_len
        emit_sum[2 * a] += px
        emit_sum[2 * a + 1] += py
        ux, uy, ok = least_visited_direction(pos[a, 0], pos[a, 1], counts, cell, rng)
        lv[a, 0] = ux
        lv[a, 1] = uy
        lv_ok[a] = ok
    emit_n += 1
    for i in range(2 * n):
        em_flat[i] = fdiv(emit_sum[i], emit_n)
    # nothing has moved: every agent's setpoint from the complete start-up state
    swarm_setpoints(pos, lv, lv_ok, em, params, enabled, ctrl, lanes, nb_d2, nb_i, vsp)
    n_taken = 0
    snap_pos[0, :, :] = pos
    snap_expl[0] = exploration_value(counts, P[P_EXPL_NORM])
    snap_loc[0] = localization_value(hist, h_count, P[P_LOC_NORM])
    n_taken = 1
    stall_ref[:, :] = pos
    if trace:
        tr_pos[0] = pos
        tr_pred[0] = pred
        tr_counts[0] = counts

    recorded = 1
    for step in range(1, steps):
        if step == switch_step:
            params = decode_genome(genome_after)
            swarm_lane_params(params, n, ctrl, lanes)
        # ---- controller ticks after step-1, up to and including the integer tick at `step`.
        # Nothing moves between them: the first refreshes the least-visited direction of agents
        # that entered a new cell; each appends the latest prediction to the emitter history;
        # the setpoint of the last one (with all appends) is the one the step uses.
        for a in range(n):
            if newcell[a]:
                ux, uy, ok = least_visited_direction(pos[a, 0], pos[a, 1], counts, cell, rng)
                lv[a, 0] = ux
                lv[a, 1] = uy
                lv_ok[a] = ok
                newcell[a] = False
        emit_n += ticks
        for i in range(2 * n):  # branch-free and without numba's zero-divisor test: vectorises
            emit_sum[i] += ticks * pred_flat[i]
            em_flat[i] = fdiv(emit_sum[i], emit_n)
        swarm_setpoints(pos, lv, lv_ok, em, params, enabled, ctrl, lanes, nb_d2, nb_i, vsp)

        # ---- stall check (MODEL 1.5), then snapshot, both "after step-1"
        if step % stall_every == 0:
            moved = 0.0
            for a in range(n):
                dx = pos[a, 0] - stall_ref[a, 0]
                dy = pos[a, 1] - stall_ref[a, 1]
                moved += math.sqrt(dx * dx + dy * dy)
            if moved < P[P_STALL_MIN]:
                break
            stall_ref[:, :] = pos
        if step % snap_every == 0 and n_taken < n_snaps:
            snap_pos[n_taken, :, :] = pos
            snap_expl[n_taken] = exploration_value(counts, P[P_EXPL_NORM])
            snap_loc[n_taken] = localization_value(hist, h_count, P[P_LOC_NORM])
            n_taken += 1
            if n_taken == n_snaps and P[P_STOP_AFTER_LAST] > 0.5 and not run_to_end:
                break

        # ---- step block: move every agent, then its sensors
        set_ref = aliased and (step == 1 or step % stall_every == 0)
        for a in range(n):
            x, y, vx, vy, rx, ry = step_agent(pos[a, 0], pos[a, 1], vel[a, 0], vel[a, 1],
                                              vsp[a, 0], vsp[a, 1], dt, amax, vmax, width,
                                              height)
            pos[a, 0] = x
            pos[a, 1] = y
            vel[a, 0] = vx
            vel[a, 1] = vy
            if set_ref:  # the stored reference aliases the array the step updates in place
                stall_ref[a, 0] = rx
                stall_ref[a, 1] = ry
        for a in range(n):
            if enter_cell(pos[a, 0], pos[a, 1], cell, counts, prev, a):
                newcell[a] = True
        if step % pred_every == 0:
            predict_all(pos, ex, ey, P, rng, rss_, z_, idx, ux_, uy_, up_, search_, cs_, pred)
            for a in range(n):
                px = pred[a, 0]
                py = pred[a, 1]
                k = h_next[a]
                hist[a, k, 0] = px
                hist[a, k, 1] = py
                h_next[a] = (k + 1) % hist_len
                h_count[a] = min(h_count[a] + 1, hist_len)
        if trace:
            tr_pos[step] = pos
            tr_pred[step] = pred
            tr_counts[step] = counts
        recorded = step + 1

    end = n_taken - 1
    mid = (n_taken - 1) // 2
    R = P[P_COMM_R]
    grouping = P[P_GROUPING_FFI] > 0.5
    poly = P[P_DISC_POLY] > 0.5
    pct_mid = network_percent(snap_pos[mid], R, grouping, poly, P[P_NET_PI])
    pct_end = network_percent(snap_pos[end], R, grouping, poly, P[P_NET_PI])
    network = min(1.0, 0.5 * (pct_mid + pct_end))
    return snap_expl[end], network, snap_loc[end], n_taken, recorded


@njit(cache=True, parallel=True)
def simulate_batch(genomes: np.ndarray, evals: int, enabled: np.ndarray, emitters: np.ndarray,
                   seed: np.uint64, first_index: np.uint64, P: np.ndarray, ctrl: np.ndarray,
                   out: np.ndarray, snaps: np.ndarray) -> None:
    """Run ``B x evals`` independent simulations in parallel (numba prange).

    Args:
        genomes: (B, 32) float64. evals: simulations per genome; evaluation e uses emitter
            ``emitters[e % len(emitters)]`` ((E, 2) float64 [m]).
        enabled: (8,) bool. seed: run seed; simulation (b, e) draws from its own stream
            (seed, first_index + b, e), so results do not depend on the thread count or on how
            a batch is split into chunks.
        out: (B, evals, 3) float64, written. snaps: (B, evals) int64, snapshots taken.
    """
    B = genomes.shape[0]
    n = int(P[P_AGENTS])
    dummy = np.zeros((1, n, 2))
    dummy_c = np.zeros((1, 1, 1), dtype=np.int64)
    for job in prange(B * evals):
        b = job // evals
        e = job % evals
        rng = rng_new(seed, first_index + np.uint64(b), np.uint64(e))
        em = e % emitters.shape[0]
        g = genomes[b]
        x, y, z, k, _ = simulate_one(g, g, -1, enabled, emitters[em, 0], emitters[em, 1], P, ctrl,
                                  rng, False, False, dummy, dummy, dummy_c)
        out[b, e, 0] = x
        out[b, e, 1] = y
        out[b, e, 2] = z
        snaps[b, e] = k
