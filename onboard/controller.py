"""The Sigmoid-Well controller of Engebraaten et al. (2020) (MODEL 5): genome decoding, the force
law and the velocity setpoint over the 8 inputs.

This is the one implementation of the controller: the batch simulator's kernel calls these
numba functions for every agent, and the onboard node calls them for its own drone, so a genome
flies over MAVLink exactly as evolution evaluated it.

Genome: (32,) float64, ``k[0:8], t[8:16], c[16:24], sigma[24:32]``; input ``i`` (0-based) uses
``k[i], t[i], c[i], sigma[i]``. Inputs: 0-5 the six nearest neighbours (nearest first), 6 the
least-visited neighbouring cell (direction only, weight ``k[6]``), 7 the mean of the agent's own
emitter predictions. Distances in metres, setpoints in m/s. Directions are exact unit vectors
(MODEL 5.2 shows the original's quantised bearing differs by at most 0.62 degrees); a zero
offset points along +y (north), as the original's atan2(0, 0) does.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mfbase.scenario import MAX_EXPONENT_CLIP, Scenario
from onboard.fastmath import fast_exp_bounded, fdiv

N_INPUTS = 8
#: Genome length (k, t, c, sigma for the 8 inputs): the one definition, for every package.
GENOME_LENGTH = 4 * N_INPUTS
#: Indices of the controller-constants vector built by :func:`controller_constants`.
(CTRL_GAIN, CTRL_DIVISOR, CTRL_CLIP, CTRL_MIN_SPREAD, CTRL_K7_MIN, CTRL_NEIGHBOURS, CTRL_SAT,
 CTRL_TAIL, CTRL_LEN) = range(9)
INPUT_NAMES = ("neighbour 1", "neighbour 2", "neighbour 3", "neighbour 4", "neighbour 5",
               "neighbour 6", "least-visited cell", "emitter estimate")


def controller_constants(setpoint_gain_mps: float = 10.0, input_divisor: float = 8.0,
                         exponent_clip: float = 8.0, min_spread_m: float = 1e-5,
                         least_visited_min_weight: float = 0.01, neighbours: int = 6) -> np.ndarray:
    """The controller's constants as the (CTRL_LEN,) float64 vector the kernels take.

    Defaults are MODEL 5's: v_sp = 10 * sum(F) / 8, exponents clipped to [-8, 8], spreads floored
    at 1e-5 m, the least-visited input skipped when k7 < 0.01, six neighbour inputs. The last two
    slots cache the saturated sigmoid 2 / (1 + e^-clip) - 1 and the well tail e^-clip.
    """
    if not 0.0 < exponent_clip <= MAX_EXPONENT_CLIP:
        raise ValueError(f"exponent_clip must be in (0, {MAX_EXPONENT_CLIP:g}], got "
                         f"{exponent_clip}")
    sat = 2.0 / (1.0 + math.exp(-exponent_clip)) - 1.0
    return np.array([setpoint_gain_mps, input_divisor, exponent_clip, min_spread_m,
                     least_visited_min_weight, float(neighbours), sat, math.exp(-exponent_clip)],
                    dtype=np.float64)


def scenario_constants(scenario: Scenario) -> np.ndarray:
    """The scenario's ``controller`` section as the (CTRL_LEN,) vector the kernels take
    (:func:`controller_constants` of its values): what the batch simulator and the onboard node
    fly with. Here rather than on :class:`~mfbase.scenario.Scenario` because the vector's layout
    is the controller's and the base layer imports no package above it."""
    c = scenario.controller
    return controller_constants(c.setpoint_gain_mps, c.input_divisor, c.exponent_clip,
                                c.min_spread_m, c.least_visited_min_weight, c.neighbours)


def enabled_mask(disabled_inputs: tuple[int, ...] | list[int] = ()) -> np.ndarray:
    """(8,) bool mask of enabled inputs; ``disabled_inputs`` are 0-based input indices."""
    mask = np.ones(N_INPUTS, dtype=np.bool_)
    for i in disabled_inputs:
        if not 0 <= int(i) < N_INPUTS:
            raise ValueError(f"disabled input {i} out of range 0..7")
        mask[int(i)] = False
    return mask


