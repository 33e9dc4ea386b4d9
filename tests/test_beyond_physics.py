"""Physics beyond the paper (issue 10): satellite passes and the moving frame, real-UAV kinematics and
gusts, vehicle-driven de-pointing through a tracking loop, and a planar ESA over its scan range."""

from __future__ import annotations

import math
from datetime import datetime, timezone

import numpy as np
import pytest

from rllib_depoint.physics.esa_scan import SteeredPlanarArray
from rllib_depoint.physics.orbit import (
    EARTH_RADIUS_M,
    EARTH_ROTATION_RAD_S,
    MU_EARTH_M3_S2,
    CircularOrbit,
    MovingFrame,
    TLEOrbit,
    azel_deg,
    circular_tle,
    find_culmination_s,
    pass_vectors_enu,
    scan_vectors,
    site_ecef_m,
    zenith_rate_deg_s,
)
from rllib_depoint.physics.patterns import half_power_beamwidth_deg
from rllib_depoint.physics.uav import GustModel, UAVKinematics, deg_to_metres, metres_to_deg
from rllib_depoint.physics.vehicle import (
    LandVehicleMotion,
    ShipMotion,
    TrackingLoop,
    attitude_matrix,
    draws_needed,
    moment_matched_motion,
)


def _los_rate_deg_s(orbit, lat, lon, t0, h=0.05, ellipsoid=False):
    v = pass_vectors_enu(orbit, lat, lon, np.array([t0 - h, t0 + h]), ellipsoid=ellipsoid)
    return math.degrees(math.atan2(np.linalg.norm(np.cross(v[0], v[1])), v[0].dot(v[1]))) / (2 * h)


# ----------------------------------------------------------------------------------------- orbits
@pytest.mark.parametrize("altitude_km, expected", [(550, 0.79), (1200, 0.35), (8062, 0.037)])
def test_zenith_rate_without_earth_rotation_is_v_over_h(altitude_km, expected):
    h = altitude_km * 1e3
    formula = math.degrees(math.sqrt(MU_EARTH_M3_S2 / (EARTH_RADIUS_M + h)) / h)
    assert zenith_rate_deg_s(h) == pytest.approx(formula, rel=1e-12)
    assert formula == pytest.approx(expected, rel=0.02)  # the figures
    orbit = CircularOrbit(h, inclination_deg=53.0, arg_latitude_deg=20.0, earth_rotation=False)
    lat, lon = orbit.overhead_site_deg(0.0)
    assert azel_deg(pass_vectors_enu(orbit, lat, lon, np.array([0.0])))[0, 1] == pytest.approx(90.0, abs=1e-6)
    # the propagated pass, differentiated numerically through the zenith
    assert _los_rate_deg_s(orbit, lat, lon, 0.0) == pytest.approx(formula, rel=1e-5)


@pytest.mark.parametrize("altitude_km", [550, 1200, 8062])
@pytest.mark.parametrize("arg_latitude_deg", [20.0, 160.0])  # ascending and descending passes
def test_zenith_rate_with_earth_rotation_is_the_earth_fixed_speed_over_h(altitude_km, arg_latitude_deg):
    h = altitude_km * 1e3
    orbit = CircularOrbit(h, inclination_deg=53.0, arg_latitude_deg=arg_latitude_deg, earth_rotation=True)
    lat, lon = orbit.overhead_site_deg(0.0)
    # the exact expression: |v_eci - omega_E x r| / h at the zenith
    r = orbit.eci_m(np.array([-0.5, 0.0, 0.5]))
    v_eci = r[2] - r[0]
    v_rel = v_eci - np.cross([0.0, 0.0, EARTH_ROTATION_RAD_S], r[1])
    exact = math.degrees(np.linalg.norm(v_rel) / h)
    assert _los_rate_deg_s(orbit, lat, lon, 0.0) == pytest.approx(exact, rel=1e-5)
    assert zenith_rate_deg_s(h, 53.0, lat, earth_rotation=True, ascending=arg_latitude_deg < 90) == \
        pytest.approx(exact, rel=1e-5)
    # the Earth turning under a prograde orbit slows the pass by a few percent
    assert exact < zenith_rate_deg_s(h)


