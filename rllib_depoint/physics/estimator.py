"""Pattern-matching de-pointing estimator (paper IV-A), batched over environments.

Given the UAVs' positions and their measured powers, the measured de-pointing is the candidate beam
direction whose reference pattern best matches the measurements in the least-squares sense with an
unknown common gain offset c (the AUT's absolute EIRP and the link budget are not known):

    cost(delta) = min_c sum_n (m_n - R(x_n; delta) - c)^2 = sum_n (r_n - mean(r))^2,   r_n = m_n - R(x_n; delta)

Candidates lie on the reference grid (0.05 deg; the ULA library every 0.01 deg) inside a window around a
prior (the previous estimate or the formation centre).  The window keeps the search on the main lobe:
with few sensors a sidelobe can match as well as the main beam.  One numpy expression evaluates every
(env, candidate, sensor) triple; there is no Python loop over environments or grid points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .patterns import Pattern


@dataclass
class PatternMatcher:
    """Least-squares pattern matcher over a windowed candidate grid.

    pattern: the AUT pattern whose ``reference_db`` is matched.
    search_halfwidth_deg: half-width of the candidate window around the prior, per axis (degrees).
    search_range_deg: candidates are kept inside [-range, range] per axis (the reference library extent).
    refine: parabolic sub-grid refinement of the best candidate (per axis).
    known_offset: the reference level is calibrated (c = 0 is known): the cost is sum_n r_n^2, so N
        sensors determine up to N unknowns instead of N - 1.
    """

    pattern: Pattern
    search_halfwidth_deg: float = 1.5
    search_range_deg: float = 5.0
    refine: bool = False
    known_offset: bool = False
    _offsets: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        step = self.pattern.candidate_step_deg
        k = int(round(self.search_halfwidth_deg / step))
        axis = np.arange(-k, k + 1) * step
        self._axis_len = axis.size
        mesh = np.meshgrid(*([axis] * self.pattern.dims), indexing="ij")
        self._offsets = np.stack([m.ravel() for m in mesh], axis=-1)  # (G, d)

    @property
    def n_candidates(self) -> int:
        return self._offsets.shape[0]

    def candidates(self, prior_deg: np.ndarray) -> np.ndarray:
        """Candidate de-pointings (E, G, d) on the grid around ``prior_deg`` (E, d)."""
        step = self.pattern.candidate_step_deg
        centre = np.rint(np.asarray(prior_deg, float) / step) * step
        limit = np.floor(self.search_range_deg / step) * step
        centre = np.clip(centre, -limit, limit)
        return np.clip(centre[:, None, :] + self._offsets[None], -limit, limit)

    def costs(self, positions_deg, measured_db, candidates_deg) -> np.ndarray:
        """Least-squares cost (E, G) of each candidate; positions (E, N, d), measured (E, N)."""
        # (E, N, G) layout: the reductions over the few sensors run vectorised along the many candidates
        ref = self.pattern.reference_db(positions_deg[:, :, None, :], candidates_deg[:, None, :, :])
        resid = measured_db[:, :, None] - ref
        if not self.known_offset:
            resid -= resid.mean(axis=1, keepdims=True)
        return np.einsum("eng,eng->eg", resid, resid)

    def estimate(self, positions_deg, measured_db, prior_deg) -> np.ndarray:
        """Best-matching de-pointing (E, d) in degrees."""
        positions_deg = np.asarray(positions_deg, float)
        measured_db = np.asarray(measured_db, float)
        cand = self.candidates(prior_deg)
        cost = self.costs(positions_deg, measured_db, cand)
        best = np.argmin(cost, axis=1)
        rows = np.arange(cand.shape[0])
        est = cand[rows, best]
        if self.refine:
            est = est + self._parabolic_offset(cost, best)
        return est

    def _parabolic_offset(self, cost: np.ndarray, best: np.ndarray) -> np.ndarray:
        """Per-axis vertex of the parabola through the best candidate and its grid neighbours."""
        e = cost.shape[0]
        shape = (e,) + (self._axis_len,) * self.pattern.dims
        grid = cost.reshape(shape)
        idx = np.unravel_index(best, shape[1:])
        step = self.pattern.candidate_step_deg
        out = np.zeros((e, self.pattern.dims))
        rows = np.arange(e)
        for axis in range(self.pattern.dims):  # at most 2 axes: not a loop over data
            i = idx[axis]
            interior = (i > 0) & (i < self._axis_len - 1)
            lo = [np.clip(j - (a == axis), 0, self._axis_len - 1) for a, j in enumerate(idx)]
            hi = [np.clip(j + (a == axis), 0, self._axis_len - 1) for a, j in enumerate(idx)]
            out[:, axis] = parabolic_vertex_deg(grid[(rows, *idx)], grid[(rows, *lo)], grid[(rows, *hi)],
                                                interior, step)
        return out


def parabolic_vertex_deg(c0, c_minus, c_plus, interior, step_deg: float) -> np.ndarray:
    """Offset (degrees, within half a grid step) of the vertex of the parabola through the costs of the
    best candidate and its two neighbours along one axis; 0 at the window's edge or where the costs are
    not convex there."""
    denom = c_minus - 2.0 * c0 + c_plus
    ok = interior & (denom > 1e-12)
    delta = np.where(ok, 0.5 * (c_minus - c_plus) / np.where(ok, denom, 1.0), 0.0)
    return np.clip(delta, -0.5, 0.5) * step_deg


def exhaustive_match(matcher: PatternMatcher, positions_deg, measured_db, prior_deg) -> np.ndarray:
    """Reference implementation for tests and benchmarks: one environment, one candidate at a time.

    Deliberately straightforward (Python loops), so that the batched ``PatternMatcher.estimate`` can be
    checked to return exactly the same grid point.
    """
    positions_deg = np.asarray(positions_deg, float)
    measured_db = np.asarray(measured_db, float)
    cands = matcher.candidates(np.asarray(prior_deg, float)[None])[0]
    best_cost, best = np.inf, None
    for cand in cands:
        ref = matcher.pattern.reference_db(positions_deg, np.broadcast_to(cand, positions_deg.shape))
        resid = measured_db - ref
        if not matcher.known_offset:
            resid = resid - resid.mean()
        cost = float(np.dot(resid, resid))
        if cost < best_cost:
            best_cost, best = cost, cand
    return np.array(best)