@njit(cache=True)
def decode_genome(genome: np.ndarray) -> np.ndarray:
    """Controller parameters of one genome (MODEL 5.1).

    Args:
        genome: (32,) float64, k, t, c, sigma blocks of 8.
    Returns:
        (4, 8) float64, rows k, t, c, sigma per input. The six neighbour (c, sigma) pairs are
        sorted ascending by c, ties by sigma; k and t keep genome order (the original's quirk:
        the nearest neighbour uses k[0], t[0] with the smallest centre).
    """
    p = np.empty((4, 8), dtype=np.float64)
    for i in range(8):
        p[0, i] = genome[i]
        p[1, i] = genome[8 + i]
        p[2, i] = genome[16 + i]
        p[3, i] = genome[24 + i]
    # stable insertion sort of (c, sigma) over inputs 0..5
    for i in range(1, 6):
        c = p[2, i]
        s = p[3, i]
        j = i - 1
        while j >= 0 and (p[2, j] > c or (p[2, j] == c and p[3, j] > s)):
            p[2, j + 1] = p[2, j]
            p[3, j + 1] = p[3, j]
            j -= 1
        p[2, j + 1] = c
        p[3, j + 1] = s
    return p


@njit(cache=True, inline="always")
def sigmoid_well(r: float, k: float, t: float, c: float, sigma: float, ctrl: np.ndarray) -> float:
    """Signed magnitude of the Sigmoid-Well force for an input at range ``r`` [m] (MODEL 5.3).

    S = k (2 / (1 + exp(clip(-(r - c) / s, -clip, clip))) - 1) and
    W = -2 (r - c) t exp(clip(-(r - c)^2 / s^2, -clip, clip)), with s = max(min_spread, sigma)
    and clip, min_spread from ``ctrl`` ((CTRL_LEN,), :func:`controller_constants`). Positive pulls
    toward the input. The exponent floor leaves W a linear far-field tail -2 (r - c) t e^-clip,
    which is part of the model.
    """
    return _sigmoid_well(r, k, t, c, inverse_spread(sigma, ctrl[CTRL_MIN_SPREAD]),
                         ctrl[CTRL_CLIP], ctrl[CTRL_SAT], ctrl[CTRL_TAIL])


@njit(cache=True, inline="always")
def inverse_spread(sigma: float, min_spread: float) -> float:
    """1 / s [1/m], s = max(min_spread, sigma): the well's spread as the factor z = (r - c) / s
    is computed with (a product, so that the batch form can keep it per genome)."""
    return fdiv(1.0, max(min_spread, sigma))


@njit(cache=True, inline="always")
def _sigmoid_well(r: float, k: float, t: float, c: float, inv_s: float, clip: float,
                  sat: float, tail: float) -> float:
    """:func:`sigmoid_well` with the constants as scalars, the spread as its inverse
    (:func:`inverse_spread`) and without data-dependent branches (the saturated cases are
    selects of the cached sat = 2 / (1 + e^-clip) - 1 and tail = e^-clip), so that loops over
    inputs vectorise; exp is :func:`onboard.fastmath.fast_exp_bounded` on the clamped
    exponents (clip <= MAX_EXPONENT_CLIP)."""
    d = r - c
    z = d * inv_s
    # the exponents are clamped to [-clip, clip] before the exp: outside, the saturated value
    # is selected and the exp unused, inside nothing changes (fast_exp_bounded has fast_exp's
    # bits there); so nothing but the range handling is saved
    zc = min(max(z, -clip), clip)
    sig = fdiv(2.0, 1.0 + fast_exp_bounded(-zc)) - 1.0
    sig = sat if z >= clip else sig
    sig = -sat if z <= -clip else sig
    z2 = z * z
    well = tail if z2 >= clip else fast_exp_bounded(-min(z2, clip))
    return k * sig - 2.0 * d * t * well


