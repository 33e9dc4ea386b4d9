"""The particle filter's roughened (regularised, shrunk) resampling: the copies are distinct and the cloud
keeps its mean and covariance; off (0) it is plain systematic resampling."""

import numpy as np
import pytest

from rllib_depoint.physics.measurement import ProbeNoise
from rllib_depoint.physics.motion import DepointingMotion
from rllib_depoint.physics.trackers.models import random_acceleration
from rllib_depoint.physics.trackers.particle import ParticleTracker
from rllib_depoint.physics.trackers.registry import build_tracker


def _cloud(roughening: float, p: int = 4000) -> tuple[ParticleTracker, np.ndarray]:
    """A 2D tracker for 3 envs whose weights favour a few particles (a sharp likelihood on the angle)."""
    pf = ParticleTracker(random_acceleration(DepointingMotion(dims=2)), 2, 3, p, seed=1, roughening=roughening)
    pf.predict()
    ll = -0.5 * ((pf.particles[..., 0] - 0.2) ** 2).sum(-1) / 0.05**2
    lw = pf.log_weights + ll
    w = np.exp(lw - lw.max(1, keepdims=True))
    return pf, w / w.sum(1, keepdims=True)


def _moments(x: np.ndarray, w: np.ndarray | None = None):
    x = x.reshape(x.shape[0], x.shape[1], -1)
    w = np.full(x.shape[:2], 1.0 / x.shape[1]) if w is None else w
    mean = (w[..., None] * x).sum(1)
    dev = x - mean[:, None]
    return mean, np.einsum("ep,epi,epj->eij", w, dev, dev)


def test_roughened_copies_are_distinct_and_keep_the_posterior_moments():
    pf, w = _cloud(1.0)
    mean0, cov0 = _moments(pf.particles, w)
    pf._resample(w, np.ones(3, dtype=bool))
    x = pf.particles.reshape(3, pf.n_particles, -1)
    assert all(np.unique(x[e], axis=0).shape[0] == pf.n_particles for e in range(3))  # no duplicated parent
    mean1, cov1 = _moments(pf.particles)
    sd = np.sqrt(np.einsum("eii->ei", cov0))
    assert np.all(np.abs(mean1 - mean0) < 0.1 * sd)  # Monte Carlo error of a few hundred effective parents
    ratio = np.einsum("eii->ei", cov1) / np.einsum("eii->ei", cov0)
    assert np.all(np.abs(ratio - 1) < 0.2)  # shrinkage: no variance added
    assert 0.2 < pf.bandwidth() < 0.5  # Silverman's h for 4000 particles in 4 dimensions (0.31)


def test_plain_resampling_duplicates_and_roughening_zero_is_it():
    pf, w = _cloud(0.0)
    pf._resample(w, np.ones(3, dtype=bool))
    x = pf.particles.reshape(3, pf.n_particles, -1)
    assert np.unique(x[0], axis=0).shape[0] < pf.n_particles // 2  # a few parents, many copies
    # the registry's default leaves the filter as it was (no roughening unless a row's parameters say so)
    motion, noise = DepointingMotion(dims=2), ProbeNoise(peak_snr_db=30.0)
    t = build_tracker("bayes_powers", motion, 2, {"q_scale": 1.0}, noise)
    assert t.roughening == 0.0 and t.n_particles == 1000
    t = build_tracker("bayes_powers", motion, 2, {"q_scale": 1.0, "n_particles": 300, "roughening": 0.5}, noise)
    assert t.roughening == 0.5 and t.n_particles == 300


def test_only_the_resampled_envs_move():
    pf, w = _cloud(1.0, p=500)
    before = pf.particles.copy()
    rows = np.array([True, False, True])
    pf._resample(w, rows)
    np.testing.assert_array_equal(pf.particles[1], before[1])
    assert not np.allclose(pf.particles[0], before[0])


def test_negative_roughening_is_refused():
    with pytest.raises(ValueError, match="roughening"):
        ParticleTracker(random_acceleration(DepointingMotion(dims=1)), 1, 1, 10, roughening=-1.0)
