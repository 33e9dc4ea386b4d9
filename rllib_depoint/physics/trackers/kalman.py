"""Batched linear Kalman filter of the de-pointing per axis, with the project's robust innovation gate.

State per (env, axis): the model's k components (angle first), so every covariance is (E, d, k, k) and the
algebra is closed-form over arrays: no loop over environments.  The measurement is one step's match of the
angle, z = angle + e, Var(e) given per (env, axis) in deg^2 (inf: no information).

Robust gate (``physics.kalman``'s docstring says why): where the normalised innovation squared of an env,
summed over axes, exceeds the chi-square quantile of ``gate_probability`` with d degrees of freedom, the
innovation variance is inflated until the match lies on the gate.

One step is ``update`` (take the match: the posterior) then ``predict`` (the next step's prior); ``step``
does both, which is what every caller of ``DepointingKalmanFilter.update`` gets.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import chi2

from .base import GaussianTracker
from .models import LinearModel

#: chi-square probability of the innovation gate, fixed a priori (``physics.kalman``)
GATE_PROBABILITY = 0.999


class LinearKalmanTracker(GaussianTracker):
    """Kalman filter of one linear model for E envs and d axes; angles in degrees throughout.

    Before any match the prior is the model's ``p0`` with mean 0 (where episodes start)."""

    def __init__(self, model: LinearModel, dims: int, num_envs: int = 1,
                 gate_probability: float | None = GATE_PROBABILITY):
        self.model = model
        self.dims = int(dims)
        self.a, self.q, self.stationary_cov = model.a, model.q, model.p0
        # None: no gate (every match at full weight)
        self.gate_nis = np.inf if gate_probability is None else float(chi2.ppf(gate_probability, self.dims))
        self.reset(num_envs)

    def reset(self, num_envs: int) -> None:
        """Forget all matches: the prediction is the model's prior."""
        e, d, k = int(num_envs), self.dims, self.model.state_dim
        self.prior_mean = np.zeros((e, d, k))
        self.prior_cov = np.broadcast_to(self.stationary_cov, (e, d, k, k)).copy()
        self.mean, self.cov = self.prior_mean.copy(), self.prior_cov.copy()
        #: per env: whether the latest match lay inside the gate (taken at full weight), and its NIS
        self.in_gate = np.ones(e, dtype=bool)
        self.nis = np.zeros(e)
        #: per env: matches down-weighted by the gate since reset
        self.outliers = np.zeros(e, dtype=np.int64)
        #: per env: log-likelihood of the latest match under the prediction (the IMM's mode weight)
        self.log_likelihood = np.zeros(e)

    @property
    def num_envs(self) -> int:
        return self.mean.shape[0]

    @property
    def rate_deg_s(self) -> np.ndarray:
        """Filtered de-pointing rate (E, d), degrees per second."""
        return self.mean[..., 1]

    def correct(self, match_deg, var_deg2) -> np.ndarray:
        """Take one step's match (E, d), degrees, variance (E, d) or scalar, deg^2, into the prior: the
        posterior (``mean``, ``cov``).  Returns per env whether the match lay inside the gate."""
        z = np.asarray(match_deg, float).reshape(self.num_envs, self.dims)
        r = np.broadcast_to(np.asarray(var_deg2, float), z.shape)
        x, p = self.prior_mean, self.prior_cov
        s = p[..., 0, 0] + r  # innovation variance per (env, axis); H = (1, 0, ...)
        nu = z - x[..., 0]
        informative = np.isfinite(s)
        s_ok = np.where(informative, s, 1.0)
        nis = np.where(informative, nu * nu / s_ok, 0.0).sum(axis=-1)
        ok = nis <= self.gate_nis
        # outside the gate the innovation variance is inflated until the match lies on the gate
        s_eff = s_ok * np.where(ok, 1.0, nis / self.gate_nis)[:, None]
        gain = np.where(informative[..., None], p[..., :, 0] / s_eff[..., None], 0.0)  # K = P H^T / S
        mean = x + gain * nu[..., None]
        cov = p - gain[..., :, None] * p[..., None, 0, :]  # P - K H P
        cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))  # keep it exactly symmetric over long runs
        self.mean, self.cov, self.in_gate, self.nis = mean, cov, ok, nis
        self.outliers += ~ok
        # Gaussian log-likelihood of the innovation with the (gate-inflated) variance
        self.log_likelihood = np.where(informative, -0.5 * (nu * nu / s_eff + np.log(2 * np.pi * s_eff)),
                                       0.0).sum(axis=-1)
        return ok

    def predict(self) -> None:
        """The next step's prior from the posterior."""
        self.prior_mean = self.mean @ self.a.T
        self.prior_cov = self.a @ self.cov @ self.a.T + self.q
