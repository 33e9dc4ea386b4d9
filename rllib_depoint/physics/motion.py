"""De-pointing motion of the AUT beam: a random angular acceleration added each step (paper IV-B).

Each axis is a damped oscillator driven by white angular acceleration, integrated with semi-implicit
Euler (stable for omega dt < 2):

    v[t+1] = v[t] + dt (-omega^2 x[t] - 2 zeta omega v[t]) + sigma_a sqrt(dt) w[t],   w ~ N(0, 1)
    x[t+1] = x[t] + dt v[t+1]

sigma_a is chosen so that the *stationary* RMS de-pointing equals ``rms_deg`` (from the discrete Lyapunov
equation), and episodes start from the stationary distribution, so the statistics do not drift over an
episode.  A pure random walk in angle would leave the test area; the restoring term models the COTM
tracking loop pulling the beam back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cholesky, solve_discrete_lyapunov


@dataclass
class DepointingMotion:
    """Second-order de-pointing process; angles in degrees, rates in degrees per second."""

    dims: int = 1
    step_s: float = 0.1
    natural_freq_hz: float = 0.05
    damping: float = 0.5
    rms_deg: float = 0.3
    _a: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        w = 2.0 * np.pi * self.natural_freq_hz
        dt = self.step_s
        if not 0 < w * dt < 2:
            raise ValueError("natural_freq_hz * step_s must lie in (0, 1/pi) for a stable discretisation")
        # state (x, v): the velocity update is applied first, then the position uses the new velocity
        av = np.array([[-dt * w * w, 1.0 - 2.0 * self.damping * w * dt]])
        self._a = np.vstack([np.array([[1.0, 0.0]]) + dt * av, av])
        b = np.array([dt * np.sqrt(dt), np.sqrt(dt)])
        p_unit = solve_discrete_lyapunov(self._a, np.outer(b, b))
        self.accel_sigma_deg_s2 = self.rms_deg / np.sqrt(p_unit[0, 0]) if self.rms_deg > 0 else 0.0
        self._b = b * self.accel_sigma_deg_s2
        cov = p_unit * self.accel_sigma_deg_s2**2
        self._chol = cholesky(cov + 1e-18 * np.eye(2), lower=True) if self.rms_deg > 0 else np.zeros((2, 2))

    @property
    def transition_matrix(self) -> np.ndarray:
        """A (2, 2): one step maps the state (angle_deg, rate_deg_s) of an axis to ``A @ state + noise``.
        The semi-implicit Euler update is itself a linear discrete-time system, so A is its exact
        discretisation (what a Kalman filter with this motion model uses)."""
        return self._a.copy()

    @property
    def process_noise_cov(self) -> np.ndarray:
        """Q (2, 2) in (deg, deg/s)^2: covariance of the per-step noise ``b w`` on (angle, rate); rank one,
        since a single acceleration drives both components."""
        return np.outer(self._b, self._b)

    @property
    def stationary_cov(self) -> np.ndarray:
        """P (2, 2) in (deg, deg/s)^2: the stationary covariance of (angle, rate) per axis, the solution of
        P = A P A^T + Q (P[0, 0] = rms_deg^2); episodes start from N(0, P)."""
        return self._chol @ self._chol.T

    @property
    def rms_rate_deg_s(self) -> float:
        return float(self._chol[1, 1] ** 2 + self._chol[1, 0] ** 2) ** 0.5

    def initial_state(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Stationary samples, shape ``(n, dims, 2)``: (angle_deg, rate_deg_s) per axis."""
        return self.initial_state_from_normals(rng.standard_normal((n, self.dims, 2)))

    def initial_state_from_normals(self, z: np.ndarray) -> np.ndarray:
        """Stationary samples from standard normals ``z`` (n, dims, 2)."""
        return np.asarray(z, float) @ self._chol.T

    def step(self, state: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Advance ``state`` (n, dims, 2) by one step."""
        return self.step_with_normals(state, rng.standard_normal(state.shape[:-1]))

    def step_with_normals(self, state: np.ndarray, w: np.ndarray) -> np.ndarray:
        """Advance ``state`` (n, dims, 2) by one step with the standard normal innovations ``w`` (n, dims)."""
        return state @ self._a.T + np.asarray(w, float)[..., None] * self._b
