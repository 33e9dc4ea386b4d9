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
into bounds of the least-squares match cost.

All bounds are valid in exact arithmetic; the widening margins (``_REL``, ``_ABS``) absorb float64
rounding (~1e-15 relative) with a wide safety factor. Angles are degrees, pattern values dB.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .patterns import GAIN_FLOOR_DB, ParabolicDish, Pattern, PlanarArray, _array_factor, direction_cosines
from .tolerances import DEG_PER_RAD as _DEG
from .tolerances import WIDEN_ABS as _ABS
from .tolerances import WIDEN_REL as _REL

_FLOOR_POWER = 10.0 ** (GAIN_FLOOR_DB / 10.0)
_NO_NODE = 1e300  # pushes the extreme of an empty node range out of a min / max
_NEWTON_STEPS = 2  # of cost_lower_bound's offset search (see there)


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


@dataclass
class _DishContext:
    cos1: np.ndarray  # (N, E) cos(probe elevation)
    el: np.ndarray  # (L * E,) window elevations, degrees (layout: see ``Pairs``)
    d_az: np.ndarray  # (N, L * E) sin((az_i - az_probe) / 2): signed, non-decreasing along the window
    d_el: np.ndarray  # (N, L * E) sin((el_j - el_probe) / 2)
    c12: np.ndarray  # (N, L * E) cos(probe el) cos(window el j)

    # the haversine's terms d^2 (the compiled kernels square d themselves: less memory to stream)
    @property
    def s_az(self) -> np.ndarray:
        return self.d_az * self.d_az

    @property
    def s_el(self) -> np.ndarray:
        return self.d_el * self.d_el


