"""Kalman tracker of the de-pointing: the classical optimum for this motion and measurement model.

The de-pointing motion (``motion.DepointingMotion``) is a linear discrete-time system per axis, state
s = (angle_deg, rate_deg_s), s[t+1] = A s[t] + b w[t]; so a Kalman filter with A and Q = b b^T is its exact
discretisation.  The measurement is one step's pattern match, z = angle + e, with Var(e) per axis from the
Cramer-Rao bound at the current formation plus the matcher's grid quantisation (``match_variance_deg2``).
Axes are filtered independently (the motion is independent per axis and the variance is taken per axis),
so every covariance is 2x2 per (env, axis) and the algebra is written in closed form over arrays
(E, d, ...): no loop over environments.

Robust gate: where the normalised innovation squared of an env, NIS = sum over axes of nu^2 / S, exceeds
the chi-square quantile ``gate_probability`` with d degrees of freedom, the match is down-weighted: its
innovation variance is inflated to S * NIS / threshold (R_eff = f S - H P H^T, the same f on every axis),
so that it lies exactly on the gate.  The update then moves the estimate by P_00 * threshold / nu, which
falls the farther out the match lies: a sidelobe match 2 deg off at the dish's CRB moves it by ~0.004 deg.
Rejecting such matches outright was tried first and loses lock even on linear-Gaussian data: once a tail
error has put the rate estimate off, the prediction walks away faster than the growing prediction
variance widens the gate, and every later match is rejected (1 env in 200 over 2500 synthetic steps); the
inflated update keeps pulling it back.  The probability, 0.999, is fixed a priori (one Gaussian match in
1000 is down-weighted, which costs nothing visible, while a sidelobe match is tens of sigma out); it is not
tuned on any episodes.

``riccati_floor_deg`` is the steady-state RMS error of the filtered estimate (the algebraic Riccati
solution): the floor no tracker with this motion model can beat for a given measurement variance.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.stats import chi2

from .crb import crb_axis_variance_deg2
from .estimator import PatternMatcher
from .measurement import ProbeNoise
from .motion import DepointingMotion
from .patterns import Pattern

#: chi-square probability of the innovation gate, fixed a priori (see the module docstring)
GATE_PROBABILITY = 0.999


class DepointingKalmanFilter:
    """Kalman filter of (angle_deg, rate_deg_s) per axis for E envs; angles in degrees throughout.

    State after ``update``: the posterior (``angle_deg``, ``rate_deg_s``, ``cov``) given the matches so far,
    and the prediction for the next step's match (``prior_angle_deg``, ``prior_cov``).  Before any update the
    prediction is the motion's stationary distribution (mean 0), which is where episodes start.
    """

    def __init__(self, motion: DepointingMotion, num_envs: int = 1, gate_probability: float | None = GATE_PROBABILITY):
        self.dims = motion.dims
        self.a = motion.transition_matrix
        self.q = motion.process_noise_cov
        self.stationary_cov = motion.stationary_cov
        # None: no gate (every match at full weight)
        self.gate_nis = np.inf if gate_probability is None else float(chi2.ppf(gate_probability, self.dims))
        self.reset(num_envs)

    def reset(self, num_envs: int) -> None:
        """Forget all matches: the prediction is the stationary prior of the motion."""
        e, d = int(num_envs), self.dims
        self.prior_mean = np.zeros((e, d, 2))
        self.prior_cov = np.broadcast_to(self.stationary_cov, (e, d, 2, 2)).copy()
        self.mean, self.cov = self.prior_mean.copy(), self.prior_cov.copy()
        #: per env: whether the latest match lay inside the gate (taken at full weight), and its NIS
        self.in_gate = np.ones(e, dtype=bool)
        self.nis = np.zeros(e)
        #: per env: matches down-weighted by the gate since reset
        self.outliers = np.zeros(e, dtype=np.int64)

    @property
    def num_envs(self) -> int:
        return self.mean.shape[0]

    @property
    def angle_deg(self) -> np.ndarray:
        """Filtered de-pointing (E, d), degrees: the estimate given every match up to this step."""
        return self.mean[..., 0]

    @property
    def rate_deg_s(self) -> np.ndarray:
        """Filtered de-pointing rate (E, d), degrees per second."""
        return self.mean[..., 1]

    @property
    def angle_var_deg2(self) -> np.ndarray:
        """Posterior variance (E, d) of the filtered angle, deg^2."""
        return self.cov[..., 0, 0]

    @property
    def prior_angle_deg(self) -> np.ndarray:
        """Predicted de-pointing (E, d), degrees, for the next match (before it is seen)."""
        return self.prior_mean[..., 0]

    @property
    def prior_angle_var_deg2(self) -> np.ndarray:
        return self.prior_cov[..., 0, 0]

    def update(self, match_deg, var_deg2) -> np.ndarray:
        """Take one step's match (E, d), degrees, with its variance (E, d) or scalar, deg^2 (inf: no
        information); then predict the next step.  Returns per env (E,) bool whether the match lay inside
        the gate (False: down-weighted as an outlier)."""
        z = np.asarray(match_deg, float).reshape(self.num_envs, self.dims)
        r = np.broadcast_to(np.asarray(var_deg2, float), z.shape)
        x, p = self.prior_mean, self.prior_cov
        s = p[..., 0, 0] + r  # innovation variance per (env, axis); H = (1, 0)
        nu = z - x[..., 0]
        informative = np.isfinite(s)
        s_ok = np.where(informative, s, 1.0)
        nis = np.where(informative, nu * nu / s_ok, 0.0).sum(axis=-1)
        ok = nis <= self.gate_nis
        # outside the gate the innovation variance is inflated until the match lies on the gate
        s_eff = s_ok * np.where(ok, 1.0, nis / self.gate_nis)[:, None]
        gain = np.where(informative[..., None], p[..., :, 0] / s_eff[..., None], 0.0)  # K = P H^T / S, (E, d, 2)
        mean = x + gain * nu[..., None]
        cov = p - gain[..., :, None] * p[..., None, 0, :]  # P - K H P
        cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))  # keep it exactly symmetric over long runs
        self.mean, self.cov, self.in_gate, self.nis = mean, cov, ok, nis
        self.outliers += ~ok
        self.prior_mean = mean @ self.a.T
        self.prior_cov = self.a @ cov @ self.a.T + self.q
        return ok

    def filter_sequence(self, matches_deg, var_deg2: np.ndarray | Callable[[int, np.ndarray], np.ndarray]) -> np.ndarray:
        """Filter a recorded sequence from the stationary prior: matches (T, E, d), degrees; variances
        (T, E, d) deg^2, or a function ``(t, predicted angle (E, d)) -> (E, d)`` evaluated before each
        update (e.g. the CRB at the predicted de-pointing).  Returns the filtered angles (T, E, d)."""
        matches_deg = np.asarray(matches_deg, float)
        self.reset(matches_deg.shape[1])
        out = np.empty_like(matches_deg)
        for t in range(matches_deg.shape[0]):  # a loop over time: each step needs the previous one
            var = var_deg2(t, self.prior_angle_deg) if callable(var_deg2) else var_deg2[t]
            self.update(matches_deg[t], var)
            out[t] = self.angle_deg
        return out


def match_variance_deg2(pattern: Pattern, noise: ProbeNoise, matcher: PatternMatcher, positions_deg,
                        depointing_deg) -> np.ndarray:
    """Variance (..., d), deg^2, of one step's pattern match per axis: the CRB at the formation
    (..., N, d) and de-pointing (..., d), capped at the search half-width squared where the geometry is
    singular (the matcher cannot err by more than its window), plus the grid's quantisation step^2 / 12
    where the match is a grid point (at these noise levels the rounding error is close to uniform; a
    sub-grid refined match, ``matcher.refine``, has none to speak of)."""
    crb = crb_axis_variance_deg2(pattern, noise, positions_deg, depointing_deg, matcher.known_offset,
                                 max_var_deg2=matcher.search_halfwidth_deg**2)
    return crb if matcher.refine else crb + pattern.candidate_step_deg**2 / 12.0


def riccati_floor_deg(motion: DepointingMotion, measurement_var_deg2, dims: int | None = None) -> float:
    """Steady-state RMS error (degrees, Euclidean over axes) of the Kalman-filtered de-pointing with this
    motion model and a per-step measurement variance (deg^2, scalar or one per axis; e.g. the one-step
    CRB): the a-posteriori angle variance of the discrete algebraic Riccati solution, summed over axes.

    Limits: variance 0 gives 0; an infinite variance gives the motion's stationary RMS (sqrt(dims) *
    rms_deg).
    """
    d = motion.dims if dims is None else int(dims)
    var = np.broadcast_to(np.asarray(measurement_var_deg2, float), (d,))
    a, q = motion.transition_matrix, motion.process_noise_cov
    h = np.array([[1.0], [0.0]])
    total = 0.0
    for r in var:  # at most 2 axes
        if r <= 0:
            continue  # a perfect measurement: no error
        if not np.isfinite(r):
            total += motion.stationary_cov[0, 0]
            continue
        # the filter's Riccati equation is the control one for (A^T, H^T): P is the a-priori covariance
        p = solve_discrete_are(a.T, h, q, np.array([[r]]))
        total += p[0, 0] * r / (p[0, 0] + r)  # a-posteriori angle variance
    return float(np.sqrt(total))
