"""The model-based limit of a land-vehicle scenario: an IMM over the vehicle model's own modes.

Not a competitor (it is given what no tracker is told): the scenario's ``physics.vehicle.LandVehicleMotion``
written as a switching linear system and filtered with the IMM of ``imm.IMMTracker``.  Angles in degrees.

The chain of ``LandVehicleMotion.attitude_deg`` and ``TrackingLoop.residual`` is linear between two
inputs, the commanded yaw rate rc[t] (0 or +-``turn_rate_deg_s``, piecewise constant) and the suspension
kick k[t] (a Gaussian peak attitude at a bump's step, else 0):

    rc -> steering lag (1 - p) / (1 - p z^-1) -> x dt x M[axis, yaw]             = the yaw's increment
    k  -> suspension b(z) / a(z) -> (1 - z^-1) x the kick's share of the axis     = the bumps' increment
    increment of the disturbance -> the loop's error filter / (1 - z^-1)          = the de-pointing

(the loop's error filter has a zero at z = 1, so it acts on increments and the yaw's random walk drops
out).  The state is (angle, rc, the filters' states); a mode sets rc[t+1] (an affine term) and whether
the step's kick (process noise of the filters' states) is a bump (variance ``bump_amplitude_deg^2 (m_roll^2 + m_pitch^2) / 2``: the split angle is
uniform) or 0.  Modes: straight, and ``turn_stages`` stages of a left and of a right turn (an Erlang
approximation of the fixed ``turn_duration_s``: stage exits at rate stages / duration), times bump /
no bump (a bump in a step with probability ``bumps_per_s dt``, independent of the past).  Straight ->
turn at rate 1 / (60 / turns_per_min - turn_duration_s) (the exponential gap of the simulation), each
sign alike.  The one approximation beyond the Erlang stages is the kick's Gaussian amplitude per axis.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_discrete_lyapunov
from scipy.signal import BadCoefficients, cont2discrete, tf2ss

from ..vehicle import LandVehicleMotion, attitude_matrix
from .imm import IMMTracker, _moments
from .kalman import LinearKalmanTracker
from .models import LinearModel

#: Erlang stages per turn sign (more: closer to the fixed duration, more modes)
TURN_STAGES = 4


@dataclass(frozen=True)
class AffineModel(LinearModel):
    """``LinearModel`` with a constant input: s[t+1] = A s[t] + c + w."""

    c: np.ndarray | None = None


class AffineKalmanTracker(LinearKalmanTracker):
    """``LinearKalmanTracker`` of an ``AffineModel`` (the prediction adds the model's ``c``)."""

    def predict(self) -> None:
        super().predict()
        if getattr(self.model, "c", None) is not None:
            self.prior_mean = self.prior_mean + self.model.c


def _ss(b, a):
    """State space (A, B, C, D) of the SISO filter b(z^-1) / a(z^-1) (``lfilter``'s convention)."""
    b, a = np.atleast_1d(np.asarray(b, float)), np.atleast_1d(np.asarray(a, float))
    n = max(b.size, a.size)
    b, a = np.pad(b, (0, n - b.size)), np.pad(a, (0, n - a.size))
    if n == 1:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[b[0] / a[0]]])
    with warnings.catch_warnings():  # a leading zero of the numerator (no feedthrough) is exact here
        warnings.simplefilter("ignore", BadCoefficients)
        return tf2ss(b, a)


def _series(s1, s2):
    a1, b1, c1, d1 = s1
    a2, b2, c2, d2 = s2
    n1, n2 = a1.shape[0], a2.shape[0]
    a = np.block([[a1, np.zeros((n1, n2))], [b2 @ c1, a2]])
    return a, np.vstack([b1, b2 @ d1]), np.hstack([d2 @ c1, c2]), d2 @ d1


def _parallel_sum(s1, s2):
    """Two SISO systems, two inputs, their outputs summed."""
    a1, b1, c1, d1 = s1
    a2, b2, c2, d2 = s2
    n1, n2 = a1.shape[0], a2.shape[0]
    a = np.block([[a1, np.zeros((n1, n2))], [np.zeros((n2, n1)), a2]])
    b = np.block([[b1, np.zeros((n1, 1))], [np.zeros((n2, 1)), b2]])
    return a, b, np.hstack([c1, c2]), np.hstack([d1, d2])