class DishLattice(LatticeModel):
    """Parabolic dish: haversine of the off-axis angle from per-axis terms, then the radial table.

    hav = sin^2(d_el/2) + cos(el1) cos(el2) sin^2(d_az/2) is separable on the lattice: each term
    depends on one window axis, so the trigonometry runs on (N + L) E values instead of N L^2 E. The
    terms agree with ``off_axis_angle_deg``'s to ~1e-16 (point values carry a 1e-9 allowance, and exact
    costs come from the grid search's own code). For a block, the half-angle sines are monotone along
    each axis, so the extremes of every term, hence of the angle, come from the block's edges; the
    table is piecewise linear, so its extremes over an angle range are at the range's ends or at nodes
    inside it.
    """

    def __init__(self, pattern: ParabolicDish):
        self._values = pattern._table.values
        self._step = pattern._table.step_deg
        self._last = self._values.size - 1
        self._slopes = np.diff(self._values)  # interpolation as v[i] + (v[i+1] - v[i]) frac: one product less
        self._extrema = RangeExtrema(self._values)
        # the point values' allowance: the relative part taken at the table's largest magnitude
        self._point_half_db = _ABS + _REL * float(np.max(np.abs(self._values)))
        self._half_sine = _HalfSineNodes(self._step, self._last)

    def prepare(self, positions_deg, az_deg, el_deg):
        # one compiled pass (``dish_kernels.dish_context``): sin((a2 - a1) / 2) by the difference formula,
        # so the sines and cosines run per probe and per window index only. Its error, ~1e-17 (absolute),
        # moves an angle by ~1e-15 deg: far inside the 1e-9 margins
        from . import dish_kernels

        pos = np.ascontiguousarray(positions_deg, dtype=float)
        return _DishContext(*dish_kernels.dish_context(pos, np.ascontiguousarray(az_deg, dtype=float),
                                                       np.ascontiguousarray(el_deg, dtype=float)))

    # 2 arcsin(sqrt(hav)) radians -> table node units, one product
    def _nodes(self, hav: np.ndarray) -> np.ndarray:
        # hav >= 0 (a sum of non-negative terms), so clipping at 1 is the reference's clip to [0, 1]
        return np.arcsin(np.sqrt(np.minimum(hav, 1.0))) * (2.0 * _DEG / self._step)

    def _at(self, x: np.ndarray) -> np.ndarray:
        """The table at fractional node positions x in [0, last] (``_RadialTable``'s interpolation)."""
        i = np.minimum(x.astype(np.int64), self._last - 1)
        return self._values.take(i) + self._slopes.take(i) * (x - i)

    def point_db(self, ctx, at, i, j):
        hav = at.cols(ctx.s_el, j) + at.cols(ctx.c12, j) * at.rows(ctx.s_az, i)
        ref = _flat(self._at(np.minimum(self._nodes(hav), self._last)), ctx.cos1.shape[0])
        # the grid search's arithmetic up to a few roundings (~1e-15 relative), far inside this allowance
        return ref, self._point_half_db

    def interval_db(self, ctx, at, i_lo, i_hi, j_lo, j_hi, tight=True):
        def axis_range(pick, d, lo, hi):
            # sin(delta / 2) over the block: [d_lo, d_hi]; its square is smallest at the value nearest 0
            d_lo, d_hi = pick(d, lo), pick(d, hi)
            near = np.maximum(np.maximum(d_lo, -d_hi), 0.0)
            far = np.maximum(np.abs(d_lo), np.abs(d_hi))
            return near * near, far * far

        az_near, az_far = axis_range(at.rows, ctx.d_az, i_lo, i_hi)
        el_near, el_far = axis_range(at.cols, ctx.d_el, j_lo, j_hi)
        c_lo, c_hi = at.cols(ctx.c12, j_lo), at.cols(ctx.c12, j_hi)
        # cos(el2) over the block (|el| < 90 deg): smallest at an edge, largest (1) at 0 if it spans it
        spans_zero = (at.cols(ctx.el, j_lo) <= 0.0) & (at.cols(ctx.el, j_hi) >= 0.0)
        c_max = np.where(spans_zero, at.probe(ctx.cos1), np.maximum(c_lo, c_hi))
        n = ctx.cos1.shape[0]
        x_lo = _flat(self._nodes(el_near + np.minimum(c_lo, c_hi) * az_near), n) * (1 - _REL) - _ABS / self._step
        x_hi = _flat(self._nodes(el_far + c_max * az_far), n) * (1 + _REL) + _ABS / self._step
        return self._table_range(x_lo, x_hi, tight)

    # the matcher's two questions, fused into one compiled pass each (``dish_kernels``; same bounds)
    def point_cost_ranges(self, ctx, meas_t, at, i, j, known_offset):
        from . import dish_kernels

        env, (i,), (j,) = _as_pairs(at, (np.asarray(i),), (np.asarray(j),))
        return dish_kernels.point_cost_ranges(ctx.d_az, ctx.d_el, ctx.c12, meas_t, env, i, j, ctx.cos1.shape[1],
                                              self._values, self._slopes, self._step, self._point_half_db,
                                              bool(known_offset))

    def block_lower_bounds(self, ctx, meas_t, at, i_lo, i_hi, j_lo, j_hi, known_offset, tight=True):
        from . import dish_kernels

        env, (i_lo, i_hi), (j_lo, j_hi) = _as_pairs(at, (np.asarray(i_lo), np.asarray(i_hi)),
                                                    (np.asarray(j_lo), np.asarray(j_hi)))
        ext, nb = self._extrema, self._half_sine
        return dish_kernels.block_lower_bounds(ctx.d_az, ctx.d_el, ctx.c12, ctx.el, ctx.cos1, meas_t, env, i_lo,
                                               i_hi, j_lo, j_hi, ctx.cos1.shape[1], self._values, self._slopes,
                                               ext._min, ext._max, ext._log2, ext._pow2, self._step, bool(tight),
                                               bool(known_offset), _NEWTON_STEPS, nb.floor, nb.ceil, 1.0 / nb.ds,
                                               nb.last_cell)

    def _table_range(self, x_lo, x_hi, tight: bool):
        """Bounds of the interpolated table between node positions x_lo and x_hi (angle / step).
        ``tight``: its exact range, from the values at the two ends and the nodes strictly inside; else
        the (cheaper, up to a node wider) range of the nodes that bracket it."""
        last = self._last
        x_lo = np.minimum(np.maximum(x_lo, 0.0), last)
        x_hi = np.minimum(x_hi, last)
        if not tight:
            mn, mx = self._extrema(np.minimum(x_lo.astype(np.int64), last - 1), np.ceil(x_hi).astype(np.int64))
            return mn - _ABS, mx + _ABS
        end_lo, end_hi = self._at(x_lo), self._at(x_hi)
        k_lo = x_lo.astype(np.int64) + 1
        k_hi = np.ceil(x_hi).astype(np.int64) - 1
        none = (k_lo > k_hi) * _NO_NODE
        k_lo = np.minimum(k_lo, last)
        mn, mx = self._extrema(k_lo, np.maximum(k_hi, k_lo))
        lo = np.minimum(np.minimum(end_lo, end_hi), mn + none)
        hi = np.maximum(np.maximum(end_lo, end_hi), mx - none)
        return lo - _ABS, hi + _ABS