@njit(cache=True, inline="always")
def unit(dx: float, dy: float) -> tuple[float, float, float]:
    """(ux, uy, r): unit vector along (dx, dy) and its length; (0, 1, 0) for a zero vector.
    Branch-free (selects), so loops of it vectorise."""
    r = math.sqrt(dx * dx + dy * dy)
    nz = r > 0.0
    inv = fdiv(1.0, r if nz else 1.0)
    ux = dx * inv if nz else 0.0
    uy = dy * inv if nz else 1.0
    return ux, uy, r


_U1 = np.uint64(1)


@njit(cache=True, inline="always")
def sort_neighbours(pos: np.ndarray, me: int, order: np.ndarray, d2: np.ndarray) -> None:
    """Sort the other agents nearest to ``me`` first, equal distances by row (which is list
    order: the original's stable sort), in place. pos: (n, 2) [m]; order: (n - 1,) int64, the
    other agents' rows in any order (overwritten, sorted); d2: (n - 1,) float64 scratch
    (written: the sorted squared distances [m^2]).

    An insertion sort on the exact key (squared distance, row): the sorted order is unique, so
    the result does not depend on the order given. Given the previous physics step's order (the
    batch kernel keeps one per agent: agents move little in a step) it is almost sorted
    already, and the comparisons' branches are predictable."""
    # the indices are unsigned (np.uint64): numba then leaves out its negative-index
    # wraparound, which for indices loaded from ``order`` or stepped down by j -= 1 it cannot
    # prove unneeded (a third of the sort's instructions); the values are the same
    x0 = pos[me, 0]
    y0 = pos[me, 1]
    k_n = order.shape[0]
    for k in range(k_n):
        b = np.uint64(order[k])
        dx = pos[b, 0] - x0
        dy = pos[b, 1] - y0
        d2[k] = dx * dx + dy * dy
    for kk in range(1, k_n):
        k = np.uint64(kk)
        dk = d2[k]
        bk = order[k]
        j = k
        while j > 0 and (d2[j - _U1] > dk or (d2[j - _U1] == dk and order[j - _U1] > bk)):
            d2[j] = d2[j - _U1]
            order[j] = order[j - _U1]
            j -= _U1
        d2[j] = dk
        order[j] = bk


@njit(cache=True)
def neighbour_orders(n: int) -> np.ndarray:
    """(n, max(n - 1, 0)) int64: row a lists the agents other than a in list order, the start
    state of the per-agent neighbour orders that :func:`swarm_setpoints` keeps sorted."""
    out = np.empty((n, max(n - 1, 0)), dtype=np.int64)
    for a in range(n):
        k = 0
        for b in range(n):
            if b != a:
                out[a, k] = b
                k += 1
    return out


@njit(cache=True, inline="always")
def nearest_neighbours(pos: np.ndarray, me: int, n_nb: int, best_d2: np.ndarray,
                       best_i: np.ndarray) -> int:
    """The up to ``n_nb`` (<= 6) agents nearest to ``me``, nearest first, equal distances in
    list order (a stable sort; :func:`sort_neighbours`). pos: (n, 2) [m]. Writes the squared
    distances [m^2] and rows of all n - 1 others, sorted, to best_d2 / best_i ((>= n - 1,)
    float64 / int64 scratch) and returns the number to use, min(n_nb, n - 1)."""
    n = pos.shape[0]
    k = 0
    for b in range(n):
        if b != me:
            best_i[k] = b
            k += 1
    sort_neighbours(pos, me, best_i[: n - 1], best_d2[: n - 1])
    return min(n_nb, n - 1)