def test_a_tle_propagated_with_sgp4_gives_the_same_pass():
    epoch = datetime(2026, 12, 14, 12, 0, tzinfo=timezone.utc)
    orbit = CircularOrbit(550e3, 53.0, 0.0, 20.0)
    line1, line2 = circular_tle(orbit, epoch)
    assert len(line1) == len(line2) == 69
    tle = TLEOrbit(line1, line2, epoch)
    # the TLE's mean elements put the satellite within ~10 km of the Keplerian circle (J2 short-period terms)
    gap = np.linalg.norm(tle.ecef_m(np.array([0.0, 60.0])) - orbit.ecef_m(np.array([0.0, 60.0])), axis=-1)
    assert np.all(gap < 20e3)
    lat, lon = orbit.overhead_site_deg(0.0)
    site = site_ecef_m(lat, lon, 0.0, ellipsoid=True)
    t0 = find_culmination_s(tle, site, lat, lon, search_s=3600.0)
    assert abs(t0) < 5.0
    el = azel_deg(pass_vectors_enu(tle, lat, lon, np.array([t0]), ellipsoid=True))[0, 1]
    assert el > 88.0
    assert _los_rate_deg_s(tle, lat, lon, t0, ellipsoid=True) == pytest.approx(
        _los_rate_deg_s(orbit, lat, lon, 0.0), rel=0.02)


def test_moving_frame_is_transported_and_measures_the_track_step():
    orbit = CircularOrbit(550e3, 53.0, 0.0, 20.0)
    lat, lon = orbit.overhead_site_deg(0.0)
    c = pass_vectors_enu(orbit, lat, lon, (np.arange(1001) - 500) * 0.1)
    f = MovingFrame(c, 0.1)
    for k in (0, 500, 1000):  # orthonormal tangent frames
        basis = np.stack([f.c[k], f.e0[k], f.e1[k]])
        np.testing.assert_allclose(basis @ basis.T, np.eye(3), atol=1e-12)
    # the step's length is the angle between consecutive commanded directions; a pass is nearly a great
    # circle through the zenith, so the frame's axis 0 stays along-track
    ang = np.degrees(np.arccos(np.clip(np.einsum("ti,ti->t", c[:-1], c[1:]), -1, 1)))
    np.testing.assert_allclose(np.linalg.norm(f.step_deg, axis=-1), ang, rtol=1e-6, atol=1e-9)
    assert np.all(np.abs(f.step_deg[:, 1]) < 0.01 * np.abs(f.step_deg[:, 0]))
    assert f.rate_deg_s.max() == pytest.approx(zenith_rate_deg_s(550e3, 53.0, lat, earth_rotation=True), rel=1e-3)
    # offsets <-> directions round trip
    x = np.random.default_rng(0).uniform(-5, 5, (50, 2))
    np.testing.assert_allclose(f.vectors_to_offsets(f.offsets_to_vectors(x, 300), 300), x, atol=1e-9)
    # a physically fixed direction drifts backwards in the frame by the track's step
    fixed = f.offsets_to_vectors(np.array([0.3, -0.2]), 400)
    drift = f.vectors_to_offsets(fixed, 401) - np.array([0.3, -0.2])
    np.testing.assert_allclose(drift, -f.step_deg[400], atol=2e-5)


def test_scan_profile_is_a_constant_rate_great_circle():
    c = scan_vectors([-50.0, 0.0], [50.0, 0.0], 1001)
    f = MovingFrame(c, 0.1)
    np.testing.assert_allclose(f.step_deg[:, 0], 0.1, rtol=1e-9)
    np.testing.assert_allclose(f.step_deg[:, 1], 0.0, atol=1e-12)


# ---------------------------------------------------------------------------------------- UAVs
def test_uav_speed_and_acceleration_limits_are_never_exceeded():
    k = UAVKinematics(range_m=60.0, max_speed_m_s=2.0, max_accel_m_s2=1.5, step_s=0.1)
    assert k.max_speed_deg_s == pytest.approx(math.degrees(2.0 / 60.0))
    assert deg_to_metres(metres_to_deg(1.7, 60.0), 60.0) == pytest.approx(1.7)
    rng = np.random.default_rng(1)
    pos = rng.uniform(-3, 3, (64, 3, 2))
    vel = np.zeros_like(pos)
    track = np.array([0.06, -0.01])  # the commanded direction moves 0.6 deg/s: it takes part of the budget
    speeds, accels = [], []
    for t in range(600):
        # wild requests: far targets, reversals, zero
        request = rng.choice([0.0, 1.0, 10.0]) * rng.standard_normal(pos.shape) if t % 50 < 40 else -pos
        new_pos, new_vel = k.fly(pos, vel, request, track)
        # the physical displacement is the velocity's (the frame's motion included)
        np.testing.assert_allclose(new_pos - pos + track, new_vel * k.step_s, atol=1e-12)
        speeds.append(np.linalg.norm(new_vel, axis=-1))
        accels.append(np.linalg.norm(new_vel - vel, axis=-1) / k.step_s)
        pos, vel = new_pos, new_vel
    tol = 1 + 1e-9
    assert np.max(speeds) <= k.max_speed_deg_s * tol and np.max(accels) <= k.max_accel_deg_s2 * tol
    assert np.max(speeds) > 0.99 * k.max_speed_deg_s and np.max(accels) > 0.99 * k.max_accel_deg_s2  # both bind


