"""Linear motion models of one axis's de-pointing, for the trackers (angles in degrees, time in seconds).

A model is the discrete-time system s[t+1] = A s[t] + w[t], w ~ N(0, Q), with the measured angle the
state's first component (H = (1, 0, ...)), and the prior N(0, P0) of the state at the first match.  Every
axis uses the same model (the de-pointing motion is independent per axis).

* ``random_acceleration``: the scenario's own motion model (``motion.DepointingMotion``: a damped
  oscillator driven by white acceleration), optionally with its process noise scaled;
* ``constant_velocity``: a free rate driven by continuous white acceleration of spectral density q
  (Q the exact integral, no restoring term: the model a tracking engineer starts from);
* ``singer``: angle, rate and a Gauss-Markov acceleration with time constant tau and RMS sigma
  (Singer 1970), discretised exactly (Van Loan); tau -> infinity gives the constant-acceleration model.

Each model starts from the scenario's stationary angle/rate covariance (where episodes start), so only
the dynamics differ between them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from ..motion import DepointingMotion


@dataclass(frozen=True)
class LinearModel:
    """One axis's linear-Gaussian motion: transition ``a`` (k, k), process noise ``q`` (k, k), the state's
    prior covariance ``p0`` (k, k); the first state component is the angle in degrees."""

    name: str
    a: np.ndarray
    q: np.ndarray
    p0: np.ndarray

    @property
    def state_dim(self) -> int:
        return self.a.shape[0]


def random_acceleration(motion: DepointingMotion, q_scale: float = 1.0) -> LinearModel:
    """The scenario's random-acceleration model, its process noise times ``q_scale`` (1: the exact model,
    what ``DepointingKalmanFilter`` uses)."""
    q = motion.process_noise_cov if q_scale == 1.0 else motion.process_noise_cov * float(q_scale)
    return LinearModel("random_acceleration", motion.transition_matrix, q, motion.stationary_cov)


def constant_velocity(motion: DepointingMotion, q_deg2_s3: float) -> LinearModel:
    """Constant velocity with white acceleration of spectral density ``q_deg2_s3`` (deg^2 / s^3)."""
    dt = motion.step_s
    a = np.array([[1.0, dt], [0.0, 1.0]])
    q = q_deg2_s3 * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
    return LinearModel("constant_velocity", a, q, motion.stationary_cov)


def singer_discrete(step_s: float, tau_s: float, sigma_deg_s2: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation (A, Q) of the Singer model x' = v, v' = a, a' = -a / tau + w with
    E[w w] = 2 sigma^2 / tau (so the acceleration's stationary RMS is sigma), by Van Loan's matrix
    exponential; ``tau_s = inf`` gives the constant-acceleration model with no noise."""
    alpha = 0.0 if np.isinf(tau_s) else 1.0 / float(tau_s)
    f = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -alpha]])
    qc = np.zeros((3, 3))
    qc[2, 2] = 2.0 * sigma_deg_s2**2 * alpha
    m = np.zeros((6, 6))
    m[:3, :3], m[:3, 3:], m[3:, 3:] = -f, qc, f.T
    e = expm(m * step_s)
    a = e[3:, 3:].T
    q = a @ e[:3, 3:]
    return a, 0.5 * (q + q.T)


def singer(motion: DepointingMotion, tau_s: float, sigma_deg_s2: float) -> LinearModel:
    """Singer model: Gauss-Markov acceleration, time constant ``tau_s``, stationary RMS ``sigma_deg_s2``."""
    a, q = singer_discrete(motion.step_s, tau_s, sigma_deg_s2)
    p0 = np.zeros((3, 3))
    p0[:2, :2] = motion.stationary_cov
    p0[2, 2] = sigma_deg_s2**2
    return LinearModel("singer", a, q, p0)