@njit(cache=True)
def neighbour_force(pos: np.ndarray, me: int, params: np.ndarray, enabled: np.ndarray,
                    ctrl: np.ndarray, best_d2: np.ndarray,
                    best_i: np.ndarray) -> tuple[float, float]:
    """Sum of the neighbour inputs' forces on agent ``me`` (inputs 0..5, nearest first).

    Args:
        pos: (n, 2) float64 positions [m] of every agent including ``me``.
        me: row of the agent itself.
        params: (4, 8) from :func:`decode_genome`.
        enabled: (8,) bool.
        ctrl: (CTRL_LEN,) from :func:`controller_constants`.
        best_d2, best_i: (>= n - 1,) float64 / int64 scratch.
    Returns:
        (fx, fy), the summed force (dimensionless, before the gain and divisor).
    Nearest by Euclidean distance; equal distances keep list order (a stable sort).
    """
    m = nearest_neighbours(pos, me, min(int(ctrl[CTRL_NEIGHBOURS]), 6), best_d2, best_i)
    x0 = pos[me, 0]
    y0 = pos[me, 1]
    fx = 0.0
    fy = 0.0
    for rank in range(m):
        if not enabled[rank]:
            continue
        b = best_i[rank]
        ux, uy, r = unit(pos[b, 0] - x0, pos[b, 1] - y0)
        f = sigmoid_well(r, params[0, rank], params[1, rank], params[2, rank], params[3, rank],
                         ctrl)
        fx += f * ux
        fy += f * uy
    return fx, fy


@njit(cache=True, inline="always")
def least_visited_force(ux: float, uy: float, valid: bool, params: np.ndarray,
                        enabled: np.ndarray, ctrl: np.ndarray) -> tuple[float, float]:
    """Force of input 6, the least-visited neighbouring cell: k[6] along the stored unit
    direction (ux, uy); nothing if the direction is not ``valid``, the input is disabled, or
    k[6] < the minimum weight (0.01: every negative k[6] is inert, MODEL 5.3)."""
    use, k = least_visited_weight(params, enabled, ctrl)
    if not valid or not use:
        return 0.0, 0.0
    return k * ux, k * uy


@njit(cache=True, inline="always")
def least_visited_weight(params: np.ndarray, enabled: np.ndarray,
                         ctrl: np.ndarray) -> tuple[bool, float]:
    """(used, k[6]): whether input 6 acts at all (enabled and k[6] >= the minimum weight) and
    its weight; the same for every agent of a genome, so :func:`swarm_setpoints` asks once."""
    k = params[0, 6]
    return enabled[6] and not k < ctrl[CTRL_K7_MIN], k


@njit(cache=True, inline="always")
def emitter_force(x: float, y: float, ex: float, ey: float, valid: bool, params: np.ndarray,
                  enabled: np.ndarray, ctrl: np.ndarray) -> tuple[float, float]:
    """Force of input 7 toward the emitter estimate (ex, ey) [m] from the agent at (x, y)."""
    if not valid or not enabled[7]:
        return 0.0, 0.0
    ux, uy, r = unit(ex - x, ey - y)
    f = sigmoid_well(r, params[0, 7], params[1, 7], params[2, 7], params[3, 7], ctrl)
    return f * ux, f * uy


@njit(cache=True, inline="always")
def setpoint_from_force(fx: float, fy: float, ctrl: np.ndarray) -> tuple[float, float]:
    """v_sp = gain * F / divisor [m/s] (10 * sum(F) / 8); not limited here."""
    g = setpoint_scale(ctrl)
    return g * fx, g * fy


@njit(cache=True, inline="always")
def setpoint_scale(ctrl: np.ndarray) -> float:
    """gain / divisor [m/s per unit force], the factor of :func:`setpoint_from_force`."""
    return ctrl[CTRL_GAIN] / ctrl[CTRL_DIVISOR]


@njit(cache=True)
def velocity_setpoint(pos: np.ndarray, me: int, lv_dir: np.ndarray, lv_valid: bool,
                      emitter: np.ndarray, emitter_valid: bool, params: np.ndarray,
                      enabled: np.ndarray, ctrl: np.ndarray) -> np.ndarray:
    """Velocity setpoint of one agent from its 8 inputs (MODEL 5).

    Args:
        pos: (n, 2) float64 positions [m], area frame (x east, y north), row ``me`` is the agent.
        lv_dir: (2,) unit direction to the least-visited neighbouring cell, as stored at its last
            refresh (it is not re-aimed as the agent moves; MODEL 5.2).
        emitter: (2,) mean of the agent's own emitter predictions [m].
        params: (4, 8) decoded genome; enabled: (8,) bool; ctrl: (CTRL_LEN,) constants.
    Returns:
        (2,) float64 setpoint [m/s], east and north.
    """
    n = pos.shape[0]
    fx, fy = neighbour_force(pos, me, params, enabled, ctrl, np.empty(n),
                             np.empty(n, dtype=np.int64))
    gx, gy = least_visited_force(lv_dir[0], lv_dir[1], lv_valid, params, enabled, ctrl)
    hx, hy = emitter_force(pos[me, 0], pos[me, 1], emitter[0], emitter[1], emitter_valid, params,
                           enabled, ctrl)
    out = np.empty(2, dtype=np.float64)
    out[0], out[1] = setpoint_from_force(fx + gx + hx, fy + gy + hy, ctrl)
    return out


