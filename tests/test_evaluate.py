"""sim.evaluate: structure, determinism, the stall rule, ablation, kernel = onboard setpoints."""

import numba
import numpy as np
import pytest

from mfbase.errors import MfswarmError
from onboard.controller import (
    CTRL_K7_MIN,
    decode_genome,
    enabled_mask,
    neighbour_orders,
    swarm_lane_params,
    swarm_lanes,
    swarm_setpoints,
    velocity_setpoint,
)
from sim import Scenario, evaluate
from sim.kernel import kernel_params
from sim.trace import simulate_trace

DEFAULT = Scenario.load("default")


def random_genomes(n, seed=0, scn=DEFAULT):
    lo, hi = scn.bounds_arrays()
    return np.random.default_rng(seed).uniform(lo, hi, (n, 32))


def test_shapes_and_means():
    g = random_genomes(3)
    ev = evaluate(g, DEFAULT, evals=4, seed=2)
    assert ev.descriptors.shape == (3, 3) and ev.per_eval.shape == (3, 4, 3)
    np.testing.assert_allclose(ev.descriptors, ev.per_eval.mean(axis=1), rtol=1e-15)
    np.testing.assert_allclose(ev.descriptor_std, ev.per_eval.std(axis=1), rtol=1e-12)
    assert (ev.per_eval >= 0).all() and (ev.per_eval[..., 1:] <= 1).all()
    np.testing.assert_allclose(ev.fitness, 2 / (1 + np.linalg.norm(g[:, :8], axis=1)
                                                + np.linalg.norm(g[:, 8:16], axis=1)))


def test_deterministic_across_thread_counts_and_chunks():
    g = random_genomes(6, seed=1)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = evaluate(g, DEFAULT, evals=3, seed=11).per_eval
        numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        many = evaluate(g, DEFAULT, evals=3, seed=11).per_eval
    finally:
        numba.set_num_threads(before)
    assert numba.config.NUMBA_NUM_THREADS >= 2
    np.testing.assert_array_equal(one, many)  # bit-identical
    chunk = evaluate(g[4:], DEFAULT, evals=3, seed=11, first_index=4).per_eval
    np.testing.assert_array_equal(chunk, many[4:])
    other = evaluate(g, DEFAULT, evals=3, seed=12).per_eval
    assert not np.array_equal(other, many)


def test_evaluation_e_flies_emitter_e_mod_5():
    g = random_genomes(1, seed=4)[0]
    ev = evaluate(g, DEFAULT, evals=7, seed=5)
    for e in (0, 3, 6):
        tr = simulate_trace(g, DEFAULT, seed=5, emitter_index=e)
        np.testing.assert_array_equal(tr.descriptors, ev.per_eval[0, e])
        assert tuple(tr.emitter) == DEFAULT.emitters[e % 5]


def test_still_swarm_halts_at_the_first_stall_check():
    for name in ("default", "frontiers2020"):
        ev = evaluate(np.zeros(32), name, evals=3, seed=1)
        assert (ev.snapshots == 1).all()
        # start snapshot only: exploration from the initial counts, network of t = 0 twice
        tr = simulate_trace(np.zeros(32), name, seed=1)
        assert tr.snapshots == 1 and len(tr.positions) == 10  # halted before step 10
        assert np.ptp(tr.positions, axis=0).max() == 0.0


def test_stall_reference_aliasing_keeps_wall_pinned_agents_alive():
    """A swarm fleeing its emitter estimate piles into the corners and pushes outward. With the
    real displacement it stalls; with the original's aliased reference the pinned agents' raw
    positions keep moving, so it never halts (MODEL 1.5)."""
    aliased = Scenario.from_yaml(DEFAULT.yaml_text.replace(
        "reference: position ", "reference: ffi2020_aliased"))
    g = np.zeros(32)
    g[7], g[23], g[31] = -5.0, 0.0, 1.0  # k8 < 0: repelled by the emitter estimate
    real = evaluate(g, DEFAULT, evals=5, seed=1)
    alias = evaluate(g, aliased, evals=5, seed=1)
    assert (real.snapshots < 5).all()
    assert (alias.snapshots == 5).all()


def test_disabled_inputs_change_behaviour_and_all_off_stalls():
    g = random_genomes(4, seed=8)
    full = evaluate(g, DEFAULT, evals=2, seed=3)
    off = evaluate(g, DEFAULT, evals=2, seed=3, disabled_inputs=(0, 1, 2, 3, 4, 5, 6, 7))
    assert (off.snapshots == 1).all()
    part = evaluate(g, DEFAULT, evals=2, seed=3, disabled_inputs=(7,))
    assert not np.array_equal(part.per_eval, full.per_eval)
    with pytest.raises(MfswarmError):
        evaluate(g, DEFAULT, disabled_inputs=(8,))


def test_kernel_and_onboard_setpoints_identical_on_random_states():
    """The kernel's vectorised all-agents setpoints (swarm_setpoints) equal, bit for bit, the
    onboard node's one-agent velocity_setpoint, on random states with coincident agents,
    saturated and far-field inputs, disabled inputs, least-visited weights below and at the
    minimum, and swarms smaller than 7 agents."""
    _, ctrl = kernel_params(DEFAULT)
    rng = np.random.default_rng(0)
    nb_d2 = np.empty(13)
    for trial in range(300):
        n = (10, 10, 10, 4, 7, 2, 13)[trial % 7]
        pos = rng.uniform(0, 1000, (n, 2))
        if trial % 5 == 0:
            pos[n - 1] = pos[0]  # coincident agents
        if trial % 11 == 0:
            pos[:, 1] = np.round(pos[:, 1], -2)  # exact ties in distance
        ang = rng.uniform(0, 2 * np.pi, n)
        lv = np.stack([np.cos(ang), np.sin(ang)], 1)
        lv_ok = rng.random(n) < 0.9
        em = rng.uniform(0, 1000, (n, 2))
        if trial % 3 == 0:
            em[0] = pos[0]  # estimate on the agent: zero offset
        g = random_genomes(1, seed=trial)[0]
        if trial % 4 == 0:
            g[24:32] = rng.uniform(0, 1, 8)  # tiny spreads: saturated sigmoids, tails
        if trial % 13 == 0:
            g[6] = ctrl[CTRL_K7_MIN]  # least-visited weight exactly at its minimum: it acts
        params = decode_genome(g)
        mask = enabled_mask(tuple(np.flatnonzero(rng.random(8) < 0.2)))
        lanes = swarm_lanes(n)
        swarm_lane_params(params, n, ctrl, lanes)
        out = np.empty((n, 2))
        order = neighbour_orders(n)
        if trial % 2:  # any permutation of the others (the kernel passes the last step's)
            for row in order:
                rng.shuffle(row)
        swarm_setpoints(pos, lv, lv_ok, em, params, mask, ctrl, lanes, nb_d2, order, out)
        for a in range(n):
            o = velocity_setpoint(pos, a, lv[a], bool(lv_ok[a]), em[a], True, params, mask,
                                  ctrl)
            assert out[a].tobytes() == o.tobytes()  # bit for bit, signs of zeros included


@pytest.mark.parametrize("bad", [np.zeros(30), np.full((2, 32), np.inf)])
def test_bad_genomes_are_refused(bad):
    with pytest.raises(MfswarmError, match="genome"):
        evaluate(bad, DEFAULT)