def vehicle_chain(vehicle: LandVehicleMotion):
    """(A, B, C, D) of the de-pointing of the scenario's axis driven by (rc, k), and the kick variance
    (deg^2) of a bump on that axis."""
    if vehicle.dims != 1:
        raise ValueError("vehicle_imm models a 1D scenario (one axis); got dims "
                         f"{vehicle.dims}")
    dt = vehicle.step_s
    m = attitude_matrix(vehicle.los_azimuth_deg, vehicle.los_elevation_deg)[vehicle.axis]
    if vehicle.steering_time_s > 0:
        p = math.exp(-dt / vehicle.steering_time_s)
        turn = _ss([(1.0 - p) * dt * m[2]], [1.0, -p])
    else:
        turn = _ss([dt * m[2]], [1.0])
    b, a = vehicle._suspension()
    bump = _ss(np.convolve(b, [1.0, -1.0]), a)
    num, den = vehicle.loop._continuous()
    bl, al, _ = cont2discrete((num, den), dt, method="bilinear")
    bl, al = np.ravel(bl), np.ravel(al)
    # the loop's error filter over (1 - z^-1): the running sum of its numerator (exact: it sums to 0)
    loop = _ss(np.cumsum(bl)[:-1], al)
    chain = _series(_parallel_sum(turn, bump), loop)
    if abs(chain[3][0, 1]) > 0:
        raise ValueError("vehicle_imm assumes a kick moves the angle from the next step on")
    kick_var = vehicle.bump_amplitude_deg**2 * (m[0] ** 2 + m[1] ** 2) / 2.0
    return chain, kick_var


def _augmented(chain, rc_next: float, kick_var: float, rc_memory: float | None = None):
    """(A, c, Q) of the state s = (angle, rc, x): rc[t+1] = rc_next (+ ``rc_memory`` rc[t]); the kick of
    step t is the process noise of x[t+1] (so a bump's mode is seen by the very next match: the suspension
    has no feedthrough, a kick moves the angle from the next step on); the angle row is
    C x[t+1] + D rc[t+1] written in s[t]."""
    a_x, b_x, c_x, d_x = chain
    n = a_x.shape[0]
    k = 2 + n
    a = np.zeros((k, k))
    c = np.zeros(k)
    g = np.zeros(k)  # where the kick's noise enters
    rho = rc_memory or 0.0
    a[1, 1], c[1] = rho, rc_next
    a[2:, 1], a[2:, 2:] = b_x[:, 0], a_x
    g[2:] = b_x[:, 1]
    a[0] = c_x[0] @ a[2:]
    a[0, 1] += d_x[0, 0] * rho
    c[0] = d_x[0, 0] * rc_next
    g[0] = c_x[0] @ g[2:]
    return a, c, kick_var * np.outer(g, g)


def vehicle_modes(vehicle: LandVehicleMotion, turn_stages: int = TURN_STAGES, bump_modes: bool = True):
    """The IMM's models (``AffineModel``), its transition matrix and initial mode probabilities."""
    chain, kick_var = vehicle_chain(vehicle)
    dt, rate = vehicle.step_s, vehicle.turn_rate_deg_s
    turns = vehicle.turns_per_min > 0 and rate > 0
    levels = [0.0] + ([-rate] * turn_stages + [rate] * turn_stages if turns else [])
    nt = len(levels)
    t_turn = np.eye(nt)
    if turns:
        gap = max(60.0 / vehicle.turns_per_min - vehicle.turn_duration_s, 1e-3)
        start = 1.0 - math.exp(-dt / gap)
        leave = min(turn_stages * dt / vehicle.turn_duration_s, 1.0)  # Erlang stage exit per step
        t_turn[0, 0], t_turn[0, 1], t_turn[0, 1 + turn_stages] = 1 - start, start / 2, start / 2
        for sgn in range(2):
            for s in range(turn_stages):
                i = 1 + sgn * turn_stages + s
                nxt = 0 if s == turn_stages - 1 else i + 1
                t_turn[i, i], t_turn[i, nxt] = 1.0 - leave, leave
    q = 1.0 - math.exp(-vehicle.bumps_per_s * dt) if vehicle.bump_amplitude_deg > 0 else 0.0
    bumps = [(0.0, 1 - q), (kick_var, q)] if bump_modes and q > 0 else [(kick_var * q, 1.0)]
    t_bump = np.array([[w for _, w in bumps]] * len(bumps))
    transition = np.kron(t_turn, t_bump)
    # stationary mode probabilities: the initial ones (episodes start after a burn-in)
    vals, vecs = np.linalg.eig(transition.T)
    pi = np.abs(np.real(vecs[:, np.argmin(np.abs(vals - 1.0))]))
    pi /= pi.sum()
    p0 = _stationary_cov(chain, kick_var * q, rate**2 * pi_turning(pi, len(bumps)), vehicle)
    models = []
    for lvl in levels:
        for var, _ in bumps:
            a, c, qm = _augmented(chain, lvl, var)
            models.append(AffineModel("vehicle_mode", a, qm, p0, c))
    return models, transition, pi