#: Rows of the lanes scratch of :func:`swarm_setpoints` ((LANE_ROWS, 7 n) float64): per lane,
#: the offset to the input [m], its Sigmoid-Well parameters (k, t, c, 1 / spread) and the
#: resulting force. Lane rank * n + a is agent a's neighbour of that rank (0..5) or, for rank 6,
#: its emitter estimate.
(LANE_DX, LANE_DY, LANE_K, LANE_T, LANE_C, LANE_S, LANE_FX, LANE_FY, LANE_ROWS) = range(9)


@njit(cache=True)
def swarm_lanes(n: int) -> np.ndarray:
    """A lanes scratch for a swarm of ``n`` agents: (LANE_ROWS, :func:`lanes_width` (n))
    float64 zeros."""
    return np.zeros((LANE_ROWS, lanes_width(n)), dtype=np.float64)


@njit(cache=True, inline="always")
def lanes_width(n: int) -> int:
    """7 n lanes rounded up to a whole number of 4-lane (AVX2 float64) vectors: the force loop
    runs over the padding too (zero lanes, never read), because a scalar remainder of even two
    lanes costs a tenth of the loop."""
    return (7 * n + 3) & ~3


@njit(cache=True)
def swarm_lane_params(params: np.ndarray, n: int, ctrl: np.ndarray, lanes: np.ndarray) -> None:
    """Write a decoded genome's parameters (params: (4, 8)) into the lanes scratch of an
    ``n``-agent swarm (once per genome: :func:`swarm_setpoints` only reads them)."""
    min_spread = ctrl[CTRL_MIN_SPREAD]
    for rank in range(7):
        col = rank if rank < 6 else 7
        for a in range(n):
            lane = rank * n + a
            lanes[LANE_K, lane] = params[0, col]
            lanes[LANE_T, lane] = params[1, col]
            lanes[LANE_C, lane] = params[2, col]
            lanes[LANE_S, lane] = inverse_spread(params[3, col], min_spread)


