"""Reference-pattern values and bounds on a 2D candidate lattice, for the fast matcher (``fast_matcher``).

The matcher's candidates form a lattice: candidate (i, j) of env e is the beam (az[e, i], el[e, j]),
degrees. A ``LatticeModel`` answers two questions about every probe and such candidates, vectorised
(arrays (N, P): probe-major, so that every numpy operation runs along the long axis):

* ``point_db``: the reference value ``reference_db(probe, beam)`` of single candidates, from per-axis
  terms (no per-candidate trigonometry), with a rigorous error half-width;
* ``interval_db``: an interval that holds the reference value for every candidate of a block (a
  rectangle of the lattice).

Which candidates or blocks is said by a ``Pairs`` (any list of (env, row, column) pairs) or a ``Grid``
(the same rows and columns in every env: the whole window cut into blocks, where the per-axis terms
broadcast instead of being gathered). ``cost_range`` and ``cost_lower_bound`` turn values and intervals
into bounds of the least-squares match cost. The models of the two pattern families (``DishLattice``,
``PlanarLattice``) and ``lattice_model``, which picks one for a pattern, are in ``lattice_models``.

All bounds are valid in exact arithmetic; the models' widening margins (``tolerances``) absorb float64
rounding (~1e-15 relative) with a wide safety factor. Angles are degrees, pattern values dB.
"""

from __future__ import annotations

import math

import numpy as np

_NEWTON_STEPS = 2  # of cost_lower_bound's offset search (see there; the dish's kernels take it too)


class RangeExtrema:
    """Min and max of a 1D array over inclusive index ranges ``[lo, hi]``, O(1) per query (sparse table).

    Level k holds the extrema of every run of 2^k consecutive entries; a range is covered by two
    (overlapping) runs of the largest power of two that fits in it.
    """

    def __init__(self, values: np.ndarray):
        values = np.asarray(values, dtype=float)
        n = values.size
        mins, maxs = [values], [values]
        while (1 << len(mins)) <= n:
            half = 1 << (len(mins) - 1)
            mins.append(np.minimum(mins[-1][:-half], mins[-1][half:]))
            maxs.append(np.maximum(maxs[-1][:-half], maxs[-1][half:]))
        # one flat (levels * n) array per side, so that a query is a single gather per run
        self._min = np.full((len(mins), n), np.inf)
        self._max = np.full((len(mins), n), -np.inf)
        for level, (lo, hi) in enumerate(zip(mins, maxs)):
            self._min[level, : lo.size] = lo
            self._max[level, : hi.size] = hi
        self._min, self._max = self._min.ravel(), self._max.ravel()
        self._n = n
        self._log2 = np.zeros(n + 1, dtype=np.int64)  # floor(log2(length)) without float logs
        self._log2[2:] = np.floor(np.log2(np.arange(2, n + 1))).astype(np.int64)
        self._pow2 = 1 << self._log2

    def __call__(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) over ``values[lo..hi]``; ``0 <= lo <= hi < n`` (integer arrays, same shape)."""
        length = hi - lo + 1
        a = self._log2.take(length) * self._n + lo
        b = a + length - self._pow2.take(length)
        return (np.minimum(self._min.take(a), self._min.take(b)),
                np.maximum(self._max.take(a), self._max.take(b)))


# ------------------------------------------------------------------------------------ cost bounds
def cost_range(measured_db, ref_db, half_width_db, known_offset: bool) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (P,) of the cost of candidates whose reference values lie within ``half_width_db`` ((N, P),
    or one scalar for all) of ``ref_db`` (N, P): with residuals r~ + e, |e_n| <= w_n, the cost ||P r||^2
    (P the centring or the identity, a projection) lies within (||P r~|| -+ ||w||)^2."""
    r = measured_db - ref_db
    if not known_offset:
        r -= r.sum(axis=0) / r.shape[0]
    root = np.sqrt(np.einsum("np,np->p", r, r))
    if np.ndim(half_width_db) == 0:  # one allowance for every probe and candidate
        slack = math.sqrt(r.shape[0]) * float(half_width_db)
    else:
        slack = np.sqrt(np.einsum("np,np->p", half_width_db, half_width_db))
    return np.maximum(root - slack, 0.0) ** 2, (root + slack) ** 2