def test_uav_reaches_and_holds_a_target_on_a_moving_track_without_overshoot():
    k = UAVKinematics(range_m=100.0, max_speed_m_s=3.0, max_accel_m_s2=2.0, step_s=0.1)
    track = np.array([0.05])
    pos, vel = np.array([[[0.0]]]), np.broadcast_to(track / 0.1, (1, 1, 1)).copy()
    xs = []
    for _ in range(300):
        pos, vel = k.fly(pos, vel, 2.0 - pos, track)
        xs.append(pos.item())
    xs = np.array(xs)
    assert xs.max() <= 2.0 + 0.02  # brakes in time
    assert abs(xs[-1] - 2.0) < 1e-6 and np.allclose(vel, track / 0.1)  # holds it, flying the track


def test_gust_displacement_is_a_stationary_first_order_gauss_markov_process():
    g = GustModel(rms_m=0.2, time_constant_s=1.5, step_s=0.1)
    x = g.displacements_m(np.random.default_rng(2).standard_normal((400, 1500, 2, 2)))
    assert x.mean() == pytest.approx(0.0, abs=0.01)
    # stationary from the first step: the RMS at k = 0 and over the episode are the configured one
    assert np.std(x[:, 0]) == pytest.approx(0.2, rel=0.05)
    assert np.std(x) == pytest.approx(0.2, rel=0.03)
    for lag in (1, 5, 15):
        rho = np.mean(x[:, lag:] * x[:, :-lag]) / np.mean(x * x)
        assert rho == pytest.approx(math.exp(-lag * 0.1 / 1.5), abs=0.02)
    np.testing.assert_allclose(g.displacements_deg(np.ones((3, 1, 1)), 50.0),
                               np.degrees(g.displacements_m(np.ones((3, 1, 1))) / 50.0))


# ------------------------------------------------------------------------------------ vehicles
@pytest.mark.parametrize("order", [1, 2])
def test_tracking_loop_leaves_its_error_gain_of_a_sinusoid(order):
    loop = TrackingLoop(order=order, bandwidth_hz=0.5, damping=0.7, step_s=0.1)
    t = np.arange(24000) * 0.1
    for f in (0.05, 0.1, 0.2):  # (the bilinear transform's frequency warping is < 1% up to 0.2 Hz)
        out = loop.residual(np.sin(2 * np.pi * f * t)[None, :, None], axis=1)[0, 4000:, 0]
        tt = t[4000:]  # an integer number of periods: the amplitude by projection on sin and cos
        amp = 2.0 * np.hypot(np.mean(out * np.sin(2 * np.pi * f * tt)), np.mean(out * np.cos(2 * np.pi * f * tt)))
        assert amp == pytest.approx(loop.error_gain(f), rel=0.01)
    assert loop.error_gain(1e-4) < 1e-3  # the loop removes slow disturbances


def test_ship_roll_and_pitch_amplitude_and_period():
    ship = ShipMotion(dims=2, step_s=0.1, los_azimuth_deg=45.0, los_elevation_deg=30.0,
                      loop=TrackingLoop(order=2, bandwidth_hz=0.3, damping=0.7), roll_amplitude_deg=12.0,
                      roll_period_s=10.0, pitch_amplitude_deg=0.0, pitch_period_s=6.0, burn_in_s=120.0)
    x = ship.trajectories(np.random.default_rng(3).random((8, ship.n_uniform)), None, 3000)
    expected = ship.steady_amplitude_deg()[:, 0]  # roll only: |M| * 12 deg * |E(j w_roll)|
    assert np.all(expected > 0.1)
    np.testing.assert_allclose(np.max(np.abs(x), axis=1), np.broadcast_to(expected, (8, 2)), rtol=0.01)
    # the period: the spectrum's peak lies at the roll frequency on both axes
    spec = np.abs(np.fft.rfft(x - x.mean(axis=1, keepdims=True), axis=1)).mean(axis=0)
    freq = np.fft.rfftfreq(x.shape[1], 0.1)
    assert freq[np.argmax(spec, axis=0)] == pytest.approx(np.array([0.1, 0.1]), abs=0.002)
    # the phases are random per episode
    assert np.std(x[:, 0, 0]) > 0.2 * expected[0]
    # an irregular sea keeps the RMS of the regular one
    irregular = ShipMotion(**{**ship.__dict__, "components": 4, "loop": TrackingLoop(order=1, bandwidth_hz=1e-6)})
    a = irregular.attitude_deg(np.random.default_rng(4).random((200, irregular.n_uniform)), 2000)[..., 0]
    assert np.sqrt(np.mean(a**2)) == pytest.approx(12.0 / math.sqrt(2), rel=0.05)


