"""Known answers for the trackers of physics/trackers (IMM, constant velocity, Singer, batching, the particle
filter)."""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from rllib_depoint.physics.kalman import DepointingKalmanFilter
from rllib_depoint.physics.measurement import ProbeNoise
from rllib_depoint.physics.motion import DepointingMotion
from rllib_depoint.physics.patterns import ParabolicDish
from rllib_depoint.physics.trackers import (
    IMMTracker,
    LinearKalmanTracker,
    constant_velocity,
    random_acceleration,
    singer,
    switching_matrix,
)
from rllib_depoint.physics.trackers.models import LinearModel, singer_discrete
from rllib_depoint.physics.trackers.particle import ParticleTracker, PowerParticleTracker


def _simulate(model: LinearModel, e: int, t: int, r: float, rng, dims: int = 1):
    """A linear-Gaussian trajectory of ``model`` and direct noisy measurements of its angle (var r)."""
    k = model.state_dim
    x = rng.standard_normal((e, dims, k)) @ np.linalg.cholesky(model.p0 + 1e-15 * np.eye(k)).T
    lq = np.linalg.cholesky(model.q + 1e-15 * np.eye(k))
    truth, z = [], []
    for _ in range(t):
        truth.append(x[..., 0].copy())
        z.append(x[..., 0] + np.sqrt(r) * rng.standard_normal((e, dims)))
        x = x @ model.a.T + rng.standard_normal((e, dims, k)) @ lq.T
    return np.array(truth), np.array(z)


def _run(tracker, z, r):
    out = []
    for zt in z:
        tracker.update(zt, r)
        out.append(tracker.angle_deg.copy())
    return np.array(out)


def test_imm_with_one_mode_is_the_kalman_filter():
    motion = DepointingMotion(dims=2, rms_deg=0.4)
    model = random_acceleration(motion)
    truth, z = _simulate(model, 20, 300, 0.01, np.random.default_rng(0), dims=2)
    kf = DepointingKalmanFilter(motion, 20)
    imm = IMMTracker([model], np.ones((1, 1)), 2, 20)
    for zt in z:
        kf.update(zt, 0.01)
        imm.update(zt, 0.01)
        np.testing.assert_allclose(imm.angle_deg, kf.angle_deg, atol=1e-9, rtol=0)
        np.testing.assert_allclose(imm.angle_var_deg2, kf.angle_var_deg2, atol=1e-9, rtol=0)
        np.testing.assert_allclose(imm.prior_angle_deg, kf.prior_angle_deg, atol=1e-9, rtol=0)


def test_imm_beats_either_single_model_when_the_process_noise_switches():
    """Process noise switching between a quiet and a 400x louder level (a Markov chain staying 0.98 per
    step): the IMM over both levels beats the filter of either level alone, on 200 episodes x 600 steps
    (at seed 3: IMM 0.0361, quiet-only 0.157, loud-only 0.0389 deg)."""
    motion = DepointingMotion(dims=1, rms_deg=0.3)
    quiet, loud = random_acceleration(motion, 0.05), random_acceleration(motion, 20.0)
    trans = switching_matrix(2, 0.98)
    rng = np.random.default_rng(3)
    e, t, r = 200, 600, 0.004
    mode = np.zeros(e, dtype=int)
    x = np.zeros((e, 1, 2))
    truth, z = [], []
    lq = [np.linalg.cholesky(m.q + 1e-15 * np.eye(2)) for m in (quiet, loud)]
    for _ in range(t):
        truth.append(x[..., 0].copy())
        z.append(x[..., 0] + np.sqrt(r) * rng.standard_normal((e, 1)))
        w = rng.standard_normal((e, 1, 2))
        noise = np.where(mode[:, None, None] == 0, w @ lq[0].T, w @ lq[1].T)
        x = x @ motion.transition_matrix.T + noise
        mode = np.where(rng.random(e) < trans[mode, mode], mode, 1 - mode)
    truth, z = np.array(truth), np.array(z)

    def rmse(tracker):
        err = _run(tracker, z, r) - truth
        return np.sqrt(np.mean(err[50:] ** 2))

    imm = rmse(IMMTracker([quiet, loud], trans, 1, e))
    only_quiet = rmse(LinearKalmanTracker(quiet, 1, e, None))
    only_loud = rmse(LinearKalmanTracker(loud, 1, e, None))
    assert imm < 0.95 * min(only_quiet, only_loud), (imm, only_quiet, only_loud)