def cost_lower_bound(lo: np.ndarray, hi: np.ndarray, known_offset: bool, newton_steps: int | None = None) -> np.ndarray:
    """Lower bound (P,) of the cost when residual n lies in ``[lo[n], hi[n]]`` (N, P), dB.

    Calibrated level (c = 0): exactly min sum_n r_n^2 = sum_n dist(0, [lo_n, hi_n])^2.

    Unknown level: the cost is ||P r||^2 with P the centring projection. For any y with sum_n y_n = 0,
    ||P r||^2 >= 2 y.P r - ||y||^2 = 2 y.r - ||y||^2 >= 2 sum_n min(y_n lo_n, y_n hi_n) - ||y||^2: a valid
    bound for every such y, equal to the minimum at y = P r* (r* the minimising residuals; duality). y is
    taken from the offset c that minimises f(c) = sum_n dist(c, [lo_n, hi_n])^2, approximated by
    ``newton_steps`` Newton steps on the piecewise quadratic f (two give ~97% of the exact minimum at a
    fifth of the cost of solving for it exactly); y_n = clip(c, lo_n, hi_n) - c, centred.
    """
    if known_offset:
        gap = np.maximum(lo, 0.0) + np.maximum(-hi, 0.0)
        return np.einsum("np,np->p", gap, gap)
    newton_steps = _NEWTON_STEPS if newton_steps is None else newton_steps
    n = lo.shape[0]
    c = (lo + hi).sum(axis=0) * (0.5 / n)
    for _ in range(newton_steps):  # a fixed few steps, each vectorised over all blocks
        grad = n * c - np.minimum(np.maximum(c, lo), hi).sum(axis=0)  # f'(c) / 2
        outside = ((c <= lo) | (c >= hi)).sum(axis=0)  # f''(c) / 2 on this piece
        c = c - grad / np.maximum(outside, 1)
    y = np.minimum(np.maximum(c, lo), hi) - c
    y -= y.sum(axis=0) / n
    bound = 2.0 * np.minimum(y * lo, y * hi).sum(axis=0) - np.einsum("np,np->p", y, y)
    return np.maximum(bound, 0.0)


# ------------------------------------------------------------------------- which candidates / blocks
class Pairs:
    """(env, row i, column j) pairs; arrays come out (N, P) per probe or (P,) per axis.

    Per-axis arrays are flat (..., L * E): index i of env e at i * E + e (axis-index major, so that a
    ``Grid`` reads them with the env axis innermost)."""

    def __init__(self, n_envs: int, env: np.ndarray):
        self.n_envs, self.env = n_envs, env

    def probe(self, values: np.ndarray) -> np.ndarray:  # (N, E) -> (N, P)
        return values.take(self.env, axis=1)

    def axis(self, values: np.ndarray, index: np.ndarray) -> np.ndarray:  # (..., L * E) -> (..., P)
        return values.take(index * self.n_envs + self.env, axis=-1)

    rows = cols = axis


class Grid:
    """The same rows and columns in every env (indices (B,) per axis): arrays broadcast to
    (N, B, B, E), env innermost so that every operation runs along the long axis, and come out flat,
    (N, B * B * E): block (bi, bj) of env e at (bi * B + bj) * E + e."""

    def __init__(self, n_envs: int):
        self.n_envs = n_envs

    def probe(self, values: np.ndarray) -> np.ndarray:  # (N, E) -> (N, 1, 1, E)
        return values[:, None, None, :]

    def _axis(self, values: np.ndarray, index: np.ndarray) -> np.ndarray:  # (..., L * E) -> (..., B, E)
        return values.reshape(values.shape[:-1] + (-1, self.n_envs))[..., index, :]

    def rows(self, values, index):  # -> (..., B, 1, E)
        return self._axis(values, index)[..., :, None, :]

    def cols(self, values, index):  # -> (..., 1, B, E)
        return self._axis(values, index)[..., None, :, :]


