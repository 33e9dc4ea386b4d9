"""Cramer-Rao bound on the de-pointing and the CRB-optimal static formation.

Model (dB domain, Gaussian to first order): m_n = G(x_n; delta) + c + e_n, e_n ~ N(0, sigma_n^2), with
sigma_n from the probe's SNR at its gain (``ProbeNoise.sigma_db``) and c an unknown gain offset (a
nuisance parameter, as in the estimator).  The Fisher information for theta = (delta, c) is

    J = sum_n g_n g_n^T / sigma_n^2,   g_n = (dG/d delta_1, ..., dG/d delta_d, 1)

With ``known_offset`` (a calibrated reference level) c is not estimated and the last component is dropped.

and the bound on the de-pointing error is the (d x d) block of J^-1; we report its trace's square root,
the bound on the RMS error in degrees.  Derivatives are central differences of the true pattern.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize

from .measurement import ProbeNoise
from .patterns import Pattern

_FD_STEP_DEG = 1e-3


def fisher_information(pattern: Pattern, noise: ProbeNoise, positions_deg, depointing_deg,
                       known_offset: bool = False) -> np.ndarray:
    """Fisher information (..., d+1, d+1) for positions (..., N, d) and de-pointing (..., d); (..., d, d)
    with ``known_offset``."""
    positions_deg = np.asarray(positions_deg, float)
    beam = np.asarray(depointing_deg, float)[..., None, :]
    d = pattern.dims
    grads = []
    for axis in range(d):  # d <= 2
        h = np.zeros(d)
        h[axis] = _FD_STEP_DEG
        grads.append((pattern.gain_db(positions_deg, beam + h) - pattern.gain_db(positions_deg, beam - h))
                     / (2 * _FD_STEP_DEG))
    nuisance = [] if known_offset else [np.ones_like(grads[0])]
    g = np.stack(grads + nuisance, axis=-1)  # (..., N, d+1), or (..., N, d) with a known offset
    sigma = noise.sigma_db(pattern.gain_db(positions_deg, beam))
    return np.einsum("...ni,...nj->...ij", g / sigma[..., None] ** 2, g)


def crb_rmse_deg(pattern: Pattern, noise: ProbeNoise, positions_deg, depointing_deg,
                 known_offset: bool = False) -> np.ndarray:
    """Cramer-Rao bound on the RMS de-pointing error (degrees), shape (...).

    Singular geometries (e.g. fewer sensors than unknowns) give ``inf``.
    """
    j = fisher_information(pattern, noise, positions_deg, depointing_deg, known_offset)
    d = pattern.dims
    # a tiny ridge keeps singular J invertible; its effect on a well-posed bound is negligible
    ridge = 1e-12 * np.eye(j.shape[-1])
    cov = np.linalg.inv(j + ridge)
    var = np.trace(cov[..., :d, :d], axis1=-2, axis2=-1)
    return np.where(var > 1e8, np.inf, np.sqrt(np.maximum(var, 0.0)))


def crb_axis_variance_deg2(pattern: Pattern, noise: ProbeNoise, positions_deg, depointing_deg,
                           known_offset: bool = False, max_var_deg2: float | None = None) -> np.ndarray:
    """Cramer-Rao bound on each axis's de-pointing error variance (deg^2), shape (..., d).

    The diagonal of the de-pointing block of J^-1 (the offset is a nuisance, so its coupling is in the
    block): what a per-axis tracker takes as its measurement variance.  Singular geometries give ``inf``,
    or ``max_var_deg2`` where given (a windowed matcher errs by at most its window, so e.g. the search
    half-width squared is a sound cap there).
    """
    j = fisher_information(pattern, noise, positions_deg, depointing_deg, known_offset)
    d = pattern.dims
    # the same tiny ridge as crb_rmse_deg: keeps singular J invertible, negligible for a well-posed bound
    cov = np.linalg.inv(j + 1e-12 * np.eye(j.shape[-1]))
    var = np.diagonal(cov[..., :d, :d], axis1=-2, axis2=-1)
    var = np.where(var > 1e8, np.inf, np.maximum(var, 0.0))
    return var if max_var_deg2 is None else np.minimum(var, max_var_deg2)


#: Nelder-Mead's iteration cap per coordinate (N x d of them) for each start of ``optimal_static_formation``.
#: The shipped scenarios converge in at most ~300 iterations at 6 coordinates, far below it; a crowded
#: formation (e.g. 8 UAVs within 2 deg at a 0.4 deg collision distance) may not converge and then runs to
#: the cap, minutes of CPU (tests/test_config_properties.py lowers it: it checks the env, not the optimiser)
NM_MAXITER_PER_COORD = 4000


def optimal_static_formation(pattern: Pattern, noise: ProbeNoise, n_sensors: int, prior_rms_deg: float = 0.0,
                             n_prior_samples: int = 64, seed: int = 0, area_halfwidth_deg: float = 5.0,
                             min_separation_deg: float = 0.1, known_offset: bool = False) -> np.ndarray:
    """Static sensor positions (N, d) in degrees minimising the mean squared CRB.

    The CRB is averaged over de-pointings drawn from N(0, prior_rms_deg^2) per axis (0: nominal only), so
    the formation stays good while the beam moves.  Starts from regular polygons (or symmetric pairs in
    1D) at several radii and keeps the best local optimum; sensors closer than ``min_separation_deg``
    are penalised like the collisions they are.
    """
    rng = np.random.default_rng(seed)
    d = pattern.dims
    deltas = rng.normal(0.0, prior_rms_deg, size=(n_prior_samples, d)) if prior_rms_deg > 0 else np.zeros((1, d))
    hpbw = pattern.hpbw_deg()

    def objective(flat: np.ndarray) -> float:
        pos = np.clip(flat.reshape(n_sensors, d), -area_halfwidth_deg, area_halfwidth_deg)
        bound = crb_rmse_deg(pattern, noise, np.broadcast_to(pos, (deltas.shape[0],) + pos.shape), deltas,
                             known_offset)
        diff = pos[:, None, :] - pos[None, :, :]
        dist = np.sqrt((diff**2).sum(-1))[np.triu_indices(n_sensors, 1)]
        penalty = np.sum(np.maximum(min_separation_deg - dist, 0.0)) * 10.0
        return float(np.mean(np.minimum(bound, 1e3) ** 2)) + penalty

    best, best_val = None, np.inf
    starts = [_regular_formation(n_sensors, d, r) for r in hpbw * np.array([0.25, 0.4, 0.55, 0.7, 0.9])]
    if known_offset and d == 2:
        # a known level lets N probes fix N unknowns, and a symmetric polygon around the beam is then not
        # always best (2 probes on a line through the beam are singular): also start from n vertices of
        # an (n+1)-gon, off-centre
        starts += [_regular_formation(n_sensors + 1, d, r)[:n_sensors] for r in hpbw * np.array([0.25, 0.4, 0.55])]
    for start in starts:
        res = minimize(objective, start.ravel(), method="Nelder-Mead",
                       options={"xatol": 1e-4, "fatol": 1e-12, "maxiter": NM_MAXITER_PER_COORD * n_sensors * d})
        if res.fun < best_val:
            best_val, best = res.fun, res.x
    return np.clip(best.reshape(n_sensors, d), -area_halfwidth_deg, area_halfwidth_deg)


def _regular_formation(n: int, d: int, radius: float) -> np.ndarray:
    if d == 1:
        return np.linspace(-radius, radius, n)[:, None]
    angles = 2 * np.pi * np.arange(n) / n + np.pi / 2
    return radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)
