"""Bayes (particle) filter of the de-pointing on the raw probe powers, vectorised over envs x particles.

State per particle: (angle_deg, rate_deg_s, ...) per axis of a linear motion model (``models``), the axes
jointly (in 2D the powers depend on both axes at once).  The per-step match throws information away where
a step's powers do not fix the de-pointing (2 probes, 2 axes, an unknown received level); the filter
instead weighs each hypothesis by the likelihood of the powers themselves and lets the motion carry it.

Likelihood of one step's powers m_n (dB) at probes x_n for a de-pointing hypothesis delta: the model is
m_n = R(x_n; delta) + c + e_n with e_n ~ N(0, sigma_n^2) in dB (``ProbeNoise.sigma_db`` at the hypothesised
gain: the thermal noise's delta-method spread, plus the extra dB error) and c the received level's offset.
An unknown level is a per-step nuisance handled analytically: with residuals r_n = m_n - R(x_n; delta) and
weights w_n = 1 / sigma_n^2, the marginal likelihood over a flat prior on c is

    log L = -1/2 sum_n w_n (r_n - c*)^2 - 1/2 sum_n log sigma_n^2 - 1/2 log sum_n w_n,   c* = sum w r / sum w

(c* the weighted ML level); a calibrated level (``known_offset``) has c = 0.  Resampling is systematic,
per env, when the effective sample size falls below half the particles.

Roughening (``roughening`` > 0: a regularised particle filter, Musso, Oudjane & Le Gland 2001, with Liu &
West's 2001 shrinkage): after resampling, each copy x of a parent is moved to a x + (1 - a) m + h L z, z ~
N(0, I), with m and L L^T the weighted mean and covariance of the cloud before resampling, h =
``roughening`` x Silverman's bandwidth (4 / (P (D + 2)))^(1 / (D + 4)) (D the state's size) and a =
sqrt(1 - h^2): the copies are distinct and the cloud keeps its mean and covariance (a plain kernel, a = 1,
adds h^2 of the covariance at every resampling, here nearly every step).  (A copy keeps its parent's
level statistics.)  Why it was tried: on the 2-UAV 2D row with an unknown level the likelihood is sharp
along the pair and flat across it, resampling duplicates a few parents every step, and on the episode
that lost lock the cloud's spread had collapsed below its error (0.01-0.06 deg against 1-3 deg) while it
followed a wrong hypothesis out of the beam.  Measured there (50 validation episodes, 1000 particles, q
x4) it does not pay: mean 1.13 deg, median 0.30, 6 lost locks with roughening 1 (plain kernel: mean 1.04,
median 0.38) against 0.35, 0.19 and 1 lost lock without.  The posterior is a curved, at times two-lobed
ridge (the unknown level trades against the cross-pair offset) that one Gaussian kernel of the whole
cloud smears across, and a moved copy's level statistics no longer fit its state.  What pays there is
more particles (4000: no lost lock on those 50 episodes); it is off by default.

The filter also takes a direct measurement of the angle (``correct(match_deg, var_deg2)``, the common
interface): that is how it is checked against the Kalman filter on a linear-Gaussian case.
"""

from __future__ import annotations

import numpy as np

from ..measurement import ProbeNoise
from ..patterns import Pattern
from .models import LinearModel

#: largest per-probe spread (dB) the likelihood uses: far off the beam the delta method's spread explodes
#: and a floored power carries (almost) no information either way
MAX_SIGMA_DB = 20.0


def _psd_sqrt(m: np.ndarray) -> np.ndarray:
    """A square root L (k, r), L L^T = m, of a positive semi-definite matrix, its r columns the non-zero
    eigen-directions only (the random-acceleration Q is rank one: one normal per particle and axis)."""
    vals, vecs = np.linalg.eigh(0.5 * (m + m.T))
    keep = vals > 1e-12 * max(vals.max(), 1e-300)
    return vecs[:, keep] * np.sqrt(vals[keep])


def _apply(x: np.ndarray, m: np.ndarray) -> np.ndarray:
    """x (..., j) -> x @ m.T (..., i) for a small m, as a few whole-array multiply-adds (numpy's matmul of
    millions of 2x2 products is many times slower)."""
    out = x[..., :1] * m[:, 0]
    for j in range(1, m.shape[1]):
        out = out + x[..., j:j + 1] * m[:, j]
    return out


