"""Probe noise, de-pointing motion, the pattern-matching estimator and the Cramer-Rao bound (issue 2, 2-5)."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from rllib_depoint.physics.crb import crb_rmse_deg, fisher_information, optimal_static_formation
from rllib_depoint.physics.estimator import PatternMatcher, exhaustive_match
from rllib_depoint.physics.measurement import ProbeNoise
from rllib_depoint.physics.motion import DepointingMotion
from rllib_depoint.physics.patterns import ParabolicDish, PlanarArray, UniformLinearArray


# ------------------------------------------------------------------------------------------- noise
@pytest.mark.parametrize("peak_snr_db, n_samples, extra_sigma_db", [(30.0, 1, 0.0), (40.0, 1, 0.0),
                                                                    (30.0, 4, 0.0), (30.0, 1, 0.5)])
@pytest.mark.parametrize("gain_db", [0.0, -3.0, -10.0])
def test_measured_db_mean_and_std_match_the_model_at_high_snr(peak_snr_db, n_samples, extra_sigma_db, gain_db):
    noise = ProbeNoise(peak_snr_db=peak_snr_db, n_samples=n_samples, extra_sigma_db=extra_sigma_db)
    rng = np.random.default_rng(123)
    m = noise.measure_db(np.full(100_000, gain_db), rng)
    sigma = float(noise.sigma_db(gain_db))
    assert m.std() == pytest.approx(sigma, rel=0.03)
    # unbiased in power, so nearly unbiased in dB at high SNR (second-order bias -sigma^2 / (2 * 4.343))
    assert m.mean() == pytest.approx(gain_db, abs=max(0.01, 0.3 * sigma**2))


def test_sigma_db_is_the_delta_method_formula():
    noise = ProbeNoise(peak_snr_db=30.0, n_samples=2)
    snr = 1000.0 * 10 ** (-0.3)
    expected = 10 / np.log(10) * np.sqrt((1 + 2 * snr) / 2) / snr
    assert float(noise.sigma_db(-3.0)) == pytest.approx(expected, rel=1e-12)
    # sensors off the beam see a poorer SNR: sigma grows monotonically with falling gain
    g = np.linspace(0.0, -40.0, 41)
    assert np.all(np.diff(noise.sigma_db(g)) > 0)


def test_boresight_power_is_0db_and_noise_shrinks_with_snr():
    rng = np.random.default_rng(0)
    lo = ProbeNoise(peak_snr_db=20.0).measure_db(np.zeros(50_000), rng)
    hi = ProbeNoise(peak_snr_db=50.0).measure_db(np.zeros(50_000), rng)
    assert abs(hi.mean()) < 0.01 and hi.std() < lo.std() / 20  # sigma_dB ~ 1/sqrt(SNR)


@pytest.mark.parametrize("n_samples", [1, 8])
def test_measurement_never_nan_or_inf_at_very_low_gain(n_samples):
    noise = ProbeNoise(peak_snr_db=30.0, n_samples=n_samples, extra_sigma_db=0.2)
    rng = np.random.default_rng(5)
    gains = np.concatenate([np.full(10_000, -80.0), np.full(10_000, -300.0), np.full(100, -np.inf),
                            np.linspace(-120, 0, 10_000)])
    m = noise.measure_db(gains, rng)
    assert np.all(np.isfinite(m))
    # without extra sigma the floor is exact: floor_db below the noise, relative to the boresight power
    m0 = ProbeNoise(peak_snr_db=30.0, n_samples=n_samples).measure_db(gains, rng)
    assert np.all(np.isfinite(m0))
    assert m0.min() >= -20.0 - 30.0 - 1e-9


def test_measurement_reproducible_and_shape_preserving():
    noise = ProbeNoise()
    g = np.random.default_rng(0).uniform(-30, 0, (7, 3))
    a = noise.measure_db(g, np.random.default_rng(11))
    b = noise.measure_db(g, np.random.default_rng(11))
    assert a.shape == g.shape
    np.testing.assert_array_equal(a, b)


# ------------------------------------------------------------------------------------------ motion
@pytest.mark.parametrize("dims", [1, 2])
@pytest.mark.parametrize("rms_deg, natural_freq_hz, damping", [(0.6, 0.05, 0.5), (0.3, 0.2, 0.7)])
def test_motion_stationary_rms(dims, rms_deg, natural_freq_hz, damping):
    motion = DepointingMotion(dims=dims, step_s=0.1, natural_freq_hz=natural_freq_hz, damping=damping,
                              rms_deg=rms_deg)
    rng = np.random.default_rng(7)
    state = motion.initial_state(4000, rng)
    assert state.shape == (4000, dims, 2)
    # stationary from the start ...
    np.testing.assert_allclose(np.sqrt(np.mean(state[..., 0] ** 2, axis=0)), rms_deg, rtol=0.05)
    np.testing.assert_allclose(np.sqrt(np.mean(state[..., 1] ** 2, axis=0)), motion.rms_rate_deg_s, rtol=0.05)
    xs = []
    for _ in range(400):
        state = motion.step(state, rng)
        xs.append(state[..., 0])
    xs = np.asarray(xs)
    # ... and it stays stationary: no drift over an episode
    np.testing.assert_allclose(np.sqrt(np.mean(xs**2, axis=(0, 1))), rms_deg, rtol=0.05)
    np.testing.assert_allclose(np.sqrt(np.mean(xs[-1] ** 2, axis=0)), rms_deg, rtol=0.05)
    assert np.abs(xs.mean()) < 0.05 * rms_deg
    if dims == 2:  # the axes move independently
        assert abs(np.corrcoef(xs[..., 0].ravel(), xs[..., 1].ravel())[0, 1]) < 0.05


def test_motion_is_a_random_acceleration_not_a_random_position():
    motion = DepointingMotion(dims=1, rms_deg=0.6)
    rng = np.random.default_rng(0)
    state = motion.initial_state(2000, rng)
    xs = [state[..., 0]]
    for _ in range(50):
        state = motion.step(state, rng)
        xs.append(state[..., 0])
    x = np.asarray(xs)[..., 0]
    # smooth: a step moves the beam by far less than its RMS, and consecutive angles are highly correlated
    assert np.sqrt(np.mean(np.diff(x, axis=0) ** 2)) < 0.05 * 0.6
    assert np.corrcoef(x[0], x[1])[0, 1] > 0.99
    # the position moves by the integrated rate: x[t+1] = x[t] + dt v[t+1]
    s1 = motion.step(state, np.random.default_rng(1))
    np.testing.assert_allclose(s1[..., 0], state[..., 0] + motion.step_s * s1[..., 1], atol=1e-12)


def test_motion_reproducible_by_seed():
    motion = DepointingMotion(dims=2, rms_deg=0.5)

    def run(seed):
        rng = np.random.default_rng(seed)
        s = motion.initial_state(5, rng)
        out = [s]
        for _ in range(20):
            s = motion.step(s, rng)
            out.append(s)
        return np.stack(out)

    np.testing.assert_array_equal(run(3), run(3))
    assert not np.array_equal(run(3), run(4))


def test_motion_zero_rms_stays_put_and_unstable_parameters_are_refused():
    motion = DepointingMotion(rms_deg=0.0)
    rng = np.random.default_rng(0)
    s = motion.initial_state(3, rng)
    assert np.all(s == 0.0) and np.all(motion.step(s, rng) == 0.0)
    with pytest.raises(ValueError):
        DepointingMotion(step_s=1.0, natural_freq_hz=1.0)


# --------------------------------------------------------------------------------------- estimator
def _random_case(pattern, n_envs, n_sensors, rng, spread=2.0, prior_spread=0.4, snr_db=30.0):
    d = pattern.dims
    pos = rng.uniform(-spread, spread, (n_envs, n_sensors, d))
    dep = rng.uniform(-1.0, 1.0, (n_envs, d))
    meas = ProbeNoise(peak_snr_db=snr_db).measure_db(pattern.gain_db(pos, dep[:, None, :]), rng)
    prior = dep + rng.normal(0.0, prior_spread, (n_envs, d))
    prior[: n_envs // 8] = rng.uniform(-6.5, 6.5, (n_envs // 8, d))  # also priors beyond the search range
    return pos, meas, prior


@pytest.mark.parametrize("name, pattern, halfwidth, n_sensors, n_envs", [
    ("dish_1d", ParabolicDish(), 1.5, 2, 300),
    ("dish_1d_4uav", ParabolicDish(taper_p=0), 1.5, 4, 150),
    ("ula_1d", UniformLinearArray(n_elements=20, library_halfwidth_deg=5.5), 1.5, 2, 150),
    ("ula_1d_taylor", UniformLinearArray(n_elements=16, taper="taylor", library_halfwidth_deg=5.5), 0.5, 3, 100),
    ("dish_2d", ParabolicDish(dims=2), 0.5, 3, 40),
    ("ura_2d", PlanarArray(n_x=24, n_y=24), 0.3, 3, 40),
])
def test_batched_estimate_equals_exhaustive_match(name, pattern, halfwidth, n_sensors, n_envs):
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    matcher = PatternMatcher(pattern, search_halfwidth_deg=halfwidth, search_range_deg=5.0)
    pos, meas, prior = _random_case(pattern, n_envs, n_sensors, rng)
    est = matcher.estimate(pos, meas, prior)
    assert est.shape == (n_envs, pattern.dims)
    ref = np.stack([exhaustive_match(matcher, pos[i], meas[i], prior[i]) for i in range(n_envs)])
    np.testing.assert_array_equal(est, ref)


def test_candidates_window_and_range():
    dish = ParabolicDish()
    m = PatternMatcher(dish, search_halfwidth_deg=0.5, search_range_deg=5.0)
    assert m.n_candidates == 21
    c = m.candidates(np.array([[0.013], [4.9], [-7.0]]))
    assert c.shape == (3, 21, 1)
    np.testing.assert_allclose(c[0, :, 0], np.arange(-10, 11) * 0.05, atol=1e-12)  # centred on the grid
    assert c.max() <= 5.0 + 1e-12 and c.min() >= -5.0 - 1e-12  # clipped to the reference library range
    m2 = PatternMatcher(ParabolicDish(dims=2), search_halfwidth_deg=0.2)
    assert m2.n_candidates == 81


def test_noiseless_estimate_hits_the_grid_point():
    dish = ParabolicDish()
    m = PatternMatcher(dish, search_halfwidth_deg=1.5)
    dep = (np.arange(-20, 21) * 0.05)[:, None]
    pos = np.broadcast_to(np.array([[-1.3], [1.3]]), (dep.shape[0], 2, 1))
    meas = dish.gain_db(pos, dep[:, None, :]) + 7.0  # unknown common gain offset
    est = m.estimate(pos, meas, np.zeros_like(dep))
    np.testing.assert_allclose(est, dep, atol=1e-9)


def test_refinement_improves_error_at_high_snr():
    dish = ParabolicDish()
    rng = np.random.default_rng(2)
    n = 4000
    pos = np.broadcast_to(np.array([[-1.3], [1.3]]), (n, 2, 1))
    dep = rng.uniform(-0.5, 0.5, (n, 1))  # off the grid
    meas = ProbeNoise(peak_snr_db=60.0).measure_db(dish.gain_db(pos, dep[:, None, :]), rng)
    coarse = PatternMatcher(dish, search_halfwidth_deg=1.5, refine=False).estimate(pos, meas, np.zeros((n, 1)))
    fine = PatternMatcher(dish, search_halfwidth_deg=1.5, refine=True).estimate(pos, meas, np.zeros((n, 1)))
    rmse_coarse = np.sqrt(np.mean((coarse - dep) ** 2))
    rmse_fine = np.sqrt(np.mean((fine - dep) ** 2))
    assert rmse_coarse == pytest.approx(0.05 / np.sqrt(12), rel=0.15)  # the grid floor
    assert rmse_fine < 0.5 * rmse_coarse
    # refinement never moves the estimate by more than half a grid step
    assert np.abs(fine - coarse).max() <= 0.025 + 1e-12


def test_refinement_2d():
    dish = ParabolicDish(dims=2)
    rng = np.random.default_rng(3)
    n = 300
    ang = 2 * np.pi * np.arange(3) / 3
    form = 1.3 * np.stack([np.cos(ang), np.sin(ang)], -1)
    pos = np.broadcast_to(form, (n, 3, 2))
    dep = rng.uniform(-0.4, 0.4, (n, 2))
    meas = ProbeNoise(peak_snr_db=60.0).measure_db(dish.gain_db(pos, dep[:, None, :]), rng)
    coarse = PatternMatcher(dish, search_halfwidth_deg=0.6).estimate(pos, meas, np.zeros((n, 2)))
    fine = PatternMatcher(dish, search_halfwidth_deg=0.6, refine=True).estimate(pos, meas, np.zeros((n, 2)))
    assert np.sqrt(np.mean((fine - dep) ** 2)) < 0.7 * np.sqrt(np.mean((coarse - dep) ** 2))


# --------------------------------------------------------------------------------------------- CRB
@pytest.mark.parametrize("snr_db, step_deg", [(30.0, 0.01), (40.0, 0.01), (30.0, 0.05)])
def test_monte_carlo_error_variance_lies_between_crb_and_twice_crb(snr_db, step_deg):
    """1D dish, 2 sensors at +-1.25 deg (on the reference grid), beam on a grid point: no model error, so
    the only error besides the noise is the grid quantisation, whose variance is at most step^2/12."""
    dish = ParabolicDish(reference_step_deg=step_deg, candidate_step_deg=step_deg)
    noise = ProbeNoise(peak_snr_db=snr_db)
    rng = np.random.default_rng(int(snr_db * 100 + step_deg * 1000))
    n = 20_000
    form = np.array([[-1.25], [1.25]])
    pos = np.broadcast_to(form, (n, 2, 1))
    dep = np.zeros((n, 1))
    meas = noise.measure_db(dish.gain_db(pos, dep[:, None, :]), rng)
    est = PatternMatcher(dish, search_halfwidth_deg=1.0).estimate(pos, meas, np.zeros((n, 1)))
    mse = float(np.mean((est - dep) ** 2))
    crb2 = float(crb_rmse_deg(dish, noise, form, np.zeros(1))) ** 2
    floor = step_deg**2 / 12
    assert crb2 > floor  # the noise, not the grid, dominates: a meaningful comparison
    # above the bound (up to the Monte Carlo scatter of 20000 trials, ~1%) ...
    assert mse >= 0.95 * crb2
    # ... and within 2x of it plus the grid floor
    assert mse <= 2.0 * crb2 + floor


def test_crb_scales_with_snr_and_fisher_information_is_symmetric_psd():
    dish = ParabolicDish()
    form = np.array([[-1.2], [1.4]])
    b30 = crb_rmse_deg(dish, ProbeNoise(peak_snr_db=30.0), form, np.zeros(1))
    b50 = crb_rmse_deg(dish, ProbeNoise(peak_snr_db=50.0), form, np.zeros(1))
    assert b50 == pytest.approx(b30 / 10.0, rel=0.02)  # sigma_dB ~ 1/sqrt(SNR) at high SNR
    j = fisher_information(dish, ProbeNoise(), np.random.default_rng(0).uniform(-2, 2, (5, 3, 1)), np.zeros((5, 1)))
    assert j.shape == (5, 2, 2)
    np.testing.assert_allclose(j, np.swapaxes(j, -1, -2))
    assert np.all(np.linalg.eigvalsh(j) >= -1e-9)


def test_crb_singular_geometry_is_infinite():
    dish = ParabolicDish()
    # both sensors at the same place: the gain offset absorbs everything
    assert np.isinf(crb_rmse_deg(dish, ProbeNoise(), np.array([[0.8], [0.8]]), np.zeros(1)))
    # 2D with 2 sensors: 3 unknowns (2 angles + gain) from 2 measurements
    assert np.isinf(crb_rmse_deg(ParabolicDish(dims=2), ProbeNoise(), np.array([[0.5, 0.0], [-0.5, 0.0]]),
                                 np.zeros(2)))
    # batched shapes
    b = crb_rmse_deg(dish, ProbeNoise(), np.random.default_rng(0).uniform(-2, 2, (4, 6, 2, 1)), np.zeros((4, 6, 1)))
    assert b.shape == (4, 6)


def test_optimal_static_formation_dish_is_symmetric_and_beats_naive_formations():
    dish = ParabolicDish()
    noise = ProbeNoise(peak_snr_db=30.0)
    form = optimal_static_formation(dish, noise, 2)
    assert form.shape == (2, 1)
    x = np.sort(form[:, 0])
    assert abs(x[0] + x[1]) < 0.02 * (x[1] - x[0])  # symmetric about the nominal direction
    assert 0.3 * dish.hpbw_deg() < x[1] < 1.2 * dish.hpbw_deg()  # on the main lobe's flanks
    best = crb_rmse_deg(dish, noise, form, np.zeros(1))
    for naive in ([-0.1, 0.1], [-3.0, 3.0], [0.5, 1.5], [-dish.hpbw_deg() / 4, dish.hpbw_deg() / 4],
                  [-dish.hpbw_deg() / 2, dish.hpbw_deg() / 2]):
        assert best < crb_rmse_deg(dish, noise, np.array(naive)[:, None], np.zeros(1))
    # averaged over a moving beam the formation stays nearly symmetric
    moving = np.sort(optimal_static_formation(dish, noise, 2, prior_rms_deg=0.6)[:, 0])
    assert abs(moving[0] + moving[1]) < 0.1 * (moving[1] - moving[0])


def test_optimal_static_formation_2d_three_sensors():
    dish = ParabolicDish(dims=2)
    noise = ProbeNoise(peak_snr_db=30.0)
    form = optimal_static_formation(dish, noise, 3)
    assert form.shape == (3, 2)
    assert np.linalg.norm(form.mean(axis=0)) < 0.05  # centred on the nominal direction
    radii = np.linalg.norm(form, axis=1)
    assert np.ptp(radii) < 0.05 * radii.mean()  # a regular triangle
    best = crb_rmse_deg(dish, noise, form, np.zeros(2))
    ang = 2 * np.pi * np.arange(3) / 3
    for r in (0.3, 2.5):
        naive = r * np.stack([np.cos(ang), np.sin(ang)], -1)
        assert best < crb_rmse_deg(dish, noise, naive, np.zeros(2))
    line = np.array([[-1.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    assert best < crb_rmse_deg(dish, noise, line, np.zeros(2))


# ------------------------------------------------------------------ calibrated reference level
def test_a_known_level_lets_two_probes_fix_a_2d_depointing():
    dish, noise = ParabolicDish(dims=2), ProbeNoise(peak_snr_db=30.0)
    pair = np.array([[1.2, 0.0], [0.0, 1.2]])  # at right angles around the beam
    beam = np.array([0.15, -0.2])
    assert np.isinf(crb_rmse_deg(dish, noise, pair, beam))  # unknown level: 3 unknowns, 2 powers
    known = float(crb_rmse_deg(dish, noise, pair, beam, known_offset=True))
    assert np.isfinite(known) and known < 0.3
    # with more probes than unknowns, knowing the level still helps: the bound can only drop
    tri = np.array([[1.0, 0.0], [-0.5, 0.87], [-0.5, -0.87]])
    assert crb_rmse_deg(dish, noise, tri, beam, known_offset=True) < crb_rmse_deg(dish, noise, tri, beam)
    # the matcher with a known level finds the beam exactly from noiseless powers of the two probes;
    # with an unknown level a whole line of candidates matches as well
    grid_beam = np.array([[0.15, -0.2]])
    powers = dish.gain_db(pair[None], grid_beam[:, None, :])
    prior = np.zeros((1, 2))
    known_est = PatternMatcher(dish, search_halfwidth_deg=1.0, known_offset=True).estimate(pair[None], powers, prior)
    np.testing.assert_allclose(known_est, grid_beam, atol=1e-9)
    near = {}
    for known_offset in (False, True):
        m = PatternMatcher(dish, search_halfwidth_deg=1.0, known_offset=known_offset)
        cand = m.candidates(prior)
        good = m.costs(pair[None], powers, cand)[0] < 0.01  # within 0.1 dB RMS of the measured powers
        near[known_offset] = np.linalg.norm(cand[0, good] - grid_beam, axis=1)
    assert near[False].max() > 0.5 and near[True].max() < 0.1


def test_the_crb_formation_with_a_known_level_puts_two_probes_at_right_angles():
    dish, noise = ParabolicDish(dims=2), ProbeNoise(peak_snr_db=30.0)
    form = optimal_static_formation(dish, noise, 2, known_offset=True)
    assert np.isfinite(crb_rmse_deg(dish, noise, form, np.zeros(2), known_offset=True))
    u = form / np.linalg.norm(form, axis=1, keepdims=True)
    assert abs(float(u[0] @ u[1])) < 0.1  # the beam sees the two probes at ~90 degrees
