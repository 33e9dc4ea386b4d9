"""Fast 2D pattern matcher: the full-window grid point, found by branch and bound.

``PatternMatcher`` evaluates the least-squares cost of every candidate in its (2k+1)^2 window (1681 for
the 2D dish and a 1 deg half-width) for every probe. ``FastPatternMatcher`` returns exactly the same grid
point while touching a small fraction of them one by one (``bounds``: the lattice model of the
pattern):

1. the window is cut into square blocks (``block_sizes[0]`` candidates per side, the same blocks in
   every env); the approximate costs of the blocks' middle candidates and of the patch around the best of
   them (``descent_radius``), each with a rigorous error allowance, bound the window minimum from above;
2. for every block, an interval holding each probe's reference value anywhere in the block gives a lower
   bound of the cost there; blocks whose bound exceeds the upper bound cannot hold the minimum and are
   dropped, the others are split (``block_sizes``) and bounded again;
3. the single candidates left get cost bounds of their own, and only those whose lower bound does not
   exceed the best upper bound are left; where one is left it is the minimum, where more are (ties,
   near-ties) they are evaluated exactly, by ``PatternMatcher.costs``
   in the grid search's own (E, N, K) layout, so bit for bit as the grid search evaluates them; the
   smallest wins, ties to the first candidate in the grid search's order (as ``np.argmin``).

Every bound holds in exact arithmetic and is widened by far more than float64 rounding can move it, so
no dropped candidate can be the grid search's minimum: the estimate equals the grid search's exactly,
not approximately. Everything is vectorised over (env, block) pairs; the only Python loop is over the
few block sizes. The lattice model answers in costs (``point_cost_ranges``, ``block_lower_bounds``): the
dish's are fused compiled loops (``dish_kernels``, numba), which stream each per-axis term once instead
of writing some sixty (N, P) temporaries, and take the non-tight range's nodes from a table in the
half-angle sine instead of an arcsine (1.3-1.5x on the 3-UAV dish, docs/benchmarks.md); the planar
array's compose numpy operations.

Supported: the 2D parabolic dish and the 2D planar array, with an unknown or a calibrated level, with or
without sub-grid refinement (the exact costs of the best point's four neighbours give the same parabolic
vertex as the grid search's); anything else falls back to the full window. Batches of fewer than ``min_envs``
envs use the full window too: there the fixed cost of the search's ~500 numpy calls exceeds the
arithmetic it saves (about 1.5 ms per call on the project's box, against ~0.3 ms per env for the grid).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .bounds import Grid, LatticeModel, Pairs
from .estimator import PatternMatcher, parabolic_vertex_deg
from .lattice_models import lattice_model

# a block is dropped only if its bound exceeds the best cost by more than float64 rounding could explain
_PRUNE_REL, _PRUNE_ABS = 1e-9, 1e-9


@dataclass
class FastPatternMatcher(PatternMatcher):
    """``PatternMatcher`` whose 2D ``estimate`` returns the same grid point by branch and bound.

    block_sizes: side lengths (candidates) of the blocks at each level, each a multiple of the next.
    descent_radius: half-width (candidates) of the patch around the best level-0 block middle whose
        costs tighten the first upper bound (0: none).
    level_points: also bound the minimum by the middle candidates of the blocks of every finer level
        (more work than it saves on the scenarios measured; off).
    row_width: candidates per row of an exact cost evaluation (>= 2: a (rows, N, 1) layout would round
        the sensor sum differently from the grid search's).
    min_envs: batches smaller than this use the full window (per-call overhead, see the module doc).

    The defaults were chosen on the 2D scenarios' benchmark and evaluation episodes (docs/benchmarks.md);
    every setting returns the same estimates.
    """

    block_sizes: tuple[int, ...] = (6, 3)
    descent_radius: int = 2
    level_points: bool = False
    row_width: int = 2
    min_envs: int = 8
    _model: LatticeModel | None = field(init=False, repr=False, default=None)

    def __post_init__(self) -> None:
        super().__post_init__()
        if any(a % b for a, b in zip(self.block_sizes, self.block_sizes[1:])) or self.row_width < 2:
            raise ValueError("block_sizes must each divide the previous one, and row_width must be >= 2")
        self._model = lattice_model(self.pattern, self.search_range_deg + 1.0)
        # the square patch around the best block middle whose costs tighten the first upper bound
        r = np.arange(-self.descent_radius, self.descent_radius + 1)
        self._patch = np.stack([a.ravel() for a in np.meshgrid(r, r, indexing="ij")])
        # offsets of the children of a block split r x r, per ratio r
        self._split = {}
        for a, b in zip(self.block_sizes, self.block_sizes[1:] + (1,)):
            di, dj = np.meshgrid(np.arange(a // b), np.arange(a // b), indexing="ij")
            self._split[a // b] = (di.ravel(), dj.ravel())

    @property
    def is_fast(self) -> bool:
        """Whether 2D estimates take the bounded search (else the full window, for any batch)."""
        return self._model is not None

    def estimate(self, positions_deg, measured_db, prior_deg) -> np.ndarray:
        positions_deg = np.asarray(positions_deg, float)
        measured_db = np.asarray(measured_db, float)
        if self._model is None or positions_deg.shape[0] < self.min_envs:
            return super().estimate(positions_deg, measured_db, prior_deg)
        return self._search(positions_deg, measured_db, np.asarray(prior_deg, float))

    # ------------------------------------------------------------------------------------ search
    def _window_axes(self, prior_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-axis candidate coordinates (E, L) each; candidate g = i * L + j is (az[i], el[j]).

        The same arithmetic as ``PatternMatcher.candidates``, per axis: the window is a clipped lattice,
        so the two axes are independent.
        """
        step = self.pattern.candidate_step_deg
        centre = np.rint(prior_deg / step) * step
        limit = np.floor(self.search_range_deg / step) * step
        centre = np.clip(centre, -limit, limit)
        axis = self._offsets[:: self._axis_len, 0]  # the per-axis offsets, as the grid search adds them
        ax = np.clip(centre[:, :, None] + axis[None, None, :], -limit, limit)  # (E, 2, L)
        return ax[:, 0], ax[:, 1]

    def _exact_costs(self, pos, meas, az, el, env, i, j) -> np.ndarray:
        """Grid-search cost of candidates (az[env, i], el[env, j]) (P,), env-sorted, bit for bit."""
        w = self.row_width
        e_total = pos.shape[0]
        counts = np.bincount(env, minlength=e_total)
        first = np.cumsum(counts) - counts
        k = np.arange(env.size) - first[env]  # rank of each pair within its env
        n_rows = -(-counts // w)
        row = (np.cumsum(n_rows) - n_rows)[env] + k // w
        col = k % w
        starts = col == 0
        # rows padded with their first candidate (a duplicate costs the same and changes nothing)
        gi = np.repeat(i[starts][:, None], w, axis=1)
        gj = np.repeat(j[starts][:, None], w, axis=1)
        gi[row, col], gj[row, col] = i, j
        row_env = env[starts]
        cand = np.stack([az[row_env[:, None], gi], el[row_env[:, None], gj]], axis=-1)  # (R, w, 2)
        return self.costs(pos[row_env], meas[row_env], cand)[row, col]

    def _search(self, pos, meas, prior) -> np.ndarray:
        e_total, size = pos.shape[0], self._axis_len
        known = self.known_offset
        az, el = self._window_axes(prior)
        model = self._model
        ctx = model.prepare(pos, az, el)
        meas_t = meas.T.copy()  # (N, E): probe-major, as the lattice model's arrays
        rows = np.arange(e_total)

        # level 0: the whole window in blocks, the same in every env (per-axis terms broadcast)
        s0 = self.block_sizes[0]
        lo0 = np.arange(0, size, s0)
        hi0 = np.minimum(lo0 + s0, size) - 1
        mid0 = (lo0 + hi0) // 2
        nb = lo0.size
        grid = Grid(e_total)
        upper_all = model.point_cost_ranges(ctx, meas_t, grid, mid0, mid0, known)[1].reshape(nb * nb, e_total)
        k = np.argmin(upper_all, axis=0)
        upper = upper_all[k, rows]
        # a tighter upper bound (fewer blocks survive): the candidates around the best block middle
        at_i, at_j = mid0[k // nb], mid0[k % nb]
        if self.descent_radius:
            ii = np.clip(at_i[:, None] + self._patch[0], 0, size - 1)
            jj = np.clip(at_j[:, None] + self._patch[1], 0, size - 1)
            pairs = Pairs(e_total, np.repeat(rows, self._patch.shape[1]))
            c = model.point_cost_ranges(ctx, meas_t, pairs, ii.ravel(), jj.ravel(), known)[1].reshape(e_total, -1)
            upper = np.minimum(upper, c.min(axis=1))
        bound = model.block_lower_bounds(ctx, meas_t, grid, lo0, hi0, lo0, hi0, known, tight=False)
        bound = bound.reshape(nb * nb, e_total)
        env, blk = np.nonzero((bound <= _slack(upper)[None, :]).T)  # env-major
        env, bi, bj = self._children(env, blk // nb, blk % nb, 0)

        # finer levels: the surviving blocks as (env, row, column) pairs, sorted by env
        for level in range(1, len(self.block_sizes)):
            s = self.block_sizes[level]
            lo_i, lo_j = bi * s, bj * s
            hi_i, hi_j = np.minimum(lo_i + s, size) - 1, np.minimum(lo_j + s, size) - 1
            pairs = Pairs(e_total, env)
            if self.level_points:  # the middle candidates of the blocks left: a tighter upper bound
                c_hi = model.point_cost_ranges(ctx, meas_t, pairs, (lo_i + hi_i) // 2, (lo_j + hi_j) // 2, known)[1]
                upper = np.minimum(upper, self._per_env_min(c_hi, env, e_total))
            bound = model.block_lower_bounds(ctx, meas_t, pairs, lo_i, hi_i, lo_j, hi_j, known)
            keep = bound <= _slack(upper).take(env)
            env, bi, bj = self._children(env[keep], bi[keep], bj[keep], level)

        # single candidates left: bounds of their costs, then the exact cost of those that may be minimal
        c_lo, c_hi = model.point_cost_ranges(ctx, meas_t, Pairs(e_total, env), bi, bj, known)
        upper = np.minimum(upper, self._per_env_min(c_hi, env, e_total))
        maybe = c_lo <= _slack(upper).take(env)
        env, bi, bj = env[maybe], bi[maybe], bj[maybe]
        g = bi * size + bj
        first = np.full(e_total, -1)
        # an env left with one candidate needs no exact cost: the grid search's minimum is among those left
        counts = np.bincount(env, minlength=e_total)
        alone = counts.take(env) == 1
        first[env[alone]] = g[alone]
        if not alone.all():  # exact costs, ties to the first candidate in window order (as np.argmin)
            env, g = env[~alone], g[~alone]
            cost = self._exact_costs(pos, meas, az, el, env, g // size, g % size)
            present, starts = np.unique(env, return_index=True)  # env is sorted
            segment = np.repeat(np.arange(present.size), np.diff(np.append(starts, env.size)))
            tied = cost == np.minimum.reduceat(cost, starts)[segment]
            first[present] = np.minimum.reduceat(np.where(tied, g, size * size), starts)
        est = np.stack([az[rows, first // size], el[rows, first % size]], axis=-1)
        if self.refine:
            est = est + self._refinement(pos, meas, az, el, first // size, first % size)
        return est

    def _refinement(self, pos, meas, az, el, i, j) -> np.ndarray:
        """The grid search's parabolic sub-grid offset (E, 2), degrees, from the exact costs of the best
        point (i, j) and its neighbours along each axis (clipped at the window's edge, as there)."""
        size, e_total = self._axis_len, pos.shape[0]
        ii = np.stack([i, i - 1, i + 1, i, i], axis=1).clip(0, size - 1)
        jj = np.stack([j, j, j, j - 1, j + 1], axis=1).clip(0, size - 1)
        env = np.repeat(np.arange(e_total), 5)  # env-sorted, as _exact_costs needs
        c = self._exact_costs(pos, meas, az, el, env, ii.ravel(), jj.ravel()).reshape(e_total, 5)
        step = self.pattern.candidate_step_deg
        return np.stack([parabolic_vertex_deg(c[:, 0], c[:, 1], c[:, 2], (i > 0) & (i < size - 1), step),
                         parabolic_vertex_deg(c[:, 0], c[:, 3], c[:, 4], (j > 0) & (j < size - 1), step)],
                        axis=-1)

    def _children(self, env, bi, bj, level):
        """Split blocks of level ``level`` into those of the next level (or single candidates), in
        env-major order so that the pairs stay sorted by env; blocks outside the window dropped."""
        sizes = self.block_sizes + (1,)
        r, child = sizes[level] // sizes[level + 1], sizes[level + 1]
        di, dj = self._split[r]
        env = np.repeat(env, r * r)
        bi = (bi[:, None] * r + di).ravel()
        bj = (bj[:, None] * r + dj).ravel()
        valid = (bi * child < self._axis_len) & (bj * child < self._axis_len)
        return env[valid], bi[valid], bj[valid]

    @staticmethod
    def _per_env_min(values: np.ndarray, env: np.ndarray, e_total: int) -> np.ndarray:
        """Minimum of ``values`` per env; ``env`` sorted and holding every env (the search keeps, for
        each env, at least the block of its minimum)."""
        starts = np.searchsorted(env, np.arange(e_total))
        return np.minimum.reduceat(values, starts)


def _slack(upper: np.ndarray) -> np.ndarray:
    """The threshold a lower bound must exceed to rule a block out: the upper bound plus more than
    float64 rounding of either side could explain."""
    return upper * (1.0 + _PRUNE_REL) + _PRUNE_ABS