def pi_turning(pi: np.ndarray, n_bump: int) -> float:
    return float(1.0 - pi[:n_bump].sum())


def _stationary_cov(chain, kick_var: float, rc_var: float, vehicle: LandVehicleMotion) -> np.ndarray:
    """The episode start's prior: the stationary covariance of the mode-averaged Gauss-Markov system
    (rc an AR(1) with the turn's duration and the turning share's variance)."""
    rho = math.exp(-vehicle.step_s / max(vehicle.turn_duration_s, 1e-3))
    a, _, q = _augmented(chain, 0.0, kick_var, rc_memory=rho)
    g = np.zeros(a.shape[0])
    g[1] = 1.0
    g[0] = chain[3][0, 0]
    q = q + rc_var * (1 - rho**2) * np.outer(g, g)
    p = solve_discrete_lyapunov(a, q)
    return 0.5 * (p + p.T) + 1e-12 * np.eye(a.shape[0])


class VehicleIMMTracker(IMMTracker):
    """IMM over the land vehicle's own modes (module docstring), for E envs of a 1D scenario.

    No innovation gate by default: the modes are the model of the large innovations (a gate inflates the
    wrong modes' likelihoods and blurs the mode decision; on simulated motion with 0.01 deg match noise
    it gave 0.024 deg against 0.009 deg without)."""

    def __init__(self, vehicle: LandVehicleMotion, num_envs: int = 1, turn_stages: int = TURN_STAGES,
                 bump_modes: bool = True, gate_probability: float | None = None):
        models, transition, pi = vehicle_modes(vehicle, turn_stages, bump_modes)
        self.vehicle = vehicle
        super().__init__(models, transition, 1, num_envs, pi, gate_probability)
        self.filters = [AffineKalmanTracker(m, 1, num_envs, gate_probability) for m in models]
        self.reset(num_envs)

    # The textbook IMM cycle (Blom & Bar-Shalom): the posteriors are mixed with the weights of the mode
    # that follows and then predicted with THAT mode's dynamics, so that a mode's likelihood is the match
    # under its own dynamics of the step (a bump's mode is seen by the next match).  ``IMMTracker`` mixes
    # the predictions instead, which ties a mode's prediction to the previous mode's dynamics: equivalent
    # for its process-noise levels with a sticky chain, blind to a bump that lasts one step.
    def correct(self, match_deg, var_deg2) -> np.ndarray:
        ok = np.stack([f.correct(match_deg, var_deg2) for f in self.filters], axis=1)
        logw = np.log(np.maximum(self._predicted, 1e-300)) + self._stack("log_likelihood")
        logw -= logw.max(axis=1, keepdims=True)
        post = np.exp(logw)
        self.mode_probabilities = post / post.sum(axis=1, keepdims=True)
        self.mean, self.cov = _moments(self.mode_probabilities, self._stack("mean"), self._stack("cov"))
        self.in_gate = ok.all(axis=1)
        return self.in_gate

    def predict(self) -> None:
        mu = self.mode_probabilities
        pred = mu @ self.transition
        if len(self.filters) > 1:
            w = mu[:, :, None] * self.transition[None] / np.maximum(pred, 1e-300)[:, None, :]  # (E, i, j)
            xs, ps = self._stack("mean"), self._stack("cov")
            for j, f in enumerate(self.filters):
                f.mean, f.cov = _moments(w[:, :, j], xs, ps)
        for f in self.filters:
            f.predict()
        self._predicted = pred
        # the posterior (``mean``, ``cov``) stays the one ``correct`` made; the prior is the predicted mixture
        self.prior_mean, self.prior_cov = _moments(pred, self._stack("prior_mean"), self._stack("prior_cov"))