class _HalfSineNodes:
    """Table nodes that bracket the off-axis angle of a half-angle sine s = sin(theta / 2), without the
    arcsine: on a uniform lattice of s (cells of at most a quarter node), ``floor[q]`` is a node at or below
    the angle of every s in cell q and ``ceil[q]`` one at or above it (theta is increasing in s), each with
    the widening of ``DishLattice.interval_db``'s non-tight range, so the node range they give holds that
    range. Cells past the table's end map to its last segment, as the clip to the last node does."""

    def __init__(self, step_deg: float, last: int):
        scale = 2.0 * _DEG / step_deg  # node units per radian of the half angle
        s_end = math.sin(min(math.pi, math.radians(last * step_deg * (1 + 1e-6) + 2 * step_deg)) / 2)
        self.ds = 0.25 * math.sqrt(max(1.0 - s_end * s_end, 1e-12)) / scale
        self.last_cell = int(math.ceil(s_end / self.ds))
        x = np.arcsin(np.minimum(np.arange(self.last_cell + 2) * self.ds, 1.0)) * scale
        widen = _ABS / step_deg
        self.floor = np.clip(np.floor(x[:-1] * (1 - _REL) - widen), 0, last - 1).astype(np.int64)
        self.ceil = np.clip(np.ceil(x[1:] * (1 + _REL) + widen), 0, last).astype(np.int64)
        self.floor[-1], self.ceil[-1] = last - 1, last  # beyond the table: its last segment