def test_constant_velocity_steady_state_is_the_riccati_solution():
    """On data of the CV model itself the filter's variance converges to the algebraic Riccati solution
    and its empirical error has that variance (within the Monte Carlo error of 400 x 300 draws)."""
    motion = DepointingMotion(dims=1, rms_deg=0.3)
    model = constant_velocity(motion, 0.5)
    r = 0.002
    truth, z = _simulate(model, 400, 300, r, np.random.default_rng(1))
    kf = LinearKalmanTracker(model, 1, 400, None)
    est = _run(kf, z, r)
    p = solve_discrete_are(model.a.T, np.array([[1.0], [0.0]]), model.q, np.array([[r]]))
    posterior = p[0, 0] * r / (p[0, 0] + r)
    np.testing.assert_allclose(kf.angle_var_deg2, posterior, rtol=1e-9)
    empirical = np.mean((est[100:] - truth[100:]) ** 2)
    assert abs(empirical / posterior - 1) < 0.05


def test_singer_reduces_to_the_constant_acceleration_model():
    """tau -> inf: A is the constant-acceleration transition and Q / (2 sigma^2 / tau) the white-jerk
    covariance (dt^5/20, dt^4/8, dt^3/6; dt^3/3, dt^2/2; dt) of the constant-acceleration model."""
    dt, tau, sigma = 0.1, 1e6, 2.0
    a, q = singer_discrete(dt, tau, sigma)
    np.testing.assert_allclose(a, [[1, dt, dt**2 / 2], [0, 1, dt], [0, 0, 1]], atol=1e-6)
    jerk = np.array([[dt**5 / 20, dt**4 / 8, dt**3 / 6], [dt**4 / 8, dt**3 / 3, dt**2 / 2],
                     [dt**3 / 6, dt**2 / 2, dt]])
    np.testing.assert_allclose(q / (2 * sigma**2 / tau), jerk, rtol=1e-4)
    # and with no noise at all the acceleration is constant (A exactly the CA one)
    a_inf, q_inf = singer_discrete(dt, np.inf, sigma)
    np.testing.assert_allclose(a_inf, [[1, dt, dt**2 / 2], [0, 1, dt], [0, 0, 1]], atol=1e-14)
    assert np.all(q_inf == 0)


def test_singer_acceleration_is_stationary_at_sigma():
    """The discretised Gauss-Markov acceleration keeps variance sigma^2: a22^2 sigma^2 + q22 = sigma^2."""
    a, q = singer_discrete(0.1, 3.0, 1.5)
    assert a[2, 2] == pytest.approx(np.exp(-0.1 / 3.0), rel=1e-12)
    assert a[2, 2] ** 2 * 1.5**2 + q[2, 2] == pytest.approx(1.5**2, rel=1e-9)


@pytest.mark.parametrize("which", ["kalman", "singer", "imm"])
def test_vectorised_over_episodes_equals_a_loop_per_episode(which):
    motion = DepointingMotion(dims=2, rms_deg=0.5)
    models = {"kalman": [random_acceleration(motion, 2.0)], "singer": [singer(motion, 2.0, 0.5)],
              "imm": [random_acceleration(motion, 0.1), random_acceleration(motion, 10.0)]}[which]

    def make(e):
        if which == "imm":
            return IMMTracker(models, switching_matrix(2, 0.95), 2, e)
        return LinearKalmanTracker(models[0], 2, e)

    e = 6
    truth, z = _simulate(models[0], e, 150, 0.02, np.random.default_rng(2), dims=2)
    var = 0.01 + 0.02 * np.random.default_rng(5).random(z.shape)  # a different variance per env and axis
    z[40, 2] += 3.0  # an outlier for the gate in one env
    batched = make(e)
    together = []
    for t in range(len(z)):
        batched.update(z[t], var[t])
        together.append(batched.angle_deg.copy())
    together = np.array(together)
    for i in range(e):
        single = make(1)
        alone = []
        for t in range(len(z)):
            single.update(z[t, i:i + 1], var[t, i:i + 1])
            alone.append(single.angle_deg[0].copy())
        np.testing.assert_allclose(together[:, i], np.array(alone), atol=1e-12, rtol=0)


