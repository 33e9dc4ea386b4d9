"""The lattice models of the two pattern families, for the fast matcher's bounds (``bounds``).

``DishLattice`` (a parabolic dish: the haversine of the off-axis angle from per-axis terms, then the
radial table; its hot loops compiled in ``dish_kernels``) and ``PlanarLattice`` (a planar array: the
separable array factors from node tables) answer ``bounds.LatticeModel``'s two questions for their
pattern; ``lattice_model`` picks the model of a pattern, None where there is none (the matcher then
searches the grid).  The widening margins (``_REL``, ``_ABS``: ``tolerances``, shared with the compiled
kernels) absorb float64 rounding (~1e-15 relative) with a wide safety factor. Angles are degrees, pattern
values dB.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .bounds import (
    _NEWTON_STEPS,
    LatticeModel,
    RangeExtrema,
    _as_pairs,
    _axis_sin_cos,
    _flat,
    _full,
)
from .patterns import GAIN_FLOOR_DB, ParabolicDish, Pattern, PlanarArray, _array_factor, direction_cosines
from .tolerances import DEG_PER_RAD as _DEG
from .tolerances import WIDEN_ABS as _ABS
from .tolerances import WIDEN_REL as _REL

_FLOOR_POWER = 10.0 ** (GAIN_FLOOR_DB / 10.0)
_NO_NODE = 1e300  # pushes the extreme of an empty node range out of a min / max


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
        # lazy: numba (+llvmlite, ~1 s) compiles on first use; physics/env imports stay numba-free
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
        # lazy: numba, as in prepare
        from . import dish_kernels

        env, (i,), (j,) = _as_pairs(at, (np.asarray(i),), (np.asarray(j),))
        return dish_kernels.point_cost_ranges(ctx.d_az, ctx.d_el, ctx.c12, meas_t, env, i, j, ctx.cos1.shape[1],
                                              self._values, self._slopes, self._step, self._point_half_db,
                                              bool(known_offset))

    def block_lower_bounds(self, ctx, meas_t, at, i_lo, i_hi, j_lo, j_hi, known_offset, tight=True):
        # lazy: numba, as in prepare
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