@njit(cache=True)
def swarm_setpoints(pos: np.ndarray, lv: np.ndarray, lv_ok: np.ndarray, emitter: np.ndarray,
                    params: np.ndarray, enabled: np.ndarray, ctrl: np.ndarray,
                    lanes: np.ndarray, nb_d2: np.ndarray, nb_i: np.ndarray,
                    out: np.ndarray) -> None:
    """Velocity setpoints of every agent of a swarm at once (the batch simulator's form of
    :func:`velocity_setpoint`, bit-identical to calling it for each agent with
    ``emitter_valid`` True).

    The neighbour and emitter inputs of all agents are laid out as 7 n lanes and their forces
    computed in one loop without data-dependent branches, which LLVM vectorises; each agent's
    forces are then summed in :func:`velocity_setpoint`'s order.

    Args:
        pos: (n, 2) positions [m]; lv: (n, 2) stored least-visited directions; lv_ok: (n,)
            bool; emitter: (n, 2) each agent's emitter estimate [m].
        params: (4, 8) decoded genome, already written to ``lanes`` by
            :func:`swarm_lane_params`; enabled: (8,) bool; ctrl: (CTRL_LEN,).
        lanes: (LANE_ROWS, lanes_width(n)) scratch (:func:`swarm_lanes`); nb_d2: (>= n - 1,)
            float64 scratch; nb_i: (n, n - 1) int64, each agent's neighbour order, kept
            between calls (start with :func:`neighbour_orders`; any permutation of the others
            gives the same result, the previous step's is the fastest to sort).
        out: (n, 2) setpoints [m/s], written.
    """
    n = pos.shape[0]
    m = min(int(ctrl[CTRL_NEIGHBOURS]), 6, n - 1)
    dxs = lanes[LANE_DX]
    dys = lanes[LANE_DY]
    for a in range(n):
        sort_neighbours(pos, a, nb_i[a], nb_d2[: n - 1])
        x0 = pos[a, 0]
        y0 = pos[a, 1]
        for rank in range(6):
            lane = rank * n + a
            if rank < m:
                b = np.uint64(nb_i[a, rank])  # unsigned: no wraparound (sort_neighbours)
                dxs[lane] = pos[b, 0] - x0
                dys[lane] = pos[b, 1] - y0
            else:
                dxs[lane] = 0.0
                dys[lane] = 0.0
        dxs[6 * n + a] = emitter[a, 0] - x0
        dys[6 * n + a] = emitter[a, 1] - y0
    clip = ctrl[CTRL_CLIP]
    sat = ctrl[CTRL_SAT]
    tail = ctrl[CTRL_TAIL]
    ks = lanes[LANE_K]
    ts = lanes[LANE_T]
    cs = lanes[LANE_C]
    ss = lanes[LANE_S]
    fxs = lanes[LANE_FX]
    fys = lanes[LANE_FY]
    for lane in range(lanes.shape[1]):  # the padding lanes too (no scalar remainder)
        ux, uy, r = unit(dxs[lane], dys[lane])
        f = _sigmoid_well(r, ks[lane], ts[lane], cs[lane], ss[lane], clip, sat, tail)
        fxs[lane] = f * ux
        fys[lane] = f * uy
    # each agent's neighbour forces summed in rank order (velocity_setpoint's order), over all
    # agents at once: the loops over agents vectorise
    sx = lanes[LANE_DX]  # the offsets are no longer needed: reuse their rows for the sums
    sy = lanes[LANE_DY]
    for a in range(n):
        sx[a] = 0.0
        sy[a] = 0.0
    for rank in range(m):
        if enabled[rank]:
            base = rank * n
            for a in range(n):
                sx[a] += fxs[base + a]
                sy[a] += fys[base + a]
    # least_visited_force and setpoint_from_force for every agent, their per-genome parts
    # (whether input 6 acts, its weight, the gain) asked once and the rest as selects: the same
    # operations on the same values, without a division and three branches per agent
    use_lv, k6 = least_visited_weight(params, enabled, ctrl)
    use_em = enabled[7]
    g = setpoint_scale(ctrl)
    for a in range(n):
        ok = use_lv and lv_ok[a]
        gx = k6 * lv[a, 0] if ok else 0.0
        gy = k6 * lv[a, 1] if ok else 0.0
        hx = fxs[6 * n + a] if use_em else 0.0
        hy = fys[6 * n + a] if use_em else 0.0
        out[a, 0] = g * (sx[a] + gx + hx)
        out[a, 1] = g * (sy[a] + gy + hy)


def validate_genomes(genomes: np.ndarray) -> np.ndarray:
    """Check and convert genomes at the boundary: returns a C-contiguous (B, 32) float64 array.

    Raises ValueError naming the problem for a wrong shape or a non-finite gene.
    """
    g = np.asarray(genomes, dtype=np.float64)
    if g.ndim == 1:
        g = g[None, :]
    if g.ndim != 2 or g.shape[1] != GENOME_LENGTH:
        raise ValueError(f"genome must have {GENOME_LENGTH} numbers (k1..k8, t1..t8, c1..c8, "
                         f"s1..s8); got shape {tuple(np.shape(genomes))}")
    bad = ~np.isfinite(g)
    if bad.any():
        b, i = np.argwhere(bad)[0]
        raise ValueError(f"genome {b} gene {i} is not finite ({g[b, i]})")
    g = np.ascontiguousarray(g)
    if not g.flags.writeable:  # numba compiles a separate specialisation for read-only arrays
        g = g.copy()
    return g