class ParticleTracker:
    """Particle filter of one linear model for E envs and d axes (all axes in each particle)."""

    def __init__(self, model: LinearModel, dims: int, num_envs: int = 1, n_particles: int = 2000, seed: int = 0,
                 roughening: float = 0.0):
        self.model, self.dims, self.n_particles = model, int(dims), int(n_particles)
        if not (np.isfinite(roughening) and roughening >= 0.0):
            raise ValueError(f"roughening {roughening}: allowed a finite value >= 0 (0: off)")
        self.roughening = float(roughening)
        self._sqrt_q, self._sqrt_p0 = _psd_sqrt(model.q), _psd_sqrt(model.p0)
        self._seed, self._resets = int(seed), 0
        self.reset(num_envs)

    def reset(self, num_envs: int) -> None:
        """Particles from the model's prior; a fresh random stream per reset (deterministic in ``seed``)."""
        self.rng = np.random.default_rng([self._seed, self._resets])
        self._resets += 1
        e, p, d = int(num_envs), self.n_particles, self.dims
        self.particles = _apply(self.rng.standard_normal((e, p, d, self._sqrt_p0.shape[1])), self._sqrt_p0)
        self.log_weights = np.full((e, p), -np.log(p))
        self._summarise(prior=True)
        self._summarise(prior=False)

    @property
    def num_envs(self) -> int:
        return self.particles.shape[0]

    def _weights(self) -> np.ndarray:
        w = np.exp(self.log_weights - self.log_weights.max(axis=1, keepdims=True))
        return w / w.sum(axis=1, keepdims=True)

    def _summarise(self, prior: bool) -> None:
        w = self._weights()[:, :, None]
        angle = self.particles[..., 0]  # (E, P, d)
        mean = (w * angle).sum(axis=1)
        var = (w * (angle - mean[:, None]) ** 2).sum(axis=1)
        if prior:
            self.prior_angle_deg, self.prior_angle_var_deg2 = mean, var
        else:
            self.angle_deg, self.angle_var_deg2 = mean, var

    def reweight(self, log_likelihood: np.ndarray) -> None:
        """Multiply the weights by a likelihood (E, P) given in logs; resample where they degenerate."""
        lw = self.log_weights + np.where(np.isfinite(log_likelihood), log_likelihood, -np.inf)
        dead = ~np.isfinite(lw.max(axis=1))  # every particle impossible: keep the old weights there
        lw = np.where(dead[:, None], self.log_weights, lw)
        lw = lw - lw.max(axis=1, keepdims=True)
        lw = lw - np.log(np.exp(lw).sum(axis=1, keepdims=True))
        self.log_weights = lw
        self._summarise(prior=False)
        w = np.exp(lw)
        ess = 1.0 / (w * w).sum(axis=1)
        low = ess < 0.5 * self.n_particles
        if low.any():
            self._resample(w, low)

    def _resample(self, w: np.ndarray, rows: np.ndarray) -> None:
        """Systematic resampling of the envs ``rows`` (one uniform per env), all envs in one search."""
        e, p = w.shape
        cdf = np.cumsum(w, axis=1)
        cdf[:, -1] = 1.0
        u = (self.rng.random((e, 1)) + np.arange(p)) / p
        offset = np.arange(e)[:, None] * 2.0  # rows laid end to end, each cdf within [0, 1]
        idx = np.searchsorted((cdf + offset).ravel(), (u + offset).ravel()).reshape(e, p) - np.arange(e)[:, None] * p
        idx = np.clip(idx, 0, p - 1)
        keep = np.where(rows[:, None], idx, np.arange(p)[None]) + np.arange(e)[:, None] * p
        flat = self.particles.reshape(e * p, -1)
        kernel = self._kernel(w) if self.roughening > 0 else None
        self.particles = flat[keep.ravel()].reshape(self.particles.shape)
        if kernel is not None:
            self._roughen(*kernel, rows)
        self._resampled(keep.ravel())
        self.log_weights = np.where(rows[:, None], -np.log(p), self.log_weights)

    def bandwidth(self) -> float:
        """The kernel's scale h over the cloud's spread: ``roughening`` x Silverman's (module docstring),
        at most 0.99 (the shrinkage needs h < 1)."""
        n = self.dims * self.model.state_dim
        return min(0.99, self.roughening * (4.0 / (self.n_particles * (n + 2))) ** (1.0 / (n + 4)))

    def _kernel(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per env the weighted mean (E, D) and a square root (E, D, D) of the weighted covariance of the
        whole state (all axes at once)."""
        x = self.particles.reshape(w.shape + (-1,))  # (E, P, D)
        mean = (w[..., None] * x).sum(axis=1)
        dev = x - mean[:, None]
        cov = np.einsum("ep,epi,epj->eij", w, dev, dev)
        vals, vecs = np.linalg.eigh(0.5 * (cov + np.swapaxes(cov, -1, -2)))
        return mean, vecs * np.sqrt(np.clip(vals, 0.0, None))[:, None, :]

    def _roughen(self, mean: np.ndarray, sqrt_cov: np.ndarray, rows: np.ndarray) -> None:
        """Shrink the resampled copies of the envs ``rows`` towards the mean and add the kernel's noise."""
        e, p = self.log_weights.shape
        h = self.bandwidth()
        a = np.where(rows, np.sqrt(1.0 - h * h), 1.0)[:, None, None]
        x = self.particles.reshape(e, p, -1)
        z = self.rng.standard_normal(x.shape)
        noise = np.einsum("eij,epj->epi", sqrt_cov, z) * (h * rows[:, None, None])
        self.particles = (a * x + (1.0 - a) * mean[:, None] + noise).reshape(self.particles.shape)

    def _resampled(self, flat_index: np.ndarray) -> None:
        """Hook: per-particle quantities other than the state follow the resampling (flat env x particle
        indices)."""

    def predict(self) -> None:
        moved = _apply(self.particles, self.model.a)
        if self._sqrt_q.shape[1]:
            moved += _apply(self.rng.standard_normal(self.particles.shape[:-1] + (self._sqrt_q.shape[1],)),
                            self._sqrt_q)
        self.particles = moved
        self._summarise(prior=True)

    def correct(self, match_deg, var_deg2) -> np.ndarray:
        """A direct measurement of the angle (E, d), degrees, with variance (E, d) or scalar, deg^2."""
        z = np.asarray(match_deg, float).reshape(self.num_envs, 1, self.dims)
        r = np.broadcast_to(np.asarray(var_deg2, float), (self.num_envs, self.dims))[:, None, :]
        resid = z - self.particles[..., 0]
        self.reweight(np.where(np.isfinite(r), -0.5 * resid * resid / r, 0.0).sum(axis=-1))
        return np.ones(self.num_envs, dtype=bool)

    def step(self, match_deg, var_deg2) -> np.ndarray:
        ok = self.correct(match_deg, var_deg2)
        self.predict()
        return ok

    update = step


class PowerParticleTracker(ParticleTracker):
    """The particle filter on the probes' powers (module docstring); ``known_offset``: the received level
    is calibrated (c = 0), else it is the analytic nuisance.

    ``level_memory`` (lambda in [0, 1]) says how long the unknown level is taken to stay the same: 0, a new
    level every step (the per-step marginal of the module docstring); 1, one level for the whole episode
    (a test flight's EIRP and link budget), marginalised over every step so far.  Each particle carries its
    path's sufficient statistics (A, B, C) = sum over past probes of (w, w r, w r^2), discounted by lambda
    per step; the marginal log-likelihood of the path is -1/2 (C - B^2 / A) - 1/2 log A, and a step's
    weight is its increment.  (Exact for 0 and 1: the level is linear-Gaussian given the path, so it is
    Rao-Blackwellised.)"""

    def __init__(self, model: LinearModel, dims: int, noise: ProbeNoise, known_offset: bool, num_envs: int = 1,
                 n_particles: int = 2000, seed: int = 0, level_memory: float = 0.0, roughening: float = 0.0):
        self.noise, self.known_offset = noise, bool(known_offset)
        if not 0.0 <= level_memory <= 1.0:
            raise ValueError(f"level_memory {level_memory}: allowed 0 .. 1")
        self.level_memory = float(level_memory)
        super().__init__(model, dims, num_envs, n_particles, seed, roughening)

    def reset(self, num_envs: int) -> None:
        super().reset(num_envs)
        self._stats = np.zeros((3,) + self.log_weights.shape)  # (A, B, C) per env and particle

    def _resampled(self, flat_index: np.ndarray) -> None:
        self._stats = self._stats.reshape(3, -1)[:, flat_index].reshape(self._stats.shape)

    @staticmethod
    def _path_log_likelihood(stats: np.ndarray) -> np.ndarray:
        a, b, c = stats
        safe = np.where(a > 0, a, 1.0)
        return np.where(a > 0, -0.5 * (c - b * b / safe) - 0.5 * np.log(safe), 0.0)

    def powers_log_likelihood(self, powers_db, positions_deg, pattern: Pattern, commit: bool = False) -> np.ndarray:
        """log-likelihood increment (E, P) of powers (E, N), dB, measured at probes (E, N, d), degrees, per
        particle; ``commit``: add this step to the particles' level statistics."""
        beams = self.particles[:, :, None, :, 0]  # (E, P, 1, d)
        ref = pattern.reference_db(np.asarray(positions_deg, float)[:, None], beams)  # (E, P, N)
        sigma = np.minimum(self.noise.sigma_db(ref), MAX_SIGMA_DB)
        w = 1.0 / (sigma * sigma)
        r = np.asarray(powers_db, float)[:, None, :] - ref
        spread = -np.log(sigma).sum(-1)
        if self.known_offset:
            return -0.5 * (w * r * r).sum(-1) + spread
        before = self.level_memory * self._stats
        after = before + np.stack([w.sum(-1), (w * r).sum(-1), (w * r * r).sum(-1)])
        if commit:
            self._stats = after
        return self._path_log_likelihood(after) - self._path_log_likelihood(before) + spread

    def take_powers(self, powers_db, positions_deg, pattern: Pattern, active: np.ndarray | None = None) -> None:
        """One step: the powers into the weights, then the prediction for the next step.  ``active`` (E,)
        bool: the envs whose powers are taken (the others only predict: their probes are not yet where the
        measurement is meant to be made); None: every env."""
        if active is None or np.all(active):
            self.reweight(self.powers_log_likelihood(powers_db, positions_deg, pattern, commit=True))
        elif np.any(active):
            stats = self._stats
            ll = self.powers_log_likelihood(powers_db, positions_deg, pattern, commit=True)
            self._stats = np.where(active[None, :, None], self._stats, stats)
            self.reweight(np.where(active[:, None], ll, 0.0))
        self.predict()
