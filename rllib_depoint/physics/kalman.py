"""Kalman tracker of the de-pointing: the classical optimum for this motion and measurement model.

(The filter's algebra is ``trackers.kalman.LinearKalmanTracker``, shared with the other trackers of
``physics.trackers``; this module keeps the scenario's exact model, the match variance and the floor.)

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

from .motion import DepointingMotion
from .trackers.kalman import GATE_PROBABILITY, LinearKalmanTracker
from .trackers.match import match_variance_deg2
from .trackers.models import random_acceleration

__all__ = ["GATE_PROBABILITY", "DepointingKalmanFilter", "match_variance_deg2", "riccati_floor_deg"]


class DepointingKalmanFilter(LinearKalmanTracker):
    """Kalman filter of (angle_deg, rate_deg_s) per axis for E envs with the scenario's exact
    random-acceleration model (``trackers.LinearKalmanTracker`` of ``trackers.models.random_acceleration``).

    State after ``update``: the posterior (``angle_deg``, ``rate_deg_s``, ``cov``) given the matches so far,
    and the prediction for the next step's match (``prior_angle_deg``, ``prior_cov``).  Before any update the
    prediction is the motion's stationary distribution (mean 0), which is where episodes start.
    """

    def __init__(self, motion: DepointingMotion, num_envs: int = 1, gate_probability: float | None = GATE_PROBABILITY):
        super().__init__(random_acceleration(motion), motion.dims, num_envs, gate_probability)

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