class _ArrayFactorTable:
    """The signed array factor of one axis on a fine uniform grid of direction-cosine offsets, with
    rigorous error bounds: |AF'| <= L1 = 2 pi sum w|x| / sum w and |AF''| <= L2 = (2 pi)^2 sum w x^2 / sum w
    (x: element positions in wavelengths), so linear interpolation errs by at most h^2 L2 / 8 and any
    value in a range lies within h L1 / 2 of a node's."""

    def __init__(self, weights: np.ndarray, spacing_wl: float, reach: float, margin: float):
        n = weights.size
        x = (np.arange(n) - (n - 1) / 2.0) * spacing_wl
        total = float(np.sum(weights))
        lip1 = 2.0 * math.pi * float(np.sum(weights * np.abs(x))) / total
        lip2 = (2.0 * math.pi) ** 2 * float(np.sum(weights * x**2)) / total
        self.h = min(2.0 * margin / lip1, reach / 64.0)
        self.reach = reach
        self.nodes = int(math.ceil(2.0 * reach / self.h)) + 1
        self.values = _array_factor(weights, spacing_wl, -reach + self.h * np.arange(self.nodes))
        self.range_margin = lip1 * self.h / 2.0 + 1e-12
        self.interp_error = lip2 * self.h**2 / 8.0 + 1e-12
        self.extrema = RangeExtrema(self.values)

    def point(self, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """|AF(d)| (interpolated) and its error bound; outside the table: 0.5 +- 0.5 (|AF| <= 1)."""
        x = (d + self.reach) / self.h
        inside = (x >= 0.0) & (x <= self.nodes - 1)
        x = np.minimum(np.maximum(x, 0.0), self.nodes - 1)
        i = np.minimum(x.astype(np.int64), self.nodes - 2)
        frac = x - i
        v = self.values.take(i) * (1.0 - frac) + self.values.take(i + 1) * frac
        return np.where(inside, np.abs(v), 0.5), np.where(inside, self.interp_error, 0.5)

    def abs_range(self, d_lo: np.ndarray, d_hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of |AF(d)| for d in [d_lo, d_hi]; outside the table the trivial [0, 1]."""
        inside = (d_lo >= -self.reach) & (d_hi <= self.reach)
        i_lo = np.minimum(np.maximum(np.floor((d_lo + self.reach) / self.h), 0), self.nodes - 1)
        i_hi = np.minimum(np.maximum(np.ceil((d_hi + self.reach) / self.h), i_lo), self.nodes - 1)
        mn, mx = self.extrema(i_lo.astype(np.int64), i_hi.astype(np.int64))
        lo, hi = mn - self.range_margin, mx + self.range_margin
        abs_lo = np.maximum(np.maximum(lo, -hi), 0.0)  # 0 where the signed range spans a null
        abs_hi = np.maximum(np.abs(lo), np.abs(hi))
        return np.where(inside, abs_lo, 0.0), np.where(inside, abs_hi, 1.0)


def _to_db(amplitude: np.ndarray) -> np.ndarray:
    return 10.0 * np.log10(np.maximum(amplitude**2, _FLOOR_POWER))


@dataclass
class _PlanarContext:
    u: np.ndarray  # (N, E) probe direction cosines
    v: np.ndarray
    element: np.ndarray  # (N, E) element factor cos^q of the probe's angle from the array normal
    sin_az: np.ndarray  # (L * E,) sin of the window azimuths (+ evaluation), layout: see ``Pairs``
    cos_el: np.ndarray  # (L * E,) cos of the window elevations (+ evaluation)
    sin_el: np.ndarray
    el: np.ndarray  # (L * E,) window elevations + evaluation, degrees


class PlanarLattice(LatticeModel):
    """Planar array: AF_x(u - u0) AF_y(v - v0) cos^q(probe's angle from the normal), direction cosines.

    The beam's u0 = cos(el) sin(az) and v0 = sin(el) are products of per-axis terms, so no trigonometry
    runs per candidate; the array factors come from fine tables (``_ArrayFactorTable``) with rigorous
    error bounds. Over a block, u0 and v0 lie in intervals from the per-axis extremes, hence du, dv do.
    """

    def __init__(self, pattern: PlanarArray, extent_deg: float, margin_amplitude: float = 1e-3):
        self._pattern = pattern
        self._eval = np.asarray(pattern.evaluation_angle_deg, float)
        # probes and beams lie within extent_deg of the evaluation direction: |du|, |dv| <= 2 sin(reach)
        reach = 2.0 * math.sin(math.radians(min(90.0, extent_deg + float(np.max(np.abs(self._eval))))))
        self._tables = [_ArrayFactorTable(pattern._wx, pattern.spacing_wl, reach, margin_amplitude),
                        _ArrayFactorTable(pattern._wy, pattern.spacing_wl, reach, margin_amplitude)]

    def prepare(self, positions_deg, az_deg, el_deg):
        u, v = direction_cosines(positions_deg + self._eval)  # as the pattern computes them
        element = np.sqrt(np.clip(1.0 - u**2 - v**2, 0.0, 1.0)) ** self._pattern.element_exponent_q
        sin_az, _ = _axis_sin_cos(az_deg, 1.0, self._eval[0])  # (L, E), layout: see ``Pairs``
        sin_el, cos_el = _axis_sin_cos(el_deg, 1.0, self._eval[1])
        return _PlanarContext(u.T.copy(), v.T.copy(), element.T.copy(), sin_az.ravel(), cos_el.ravel(),
                              sin_el.ravel(), (el_deg.T + self._eval[1]).ravel())

    def point_db(self, ctx, at, i, j):
        n = ctx.u.shape[0]
        u0 = at.cols(ctx.cos_el, j) * at.rows(ctx.sin_az, i)
        ax, ex = self._tables[0].point(_flat(at.probe(ctx.u) - u0, n))
        ay, ey = self._tables[1].point(_flat(_full(at.probe(ctx.v) - at.cols(ctx.sin_el, j), u0), n))
        element = _flat(_full(at.probe(ctx.element), u0), n)
        amp = ax * ay * element
        err = element * (ex * ay + ey * ax + ex * ey) + _ABS
        ref = _to_db(amp)
        half = np.maximum(ref - _to_db(np.maximum(amp - err, 0.0)), _to_db(amp + err) - ref)
        return ref, half + _ABS + _REL * np.abs(ref)

    def interval_db(self, ctx, at, i_lo, i_hi, j_lo, j_hi, tight=True):
        n = ctx.u.shape[0]
        s_lo, s_hi = at.rows(ctx.sin_az, i_lo), at.rows(ctx.sin_az, i_hi)
        c_a, c_b = at.cols(ctx.cos_el, j_lo), at.cols(ctx.cos_el, j_hi)
        spans_zero = (at.cols(ctx.el, j_lo) <= 0.0) & (at.cols(ctx.el, j_hi) >= 0.0)
        c_min = np.minimum(c_a, c_b)
        c_max = np.where(spans_zero, 1.0, np.maximum(c_a, c_b))
        # u0 = cos(el) sin(az): bilinear in a positive and a signed factor, extremes at the corners
        u0_lo = np.minimum(c_min * s_lo, c_max * s_lo)
        u0_hi = np.maximum(c_min * s_hi, c_max * s_hi)
        v0_lo, v0_hi = at.cols(ctx.sin_el, j_lo), at.cols(ctx.sin_el, j_hi)
        u, v = at.probe(ctx.u), at.probe(ctx.v)
        widen = _REL + _ABS
        ax_lo, ax_hi = self._tables[0].abs_range(_flat(u - u0_hi - widen, n), _flat(u - u0_lo + widen, n))
        ay_lo, ay_hi = self._tables[1].abs_range(_flat(_full(v - v0_hi - widen, u0_lo), n),
                                                 _flat(_full(v - v0_lo + widen, u0_lo), n))
        element = _flat(_full(at.probe(ctx.element), u0_lo), n)
        return _to_db(ax_lo * ay_lo * element) - _ABS, _to_db(ax_hi * ay_hi * element) + _ABS


def lattice_model(pattern: Pattern, extent_deg: float) -> LatticeModel | None:
    """The lattice model of a 2D pattern the fast matcher supports (dish, planar array), else None.

    extent_deg: how far (degrees, per axis) probes and beams may lie from the nominal direction.
    """
    if pattern.dims != 2:
        return None
    if isinstance(pattern, ParabolicDish):
        return DishLattice(pattern)
    if isinstance(pattern, PlanarArray):
        return PlanarLattice(pattern, extent_deg)
    return None
