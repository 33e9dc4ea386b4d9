"""Fused, compiled loops of the dish lattice's bounds (``lattice_models.DishLattice``), for the fast matcher.

``DishLattice.point_db`` + ``cost_range`` and ``DishLattice.interval_db`` + ``cost_lower_bound`` compose
some sixty numpy operations, each writing an (N, P) temporary: at the evaluation's batch (E = 100 envs,
49 blocks, 3 probes) the matcher's time went into memory traffic, not arithmetic. These kernels do the
same arithmetic per (candidate or block, probe) in one compiled pass with no temporaries (numba; the loops
are machine code, not Python). Every bound is the numpy version's up to the order of a few roundings,
far inside the 1e-9 allowances both carry (a test compares them), so the matcher's proof is unchanged.

Layouts as in ``bounds``: per-probe arrays (N, E); per-axis arrays (N, L * E) with index i of env e at
``i * E + e``. Compiled on first use and cached on disk (numba ``cache=True``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .tolerances import DEG_PER_RAD as _DEG  # the same widening as the numpy bounds (bounds.py)
from .tolerances import WIDEN_ABS as _ABS
from .tolerances import WIDEN_REL as _REL


@njit(cache=True, nogil=True, inline="always")
def _nodes(hav, scale):
    # 2 arcsin(sqrt(hav)) in table-node units (hav >= 0: a sum of non-negative terms)
    return math.asin(math.sqrt(min(hav, 1.0))) * scale


@njit(cache=True, nogil=True, inline="always")
def _at(values, slopes, x, last):
    i = min(int(x), last - 1)
    return values[i] + slopes[i] * (x - i)


@njit(cache=True, nogil=True, inline="always")
def _extrema(ext_min, ext_max, log2, pow2, n_nodes, lo, hi):
    length = hi - lo + 1
    a = log2[length] * n_nodes + lo
    b = a + length - pow2[length]
    return min(ext_min[a], ext_min[b]), max(ext_max[a], ext_max[b])


@njit(cache=True, nogil=True)
def _lower_bound(lo, hi, known, newton_steps):
    """``bounds.cost_lower_bound`` for one block (lo, hi: its N residual intervals)."""
    n = lo.size
    if known:
        total = 0.0
        for k in range(n):
            g = max(lo[k], 0.0) + max(-hi[k], 0.0)
            total += g * g
        return total
    c = 0.0
    for k in range(n):
        c += lo[k] + hi[k]
    c *= 0.5 / n
    for _ in range(newton_steps):
        s = 0.0
        outside = 0
        for k in range(n):
            s += min(max(c, lo[k]), hi[k])
            if c <= lo[k] or c >= hi[k]:
                outside += 1
        c = c - (n * c - s) / max(outside, 1)
    mean = 0.0
    for k in range(n):
        mean += min(max(c, lo[k]), hi[k]) - c
    mean /= n
    lin = 0.0
    sq = 0.0
    for k in range(n):
        y = min(max(c, lo[k]), hi[k]) - c - mean
        lin += min(y * lo[k], y * hi[k])
        sq += y * y
    return max(2.0 * lin - sq, 0.0)


@njit(cache=True, nogil=True)
def block_lower_bounds(d_az, d_el, c12, el, cos1, meas, env, i_lo, i_hi, j_lo, j_hi, n_envs, values, slopes,
                       ext_min, ext_max, log2, pow2, step, tight, known, newton_steps, node_floor, node_ceil,
                       inv_ds, last_cell):
    """Lower bound (P,) of the match cost over each block (rows i_lo..i_hi, columns j_lo..j_hi of env's
    window): ``cost_lower_bound(meas - hi, meas - lo)`` with (lo, hi) = ``DishLattice.interval_db``; the
    non-tight range takes its bracketing nodes from ``lattice_models._HalfSineNodes`` (no arcsine)."""
    n_probes = meas.shape[0]
    last = values.size - 1
    n_nodes = values.size
    scale = 2.0 * _DEG / step
    widen = _ABS / step
    out = np.empty(env.size)
    lo = np.empty(n_probes)
    hi = np.empty(n_probes)
    for p in range(env.size):
        e = env[p]
        a_lo, a_hi = i_lo[p] * n_envs + e, i_hi[p] * n_envs + e
        b_lo, b_hi = j_lo[p] * n_envs + e, j_hi[p] * n_envs + e
        spans_zero = el[b_lo] <= 0.0 and el[b_hi] >= 0.0
        for n in range(n_probes):
            d1, d2 = d_az[n, a_lo], d_az[n, a_hi]
            near = max(max(d1, -d2), 0.0)
            far = max(abs(d1), abs(d2))
            az_near, az_far = near * near, far * far
            d1, d2 = d_el[n, b_lo], d_el[n, b_hi]
            near = max(max(d1, -d2), 0.0)
            far = max(abs(d1), abs(d2))
            el_near, el_far = near * near, far * far
            c_lo, c_hi = c12[n, b_lo], c12[n, b_hi]
            c_max = cos1[n, e] if spans_zero else max(c_lo, c_hi)
            hav_lo = el_near + min(c_lo, c_hi) * az_near
            hav_hi = el_far + c_max * az_far
            if not tight:  # the bracketing nodes' range (wider by up to a node and a quarter, cheaper)
                q_lo = min(int(math.sqrt(min(hav_lo, 1.0)) * inv_ds), last_cell)
                q_hi = min(int(math.sqrt(min(hav_hi, 1.0)) * inv_ds), last_cell)
                r_lo, r_hi = _extrema(ext_min, ext_max, log2, pow2, n_nodes, node_floor[q_lo], node_ceil[q_hi])
            else:  # the interpolated table's exact range: both ends and the nodes strictly inside
                x_lo = min(max(_nodes(hav_lo, scale) * (1 - _REL) - widen, 0.0), last)
                x_hi = min(_nodes(hav_hi, scale) * (1 + _REL) + widen, last)
                v1, v2 = _at(values, slopes, x_lo, last), _at(values, slopes, x_hi, last)
                r_lo, r_hi = min(v1, v2), max(v1, v2)
                k_lo = int(x_lo) + 1
                k_hi = int(math.ceil(x_hi)) - 1
                if k_lo <= k_hi:
                    k_lo = min(k_lo, last)
                    mn, mx = _extrema(ext_min, ext_max, log2, pow2, n_nodes, k_lo, max(k_hi, k_lo))
                    r_lo, r_hi = min(r_lo, mn), max(r_hi, mx)
            m = meas[n, e]
            lo[n] = m - (r_hi + _ABS)
            hi[n] = m - (r_lo - _ABS)
        out[p] = _lower_bound(lo, hi, known, newton_steps)
    return out


@njit(cache=True, nogil=True)
def point_cost_ranges(d_az, d_el, c12, meas, env, i, j, n_envs, values, slopes, step, half, known):
    """Bounds (P,), (P,) of the match cost of single candidates: ``cost_range`` of
    ``DishLattice.point_db``'s values with its allowance ``half`` (dB, every probe)."""
    n_probes = meas.shape[0]
    last = values.size - 1
    scale = 2.0 * _DEG / step
    slack = math.sqrt(n_probes) * half
    c_lo = np.empty(env.size)
    c_hi = np.empty(env.size)
    r = np.empty(n_probes)
    for p in range(env.size):
        e = env[p]
        a, b = i[p] * n_envs + e, j[p] * n_envs + e
        mean = 0.0
        for n in range(n_probes):
            x = min(_nodes(d_el[n, b] * d_el[n, b] + c12[n, b] * (d_az[n, a] * d_az[n, a]), scale), last)
            r[n] = meas[n, e] - _at(values, slopes, x, last)
            mean += r[n]
        mean = 0.0 if known else mean / n_probes
        total = 0.0
        for n in range(n_probes):
            d = r[n] - mean
            total += d * d
        root = math.sqrt(total)
        c_lo[p] = max(root - slack, 0.0) ** 2
        c_hi[p] = (root + slack) ** 2
    return c_lo, c_hi