def test_attitude_matrix_maps_yaw_to_cross_elevation():
    m = attitude_matrix(30.0, 40.0)
    assert m[0, 2] == pytest.approx(math.cos(math.radians(40.0))) and m[1, 2] == pytest.approx(0.0, abs=1e-12)
    # a beam abeam at the horizon: roll tilts it in elevation only
    m = attitude_matrix(90.0, 0.0)
    assert abs(m[1, 0]) == pytest.approx(1.0) and m[0, 0] == pytest.approx(0.0, abs=1e-12)


def test_land_vehicle_turns_lag_a_type1_loop_by_rate_over_bandwidth():
    loop = TrackingLoop(order=1, bandwidth_hz=2.0, step_s=0.1)
    car = LandVehicleMotion(dims=2, step_s=0.1, los_azimuth_deg=90.0, los_elevation_deg=30.0, loop=loop,
                            turns_per_min=3.0, turn_rate_deg_s=10.0, turn_duration_s=8.0, steering_time_s=0.2,
                            bumps_per_s=0.0)
    n_u, n_n = draws_needed(car, 2000)
    x = car.trajectories(np.random.default_rng(5).random((50, n_u)), np.zeros((50, n_n)), 2000)
    lag = 10.0 * math.cos(math.radians(30.0)) / (2 * math.pi * 2.0)  # steady error of a ramp, cross-elevation
    cross = np.abs(x[..., 0])
    assert np.max(cross) == pytest.approx(lag, rel=0.03)  # one turn at a time: its steady lag
    assert np.mean(cross > 0.9 * lag) > 0.05  # turning part of the time ...
    assert np.mean(cross < 0.05 * lag) > 0.3  # ... and driving straight the rest
    assert np.max(np.abs(x[..., 1])) < 1e-9  # no bumps: nothing in elevation


def test_land_vehicle_bumps_arrive_as_a_poisson_process():
    car = LandVehicleMotion(dims=2, turns_per_min=0.0, bumps_per_s=0.5, bump_amplitude_deg=1.0,
                            loop=TrackingLoop(order=1, bandwidth_hz=1e-6), burn_in_s=0.0)
    n_u, n_n = draws_needed(car, 1000)
    rng = np.random.default_rng(6)
    att = car.attitude_deg(rng.random((400, n_u)), rng.standard_normal((400, n_n)), 1000)
    peaks = np.abs(att[..., :2]).max(axis=-1)
    # bump onsets: steps where the suspension starts from rest (roughly: the count of kicks is Poisson)
    assert np.mean(np.abs(att[..., :2]).max(axis=(1, 2))) > 0.5
    assert peaks.max() < 6.0
    tracker = moment_matched_motion(car, 1000)
    assert tracker.rms_deg > 0 and 0 < tracker.natural_freq_hz * 2 * math.pi * 0.1 < 2


# ----------------------------------------------------------------------------------- steered ESA
@pytest.mark.parametrize("q", [0.65, 1.0])
def test_esa_scan_loss_is_the_element_amplitude_cos_q(q):
    array = SteeredPlanarArray(n_x=24, n_y=24, element_exponent_q=q)
    for scan in (0.0, 30.0, 50.0):
        f = MovingFrame(scan_vectors([scan, 0.0], [scan + 1.0, 0.0], 2), 0.1)
        view = array.view(f.c[0], f.e0[0], f.e1[0])
        assert view.scan_angle_deg == pytest.approx(scan, abs=1e-9)
        peak = view.gain_db(np.zeros((1, 2)), np.zeros(2))[0]
        assert peak == pytest.approx(20.0 * q * math.log10(math.cos(math.radians(scan))), abs=1e-9)


def test_esa_beam_broadens_as_one_over_cos_scan_in_the_scan_plane():
    array = SteeredPlanarArray(n_x=24, n_y=24, element_exponent_q=0.0)  # isotropic elements: the AF alone

    def hpbw(view, axis):
        def cut(t):
            d = np.zeros(t.shape + (2,))
            d[..., axis] = t
            return view.gain_db(d, np.zeros(2))
        return half_power_beamwidth_deg(cut, max_deg=20.0)

    f0 = MovingFrame(scan_vectors([0.0, 0.0], [1.0, 0.0], 2), 0.1)
    broad = array.view(f0.c[0], f0.e0[0], f0.e1[0])
    for scan in (30.0, 50.0):
        f = MovingFrame(scan_vectors([scan, 0.0], [scan + 1.0, 0.0], 2), 0.1)
        view = array.view(f.c[0], f.e0[0], f.e1[0])
        ratio = hpbw(view, 0) / hpbw(broad, 0)
        assert ratio == pytest.approx(1.0 / math.cos(math.radians(scan)), rel=0.02)
        assert hpbw(view, 1) == pytest.approx(hpbw(broad, 1), rel=0.02)  # across the scan plane: unchanged
