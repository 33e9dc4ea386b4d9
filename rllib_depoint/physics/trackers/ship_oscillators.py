"""The model-based limit of a ship scenario: a Kalman filter of the roll/pitch oscillator model.

Not a competitor (it is given what no tracker is told): ``physics.vehicle.ShipMotion`` makes each degree of
freedom (roll, pitch, yaw) a sum of ``components`` sinusoids with periods uniform within
+-``period_spread`` of the nominal; the de-pointing is ``attitude_matrix`` times the attitude, through the
tracking loop.  Here each degree of freedom is a comb of ``n_oscillators`` oscillators over that period
band (one at the nominal period for a regular sea), each a phasor z = x + j y rotating by omega dt per
step; a sinusoid's loop response in the steady state is Re(G z), G the loop's discrete error response at
omega, so the de-pointing of axis i is linear in the state:

    angle_i = sum over (degree of freedom f, oscillator k) of M[i, f] (Re G_k x_k - Im G_k y_k)

(the motion's own mixing into de-pointing: roll and pitch move both axes, one joint state).  Each
oscillator starts with variance A^2 / (2 components) per component (one of the sea's sinusoids).  The
oscillators are undamped by default (``coherence`` inf): a true period between two comb lines is a
combination of neighbouring lines over an episode, and on simulated irregular seas (3 components,
0.05 deg match noise, 20 episodes) undamped lines did best (RMSE 0.0170 deg; damped to a coherence time of
1000 / 200 / 2 over the comb's spacing in rad/s: 0.0177 / 0.0196 / 0.0379; the moment-matched
random-acceleration filter 0.037); a floor of 1e-10 of the prior under the process noise keeps the
covariance positive definite.  Angles in degrees.

The match's error per axis is independent with the given variance (the CRB, ``MatchTracker``); the
project's robust innovation gate (``kalman``) is kept, with the joint normalised innovation.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import cont2discrete, freqz
from scipy.stats import chi2

from ..vehicle import ShipMotion, attitude_matrix
from .base import GaussianTracker
from .kalman import GATE_PROBABILITY

#: oscillators per degree of freedom over an irregular sea's period band
N_OSCILLATORS = 13


def oscillator_model(ship: ShipMotion, n_oscillators: int = N_OSCILLATORS, coherence: float = math.inf):
    """(A, Q, P0, H) of the comb: state (n,), n = 2 x oscillators; H (d, n) maps it to the de-pointing."""
    dt = ship.step_s
    m = attitude_matrix(ship.los_azimuth_deg, ship.los_elevation_deg)
    if ship.dims == 1:
        m = m[ship.axis:ship.axis + 1]
    num, den = ship.loop._continuous()
    bl, al, _ = cont2discrete((num, den), dt, method="bilinear")
    dofs = [(ship.roll_amplitude_deg, ship.roll_period_s), (ship.pitch_amplitude_deg, ship.pitch_period_s),
            (ship.yaw_amplitude_deg, ship.yaw_period_s)]
    blocks_a, q_diag, p_diag, h_cols = [], [], [], []
    k = n_oscillators if ship.components > 1 else 1
    for f, (amp, period) in enumerate(dofs):
        if amp <= 0:
            continue
        spread = ship.period_spread if ship.components > 1 else 0.0
        periods = period * (1.0 + spread * np.linspace(-1.0, 1.0, k))
        omega = 2.0 * np.pi / periods
        spacing = (omega.max() - omega.min()) / max(k - 1, 1)
        rho = math.exp(-dt * spacing / coherence) if k > 1 and np.isfinite(coherence) else 1.0
        v0 = amp**2 / (2.0 * ship.components)
        _, g = freqz(np.ravel(bl), np.ravel(al), worN=omega * dt)
        for w, gk in zip(omega, g):
            c, s = math.cos(w * dt), math.sin(w * dt)
            blocks_a.append(rho * np.array([[c, -s], [s, c]]))
            q_diag += [v0 * (1.0 - rho**2)] * 2
            p_diag += [v0] * 2
            h_cols.append(np.stack([m[:, f] * gk.real, -m[:, f] * gk.imag], axis=1))  # (d, 2)
    n = 2 * len(blocks_a)
    a = np.zeros((n, n))
    for i, blk in enumerate(blocks_a):
        a[2 * i:2 * i + 2, 2 * i:2 * i + 2] = blk
    q = np.diag(np.maximum(q_diag, 1e-10 * np.max(p_diag)))
    return a, q, np.diag(p_diag), np.hstack(h_cols)


class ShipOscillatorTracker(GaussianTracker):
    """Kalman filter of the oscillator comb (module docstring) for E envs; estimates (E, d), degrees."""

    def __init__(self, ship: ShipMotion, num_envs: int = 1, n_oscillators: int = N_OSCILLATORS,
                 gate_probability: float | None = GATE_PROBABILITY, coherence: float = math.inf):
        self.ship = ship
        self.a, self.q, self.p0, self.h = oscillator_model(ship, n_oscillators, coherence)
        self.dims = self.h.shape[0]
        self.gate_nis = np.inf if gate_probability is None else float(chi2.ppf(gate_probability, self.dims))
        self.reset(num_envs)

    def reset(self, num_envs: int) -> None:
        e, n = int(num_envs), self.a.shape[0]
        self.prior_mean = np.zeros((e, n))
        self.prior_cov = np.broadcast_to(self.p0, (e, n, n)).copy()
        self.mean, self.cov = self.prior_mean.copy(), self.prior_cov.copy()
        self.in_gate = np.ones(e, dtype=bool)

    @property
    def num_envs(self) -> int:
        return self.mean.shape[0]

    def _angle(self, x):
        return x @ self.h.T

    def _angle_var(self, p):
        return np.einsum("in,enm,im->ei", self.h, p, self.h)

    @property
    def angle_deg(self) -> np.ndarray:
        return self._angle(self.mean)

    @property
    def angle_var_deg2(self) -> np.ndarray:
        return self._angle_var(self.cov)

    @property
    def prior_angle_deg(self) -> np.ndarray:
        return self._angle(self.prior_mean)

    @property
    def prior_angle_var_deg2(self) -> np.ndarray:
        return self._angle_var(self.prior_cov)

    def correct(self, match_deg, var_deg2) -> np.ndarray:
        """Take one step's match (E, d), degrees, variance (E, d) or scalar, deg^2 (inf: no information)."""
        z = np.asarray(match_deg, float).reshape(self.num_envs, self.dims)
        r = np.broadcast_to(np.asarray(var_deg2, float), z.shape)
        informative = np.isfinite(r)
        r = np.where(informative, r, 1e12)
        z = np.where(informative, z, self.prior_angle_deg)
        x, p, h = self.prior_mean, self.prior_cov, self.h
        ph = p @ h.T  # (E, n, d)
        s = h @ ph + r[:, :, None] * np.eye(self.dims)  # (E, d, d)
        nu = z - self._angle(x)
        s_inv = np.linalg.inv(s)
        nis = np.einsum("ei,eij,ej->e", nu, s_inv, nu)
        ok = nis <= self.gate_nis
        # outside the gate the innovation covariance is inflated until the match lies on the gate
        inflate = np.where(ok, 1.0, nis / self.gate_nis)
        s_inv = s_inv / inflate[:, None, None]
        gain = ph @ s_inv  # (E, n, d)
        self.mean = x + np.einsum("end,ed->en", gain, nu)
        cov = p - gain @ np.swapaxes(ph, -1, -2)  # P - K H P, K with the (inflated) innovation covariance
        self.cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
        self.in_gate = ok
        return ok

    def predict(self) -> None:
        self.prior_mean = self.mean @ self.a.T
        self.prior_cov = self.a @ self.cov @ self.a.T + self.q