@njit(cache=True, nogil=True)
def dish_context(positions_deg, az_deg, el_deg):
    """``lattice_models._DishContext``'s arrays for probes (E, N, 2) and window axes az, el (E, L), degrees:
    cos1 (N, E); el (L * E,); d_az, d_el, c12 (N, L * E) (see there)."""
    n_envs, n_probes = positions_deg.shape[0], positions_deg.shape[1]
    size = az_deg.shape[1]
    half = 0.5 * np.pi / 180.0
    cos1 = np.empty((n_probes, n_envs))
    sin_h_az = np.empty((n_probes, n_envs))
    cos_h_az = np.empty((n_probes, n_envs))
    sin_h_el = np.empty((n_probes, n_envs))
    cos_h_el = np.empty((n_probes, n_envs))
    for e in range(n_envs):
        for n in range(n_probes):
            a, b = positions_deg[e, n, 0] * half, positions_deg[e, n, 1] * half
            sin_h_az[n, e], cos_h_az[n, e] = math.sin(a), math.cos(a)
            sin_h_el[n, e], cos_h_el[n, e] = math.sin(b), math.cos(b)
            cos1[n, e] = math.cos(positions_deg[e, n, 1] * (2.0 * half))
    el = np.empty(size * n_envs)
    d_az = np.empty((n_probes, size * n_envs))
    d_el = np.empty((n_probes, size * n_envs))
    c12 = np.empty((n_probes, size * n_envs))
    for i in range(size):
        for e in range(n_envs):
            k = i * n_envs + e
            el[k] = el_deg[e, i]
            s_a, c_a = math.sin(az_deg[e, i] * half), math.cos(az_deg[e, i] * half)
            s_e, c_e = math.sin(el_deg[e, i] * half), math.cos(el_deg[e, i] * half)
            cos_el2 = 1.0 - 2.0 * s_e * s_e  # cos(el) from sin(el / 2)
            for n in range(n_probes):
                d_az[n, k] = s_a * cos_h_az[n, e] - c_a * sin_h_az[n, e]
                d_el[n, k] = s_e * cos_h_el[n, e] - c_e * sin_h_el[n, e]
                c12[n, k] = cos1[n, e] * cos_el2
    return cos1, el, d_az, d_el, c12
