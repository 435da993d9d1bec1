"""The three behaviour descriptors and the fitness (MODEL 6).

* exploration: the upper median of the cell entry counts, divided by the expected entries per
  cell (9 in the model), no cap;
* network: the area covered by the discs of radius R around the members of the largest connected
  group, as a fraction of agents * pi * R^2 / 2, averaged over the middle and end snapshots and
  capped at 1. Grouping is the original's (``ffi2020``: a merging agent is dropped) or true
  connected components; the disc is shapely's 64-gon or exact;
* localization: the mean distance of all agents' recent predictions from their mean, / 500 m,
  capped at 1 (a spread, not an error to the truth);
* fitness: 2 / (1 + |k|_2 + |t|_2) over the genome as stored.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

N_POLY = 64
_ANG = 2.0 * np.pi * np.arange(N_POLY) / N_POLY
#: Vertex directions of shapely's default point buffer (quad_segs = 16: 64 vertices, the first
#: at angle 0), and the outward normals of its edges (at the edge mid-angles).
POLY_COS = np.cos(_ANG)
POLY_SIN = np.sin(_ANG)
POLY_NCOS = np.cos(_ANG + np.pi / N_POLY)
POLY_NSIN = np.sin(_ANG + np.pi / N_POLY)
POLY_APOTHEM = math.cos(math.pi / N_POLY)  # times R


def fitness(genomes: np.ndarray) -> np.ndarray:
    """Fitness of genomes: (B, 32) float64 -> (B,) float64 in (0, 2], 2 / (1 + |k| + |t|)."""
    g = np.atleast_2d(np.asarray(genomes, dtype=np.float64))
    return 2.0 / (1.0 + np.linalg.norm(g[:, 0:8], axis=1) + np.linalg.norm(g[:, 8:16], axis=1))


@njit(cache=True)
def exploration_value(counts: np.ndarray, normaliser: float) -> float:
    """Element [n_cells // 2] of the sorted cell counts (the upper median) / normaliser."""
    flat = np.sort(counts.ravel())
    return flat[flat.shape[0] // 2] / normaliser


@njit(cache=True)
def localization_value(hist: np.ndarray, h_count: np.ndarray, normaliser: float) -> float:
    """min(1, D / normaliser), D = mean distance of all agents' kept predictions from their mean.

    hist: (n, H, 2) prediction rings; h_count: (n,) valid entries per agent (the first
    h_count[a] slots are valid once a ring has wrapped, all H of them).
    """
    mx = 0.0
    my = 0.0
    m = 0
    for a in range(hist.shape[0]):
        for k in range(h_count[a]):
            mx += hist[a, k, 0]
            my += hist[a, k, 1]
            m += 1
    if m == 0:
        return 0.0
    mx /= m
    my /= m
    d = 0.0
    for a in range(hist.shape[0]):
        for k in range(h_count[a]):
            dx = hist[a, k, 0] - mx
            dy = hist[a, k, 1] - my
            d += math.sqrt(dx * dx + dy * dy)
    return min(1.0, d / m / normaliser)


@njit(cache=True)
def largest_group(pos: np.ndarray, radius: float, ffi2020: bool) -> np.ndarray:
    """Members of the largest communicating group. pos: (n, 2) [m]; links at distance < radius.

    ``ffi2020`` reproduces the original's grouping (MODEL 6.3): agents join in list order; an
    agent linked to two or more existing groups merges them but is itself left out. Otherwise
    true connected components. Ties: the first group of maximal size in list order (components:
    ordered by their lowest member). Returns a (n,) bool membership mask.
    """
    n = pos.shape[0]
    r2 = radius * radius
    link = np.zeros((n, n), dtype=np.bool_)
    for a in range(n):
        for b in range(a + 1, n):
            dx = pos[a, 0] - pos[b, 0]
            dy = pos[a, 1] - pos[b, 1]
            if dx * dx + dy * dy < r2:
                link[a, b] = True
                link[b, a] = True
    gid = np.full(n, -1, dtype=np.int64)  # each agent creates at most one id: ids < n
    order = np.empty(n, dtype=np.int64)  # active group ids in list order
    n_groups = 0
    next_id = 0
    if ffi2020:
        hit = np.zeros(n, dtype=np.bool_)
        for a in range(n):
            hit[:] = False
            for b in range(n):
                if link[a, b] and gid[b] >= 0:
                    hit[gid[b]] = True
            n_hit = 0
            first = -1
            for q in range(n_groups):
                if hit[order[q]]:
                    n_hit += 1
                    if first < 0:
                        first = order[q]
            if n_hit == 0:
                gid[a] = next_id
                order[n_groups] = next_id
                n_groups += 1
                next_id += 1
            elif n_hit == 1:
                gid[a] = first
            else:
                new = next_id
                next_id += 1
                for b in range(n):
                    if gid[b] >= 0 and hit[gid[b]]:
                        gid[b] = new
                w = 0
                for q in range(n_groups):
                    if not hit[order[q]]:
                        order[w] = order[q]
                        w += 1
                order[w] = new
                n_groups = w + 1
    else:
        stack = np.empty(n, dtype=np.int64)
        for a in range(n):
            if gid[a] >= 0:
                continue
            gid[a] = next_id
            order[n_groups] = next_id
            n_groups += 1
            top = 0
            stack[0] = a
            top = 1
            while top > 0:
                top -= 1
                u = stack[top]
                for v in range(n):
                    if link[u, v] and gid[v] < 0:
                        gid[v] = next_id
                        stack[top] = v
                        top += 1
            next_id += 1
    best = -1
    best_size = 0
    for q in range(n_groups):
        size = 0
        for b in range(n):
            if gid[b] == order[q]:
                size += 1
        if size > best_size:
            best_size = size
            best = order[q]
    out = np.zeros(n, dtype=np.bool_)
    for b in range(n):
        out[b] = best >= 0 and gid[b] == best
    return out


@njit(cache=True)
def _unique_centres(pos: np.ndarray, members: np.ndarray) -> np.ndarray:
    """(m, 2) distinct member positions (coincident discs count once)."""
    n = pos.shape[0]
    out = np.empty((n, 2))
    m = 0
    for a in range(n):
        if not members[a]:
            continue
        dup = False
        for q in range(m):
            if out[q, 0] == pos[a, 0] and out[q, 1] == pos[a, 1]:
                dup = True
                break
        if not dup:
            out[m, 0] = pos[a, 0]
            out[m, 1] = pos[a, 1]
            m += 1
    return out[:m]


@njit(cache=True, inline="always")
def _sort_intervals(lo: np.ndarray, hi: np.ndarray, k: int) -> None:
    """Sort the first ``k`` intervals [lo, hi) by start, in place (insertion sort: k is small)."""
    for p in range(1, k):
        a = lo[p]
        b = hi[p]
        q = p - 1
        while q >= 0 and lo[q] > a:
            lo[q + 1] = lo[q]
            hi[q + 1] = hi[q]
            q -= 1
        lo[q + 1] = a
        hi[q + 1] = b


@njit(cache=True)
def disc_union_area(c: np.ndarray, radius: float) -> float:
    """Exact area [m^2] of the union of discs of equal ``radius`` centred at distinct c: (m, 2).

    Green's theorem over the arcs of each circle not covered by another disc.
    """
    m = c.shape[0]
    R = radius
    two_pi = 2.0 * math.pi
    lo = np.empty(4 * m + 4)
    hi = np.empty(4 * m + 4)
    total = 0.0
    for i in range(m):
        k = 0
        for j in range(m):
            if j == i:
                continue
            dx = c[j, 0] - c[i, 0]
            dy = c[j, 1] - c[i, 1]
            d = math.sqrt(dx * dx + dy * dy)
            if d >= 2.0 * R:
                continue
            base = math.atan2(dy, dx)
            half = math.acos(d / (2.0 * R))
            a = base - half
            b = base + half
            while a < 0.0:
                a += two_pi
                b += two_pi
            if b > two_pi:
                lo[k] = a
                hi[k] = two_pi
                lo[k + 1] = 0.0
                hi[k + 1] = b - two_pi
                k += 2
            else:
                lo[k] = a
                hi[k] = b
                k += 1
        _sort_intervals(lo, hi, k)
        cx = c[i, 0]
        cy = c[i, 1]
        cur = 0.0
        for p in range(k + 1):
            start = lo[p] if p < k else two_pi
            if start > cur:
                t1 = cur
                t2 = start
                total += 0.5 * (R * R * (t2 - t1) + cx * R * (math.sin(t2) - math.sin(t1))
                                - cy * R * (math.cos(t2) - math.cos(t1)))
            if p < k and hi[p] > cur:
                cur = hi[p]
    return total


@njit(cache=True)
def polygon_union_area(c: np.ndarray, radius: float) -> float:
    """Area [m^2] of the union of regular 64-gons inscribed in discs of ``radius`` at distinct
    centres c: (m, 2), as shapely's ``Point.buffer(radius)`` builds them (MODEL 6.3).

    Green's theorem over the parts of each polygon edge that lie outside every other polygon
    (each edge is clipped against the other convex polygons, Cyrus-Beck; an edge inside one
    other polygon contributes nothing and is left at once, which makes a dense swarm of 250
    about as cheap as a sparse one).
    """
    m = c.shape[0]
    R = radius
    h = R * POLY_APOTHEM
    edge_half = R * math.sin(math.pi / N_POLY)
    lo = np.empty(m + 1)
    hi = np.empty(m + 1)
    total = 0.0
    for i in range(m):
        cx = c[i, 0]
        cy = c[i, 1]
        for e in range(N_POLY):
            e2 = (e + 1) % N_POLY
            ax = cx + R * POLY_COS[e]
            ay = cy + R * POLY_SIN[e]
            bx = cx + R * POLY_COS[e2]
            by = cy + R * POLY_SIN[e2]
            mx = 0.5 * (ax + bx)
            my = 0.5 * (ay + by)
            k = 0
            covered = False
            for j in range(m):
                if j == i:
                    continue
                ddx = c[j, 0] - mx
                ddy = c[j, 1] - my
                if ddx * ddx + ddy * ddy >= (R + edge_half) * (R + edge_half):
                    continue
                t0 = 0.0
                t1 = 1.0
                for f in range(N_POLY):
                    nxv = POLY_NCOS[f]
                    nyv = POLY_NSIN[f]
                    num = h - ((ax - c[j, 0]) * nxv + (ay - c[j, 1]) * nyv)
                    den = (bx - ax) * nxv + (by - ay) * nyv
                    if den == 0.0:
                        if num < 0.0:
                            t0 = 1.0
                            t1 = 0.0
                            break
                    elif den > 0.0:
                        t1 = min(t1, num / den)
                    else:
                        t0 = max(t0, num / den)
                    if t0 >= t1:
                        break
                if t0 < t1:
                    if t0 <= 0.0 and t1 >= 1.0:  # the whole edge lies inside polygon j
                        covered = True
                        break
                    lo[k] = t0
                    hi[k] = t1
                    k += 1
            if covered:
                continue
            _sort_intervals(lo, hi, k)
            cur = 0.0
            for p in range(k + 1):
                start = lo[p] if p < k else 1.0
                if start > cur:
                    x1 = ax + cur * (bx - ax)
                    y1 = ay + cur * (by - ay)
                    x2 = ax + start * (bx - ax)
                    y2 = ay + start * (by - ay)
                    total += 0.5 * (x1 * y2 - x2 * y1)
                if p < k and hi[p] > cur:
                    cur = hi[p]
    return total


@njit(cache=True)
def network_percent(pos: np.ndarray, radius: float, ffi2020_grouping: bool, polygon: bool,
                    pi_value: float) -> float:
    """Network coverage of one snapshot: union area of the largest group's discs over
    n * pi * R^2 / 2 (uncapped). pos: (n, 2) [m]."""
    members = largest_group(pos, radius, ffi2020_grouping)
    c = _unique_centres(pos, members)
    if polygon:
        area = polygon_union_area(c, radius)
    else:
        area = disc_union_area(c, radius)
    return area / (pos.shape[0] * pi_value * radius * radius / 2.0)