def _flat(a: np.ndarray, n: int) -> np.ndarray:
    """Grid results (N, B, B, E) -> (N, B * B * E); pair results pass through."""
    return a.reshape(n, -1) if a.ndim > 2 else a


def _full(a: np.ndarray, like: np.ndarray) -> np.ndarray:
    """``a`` broadcast to the shape of ``a`` and ``like`` together (per-column terms to block shape)."""
    return np.broadcast_to(a, np.broadcast_shapes(a.shape, like.shape))


def _axis_sin_cos(values_deg: np.ndarray, scale: float, shift_deg: float = 0.0):
    """sin and cos (L, E) of ``scale * radians(values + shift)`` for one window axis (E, L), degrees."""
    x = np.radians(values_deg.T + shift_deg) * scale
    return np.sin(x), np.cos(x)


# --------------------------------------------------------------------------------------- models
class LatticeModel:
    """Interface; see the module docstring. ``prepare`` precomputes per-probe and per-axis terms of one
    call's window: probes (E, N, 2), window axes az, el (E, L), all degrees."""

    def prepare(self, positions_deg: np.ndarray, az_deg: np.ndarray, el_deg: np.ndarray):
        raise NotImplementedError

    def point_db(self, ctx, at: Pairs | Grid, i, j) -> tuple[np.ndarray, np.ndarray]:
        """Reference values (N, P) of candidates (az[i], el[j]) and an error half-width."""
        raise NotImplementedError

    def interval_db(self, ctx, at: Pairs | Grid, i_lo, i_hi, j_lo, j_hi, tight: bool = True):
        """(lo, hi) (N, P) holding the reference value of every candidate in rows i_lo..i_hi, columns
        j_lo..j_hi (inclusive) of the window; ``tight`` False allows a wider, cheaper interval (for big
        blocks, where the width comes from the block anyway)."""
        raise NotImplementedError

    # The matcher asks for costs, not reference values: these compose the two steps (a model may fuse them)
    def point_cost_ranges(self, ctx, meas_t, at: Pairs | Grid, i, j, known_offset: bool):
        """Bounds (P,), (P,) of the match cost of candidates (az[i], el[j]) (``cost_range`` of
        ``point_db``); meas_t (N, E) the measured powers, probe-major, dB."""
        ref, half = self.point_db(ctx, at, i, j)
        return cost_range(_probe_rows(at, meas_t, ref.shape[1]), ref, half, known_offset)

    def block_lower_bounds(self, ctx, meas_t, at: Pairs | Grid, i_lo, i_hi, j_lo, j_hi, known_offset: bool,
                           tight: bool = True) -> np.ndarray:
        """Lower bound (P,) of the match cost over each block (``cost_lower_bound`` of ``interval_db``)."""
        r_lo, r_hi = self.interval_db(ctx, at, i_lo, i_hi, j_lo, j_hi, tight=tight)
        m = _probe_rows(at, meas_t, r_lo.shape[1])
        return cost_lower_bound(m - r_hi, m - r_lo, known_offset)


def _probe_rows(at: Pairs | Grid, meas_t: np.ndarray, p: int) -> np.ndarray:
    """Per-probe values (N, E) laid out as ``at``'s flat results (N, P)."""
    return at.probe(meas_t) if isinstance(at, Pairs) else np.tile(meas_t, (1, p // meas_t.shape[1]))


def _as_pairs(at: Pairs | Grid, rows: tuple, cols: tuple):
    """The (env, row indices..., column indices...) of every result of ``at``, in its flat order: a
    ``Grid``'s blocks (bi * B + bj) * E + e expanded from its (B,) index arrays; a ``Pairs``' as given."""
    if isinstance(at, Pairs):
        return at.env, rows, cols
    b, e = rows[0].size, at.n_envs
    r = np.repeat(np.arange(b), b * e)
    c = np.tile(np.repeat(np.arange(b), e), b)
    return np.tile(np.arange(e), b * b), tuple(a[r] for a in rows), tuple(a[c] for a in cols)