def test_particle_filter_equals_the_kalman_filter_on_a_linear_gaussian_case():
    """Direct noisy measurements of a random-acceleration angle: the particle filter's estimates equal the
    Kalman filter's (the exact posterior) within Monte Carlo error (1000 particles: a few % of the
    posterior standard deviation)."""
    motion = DepointingMotion(dims=1, rms_deg=0.4)
    model = random_acceleration(motion)
    r = 0.005
    truth, z = _simulate(model, 40, 150, r, np.random.default_rng(4))
    kf, pf = LinearKalmanTracker(model, 1, 40, None), ParticleTracker(model, 1, 40, 1000, seed=0)
    ek, ep, vk, vp = [], [], [], []
    for zt in z:
        kf.update(zt, r)
        pf.update(zt, r)
        ek.append(kf.angle_deg.copy()), ep.append(pf.angle_deg.copy())
        vk.append(kf.angle_var_deg2.copy()), vp.append(pf.angle_var_deg2.copy())
    ek, ep, vk, vp = map(np.array, (ek, ep, vk, vp))
    sd = np.sqrt(vk[20:].mean())
    assert np.sqrt(np.mean((ep[20:] - ek[20:]) ** 2)) < 0.2 * sd  # 0.06 at these seeds
    assert abs(vp[20:].mean() / vk[20:].mean() - 1) < 0.15
    rmse_k, rmse_p = (np.sqrt(np.mean((e[20:] - truth[20:]) ** 2)) for e in (ek, ep))
    assert abs(rmse_p / rmse_k - 1) < 0.03


def test_power_likelihood_peaks_at_the_true_depointing_whatever_the_level():
    """Noiseless powers of a 2D dish with an unknown level offset (+3 dB): the marginal likelihood over a
    grid of hypotheses is highest at the true de-pointing; with a calibrated level the offset is wrong."""
    dish = ParabolicDish(dims=2)
    noise = ProbeNoise(peak_snr_db=30.0)
    motion = DepointingMotion(dims=2, rms_deg=0.5)
    grid = np.stack(np.meshgrid(np.arange(-1, 1.01, 0.05), np.arange(-1, 1.01, 0.05), indexing="ij"), -1)
    grid = grid.reshape(1, -1, 2)
    probes = np.array([[[0.8, 0.3], [-0.6, 0.5], [0.1, -0.9]]])
    truth = np.array([[0.35, -0.2]])
    powers = dish.reference_db(probes, truth[:, None]) + 3.0
    pf = PowerParticleTracker(random_acceleration(motion), 2, noise, known_offset=False, num_envs=1,
                              n_particles=grid.shape[1])
    pf.particles = np.concatenate([grid[..., None], np.zeros(grid.shape + (1,))], -1)
    best = grid[0, np.argmax(pf.powers_log_likelihood(powers, probes, dish)[0])]
    np.testing.assert_allclose(best, truth[0], atol=1e-9)
    pf.known_offset = True
    assert np.max(pf.powers_log_likelihood(powers, probes, dish)) < np.max(
        pf.powers_log_likelihood(powers - 3.0, probes, dish)) - 10


def test_episode_level_marginal_is_the_sum_of_its_increments():
    """level_memory 1: the increments of three steps add up to the marginal likelihood of all their powers
    with one unknown level (flat prior), computed in one go."""
    dish, noise = ParabolicDish(dims=2), ProbeNoise(peak_snr_db=30.0)
    pf = PowerParticleTracker(random_acceleration(DepointingMotion(dims=2)), 2, noise, known_offset=False,
                              num_envs=1, n_particles=5, level_memory=1.0)
    rng = np.random.default_rng(0)
    probes = rng.uniform(-1, 1, (3, 1, 2, 2))
    powers = rng.normal(-3, 1, (3, 1, 2))
    total = sum(pf.powers_log_likelihood(powers[t], probes[t], dish, commit=True) for t in range(3))
    beams = pf.particles[0, :, None, :, 0]
    ref = np.concatenate([dish.reference_db(probes[t, 0][None], beams) for t in range(3)], -1)  # (P, 6)
    sigma = np.minimum(noise.sigma_db(ref), 20.0)
    w, r = 1 / sigma**2, powers[:, 0].reshape(-1) - ref
    a, b, c = w.sum(-1), (w * r).sum(-1), (w * r * r).sum(-1)
    direct = -0.5 * (c - b * b / a) - 0.5 * np.log(a) - np.log(sigma).sum(-1)
    np.testing.assert_allclose(total[0], direct, rtol=1e-12)
