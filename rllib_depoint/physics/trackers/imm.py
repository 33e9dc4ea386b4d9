"""Interacting multiple model (IMM) filter over linear models of the same state size (Blom & Bar-Shalom).

M Kalman filters (``LinearKalmanTracker``) run side by side; a Markov chain with transition matrix
``transition[i, j] = P(mode j at t+1 | mode i at t)`` switches between them.  Each step: the mode
probabilities are propagated and the filters' estimates mixed (each filter restarts from the mixture of
all of them, weighted by how likely each mode was to lead to its own), every filter takes the match, and
the mode probabilities are reweighted by each filter's innovation likelihood.  The estimate is the
moment-matched mixture.  The mode is one per env (shared by the axes: the vehicle switches, not an axis).

With one mode it is that mode's Kalman filter exactly (the mixing is the identity).
"""

from __future__ import annotations

import numpy as np

from .base import GaussianTracker
from .kalman import GATE_PROBABILITY, LinearKalmanTracker
from .models import LinearModel


def switching_matrix(n_modes: int, stay_probability: float) -> np.ndarray:
    """Transition matrix staying in a mode with ``stay_probability``, switching to each other mode alike."""
    if n_modes == 1:
        return np.ones((1, 1))
    off = (1.0 - stay_probability) / (n_modes - 1)
    return np.full((n_modes, n_modes), off) + np.eye(n_modes) * (stay_probability - off)


class IMMTracker(GaussianTracker):
    """IMM over ``models`` (all with the same state size) for E envs and d axes; angles in degrees."""

    def __init__(self, models: list[LinearModel], transition: np.ndarray, dims: int, num_envs: int = 1,
                 initial_probabilities=None, gate_probability: float | None = GATE_PROBABILITY):
        sizes = {m.state_dim for m in models}
        if len(sizes) != 1:
            raise ValueError(f"IMM models must share the state size, got {sorted(sizes)}")
        self.transition = np.asarray(transition, float)
        m = len(models)
        if self.transition.shape != (m, m) or not np.allclose(self.transition.sum(axis=1), 1.0):
            raise ValueError(f"transition must be ({m}, {m}) with rows summing to 1")
        self.filters = [LinearKalmanTracker(mo, dims, num_envs, gate_probability) for mo in models]
        self.dims = int(dims)
        self._p_init = (np.full(m, 1.0 / m) if initial_probabilities is None
                        else np.asarray(initial_probabilities, float))
        self.reset(num_envs)

    def reset(self, num_envs: int) -> None:
        for f in self.filters:
            f.reset(num_envs)
        #: mode probabilities (E, M) after the latest match, and predicted for the next one
        self.mode_probabilities = np.broadcast_to(self._p_init, (int(num_envs), len(self.filters))).copy()
        self._predicted = self.mode_probabilities.copy()
        self._combine()

    @property
    def num_envs(self) -> int:
        return self.mode_probabilities.shape[0]

    def _stack(self, attr: str) -> np.ndarray:
        return np.stack([getattr(f, attr) for f in self.filters], axis=1)  # (E, M, ...)

    def _combine(self) -> None:
        """The mixture's mean and covariance (posterior with the mode probabilities, prior with the
        predicted ones)."""
        self.mean, self.cov = _moments(self.mode_probabilities, self._stack("mean"), self._stack("cov"))
        self.prior_mean, self.prior_cov = _moments(self._predicted, self._stack("prior_mean"),
                                                   self._stack("prior_cov"))

    def correct(self, match_deg, var_deg2) -> np.ndarray:
        """Take one step's match (E, d), degrees, with its variance, deg^2: mix, filter, reweight."""
        if len(self.filters) > 1:  # mixing: each filter restarts from the mixture that leads to its mode
            mu = self.mode_probabilities
            pred = mu @ self.transition  # (E, M): the mode at this step
            w = mu[:, :, None] * self.transition[None] / np.maximum(pred, 1e-300)[:, None, :]  # (E, i, j)
            xs, ps = self._stack("prior_mean"), self._stack("prior_cov")
            for j, f in enumerate(self.filters):
                f.prior_mean, f.prior_cov = _moments(w[:, :, j], xs, ps)
        else:
            pred = self.mode_probabilities
        ok = np.stack([f.correct(match_deg, var_deg2) for f in self.filters], axis=1)
        ll = self._stack("log_likelihood")  # (E, M)
        logw = np.log(np.maximum(pred, 1e-300)) + ll
        logw -= logw.max(axis=1, keepdims=True)  # scaled so that the likeliest mode's weight is 1
        post = np.exp(logw)
        self.mode_probabilities = post / post.sum(axis=1, keepdims=True)
        self.in_gate = ok.all(axis=1)
        return self.in_gate

    def predict(self) -> None:
        for f in self.filters:
            f.predict()
        self._predicted = self.mode_probabilities @ self.transition
        self._combine()


def _moments(weights: np.ndarray, means: np.ndarray, covs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (E, d, k) and covariance (E, d, k, k) of a Gaussian mixture with weights (E, M) over the
    components' means (E, M, d, k) and covariances (E, M, d, k, k)."""
    w = weights[:, :, None, None]
    mean = (w * means).sum(axis=1)
    diff = means - mean[:, None]
    cov = (w[..., None] * (covs + diff[..., :, None] * diff[..., None, :])).sum(axis=1)
    return mean, cov
