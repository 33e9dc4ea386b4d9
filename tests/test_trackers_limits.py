"""The model-based limits (physics/trackers/vehicle_imm.py, ship_oscillators.py) on cases with a known answer."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from rllib_depoint.physics.trackers.kalman import LinearKalmanTracker
from rllib_depoint.physics.trackers.models import random_acceleration
from rllib_depoint.physics.trackers.registry import LIMITS, build_tracker, candidates
from rllib_depoint.physics.trackers.ship_oscillators import ShipOscillatorTracker
from rllib_depoint.physics.trackers.vehicle_imm import (
    VehicleIMMTracker,
    _augmented,
    vehicle_chain,
    vehicle_modes,
)
from rllib_depoint.physics.vehicle import (
    LandVehicleMotion,
    ShipMotion,
    TrackingLoop,
    attitude_matrix,
    draws_needed,
    moment_matched_motion,
)

LOOP_1 = TrackingLoop(order=1, bandwidth_hz=3.0, step_s=0.1)


def _land(**kw) -> LandVehicleMotion:
    base = dict(dims=1, step_s=0.1, los_azimuth_deg=90.0, los_elevation_deg=30.0, axis=0, loop=LOOP_1,
                bump_amplitude_deg=0.8)
    return LandVehicleMotion(**{**base, **kw})


def _run(tracker, z, var):
    tracker.reset(z.shape[0])
    out = np.empty_like(z)
    for t in range(z.shape[1]):  # a loop over time: each step needs the previous one
        tracker.update(z[:, t], var)
        out[:, t] = tracker.angle_deg
    return out


def _simulate(model, episodes, length, seed):
    rng = np.random.default_rng(seed)
    n_u, n_n = draws_needed(model, length)
    return model.trajectories(rng.random((episodes, n_u)), rng.standard_normal((episodes, n_n)), length)


def test_vehicle_chain_reproduces_the_simulated_turn_and_bump():
    """The linear chain the IMM filters is the simulation's: a turn and a bump through the steering lag,
    the suspension and the loop, to 1e-12."""
    v = _land()
    chain, _ = vehicle_chain(v)
    n = 300
    rc, kick = np.zeros(n), np.zeros(n)
    rc[100:140], kick[200] = 15.0, 0.5
    p = np.exp(-v.step_s / v.steering_time_s)
    m = attitude_matrix(v.los_azimuth_deg, v.los_elevation_deg)[0]
    yaw = np.cumsum(lfilter([1 - p], [1, -p], rc)) * v.step_s
    b, a = v._suspension()
    truth = v.loop.residual((m[2] * yaw + m[1] * lfilter(b, a, kick))[:, None], axis=0)[:, 0]
    s, out = np.zeros(chain[0].shape[0] + 2), []
    for t in range(n):  # the augmented state (angle, rc, x): the kick of step t is x[t+1]'s noise
        out.append(s[0])
        a_t, c_t, _ = _augmented(chain, rc[t + 1] if t + 1 < n else 0.0, 0.0)
        s = a_t @ s + c_t
        s[2:] += chain[1][:, 1] * kick[t] * m[1]
        s[0] += chain[2][0] @ chain[1][:, 1] * kick[t] * m[1]
    assert np.abs(np.array(out) - truth).max() < 1e-12 * max(1.0, np.abs(truth).max())


def test_single_vehicle_mode_is_the_exact_model_kalman_filter():
    """No turns, the bumps' kicks Gaussian every step: one mode, and the vehicle IMM is that mode's Kalman
    filter to 1e-9."""
    v = _land(turns_per_min=0.0)
    models, transition, _ = vehicle_modes(v, bump_modes=False)
    assert len(models) == 1 and transition.shape == (1, 1)
    imm = VehicleIMMTracker(v, 8, bump_modes=False)
    kf = LinearKalmanTracker(models[0], 1, 8, gate_probability=None)
    x = _simulate(v, 8, 300, seed=3)
    z = x + 0.02 * np.random.default_rng(4).standard_normal(x.shape)
    np.testing.assert_allclose(_run(imm, z, 0.02**2), _run(kf, z, 0.02**2), atol=1e-9, rtol=0)


def test_vehicle_imm_beats_the_random_acceleration_kalman_filter_on_vehicle_motion():
    v = _land()
    length, episodes, sd = 600, 24, 0.02
    x = _simulate(v, episodes, length, seed=0)
    z = x + sd * np.random.default_rng(1).standard_normal(x.shape)
    imm = _run(VehicleIMMTracker(v, episodes), z, sd**2)
    kf = _run(LinearKalmanTracker(random_acceleration(moment_matched_motion(v, length)), 1, episodes), z, sd**2)
    rmse = lambda est: float(np.sqrt(np.mean((est - x)[:, 50:] ** 2)))  # noqa: E731
    assert rmse(imm) < 0.6 * rmse(kf)
    assert rmse(imm) < sd  # better than the raw match too


def _ship(components: int) -> ShipMotion:
    return ShipMotion(dims=2, step_s=0.1, los_azimuth_deg=45.0, los_elevation_deg=30.0,
                      loop=TrackingLoop(order=2, bandwidth_hz=0.3, damping=0.7, step_s=0.1),
                      roll_amplitude_deg=12.0, pitch_amplitude_deg=4.0, components=components,
                      period_spread=0.15)


def test_oscillator_filter_tracks_a_sinusoid_at_a_band_frequency():
    """A regular sea (one sinusoid per degree of freedom, at the band's nominal period): the oscillator
    filter's error is far below the moment-matched random-acceleration Kalman filter's with the same
    match noise, and below the match's own."""
    ship, length, episodes, sd = _ship(1), 500, 8, 0.05
    x = _simulate(ship, episodes, length, seed=0)
    z = x + sd * np.random.default_rng(1).standard_normal(x.shape)
    osc = _run(ShipOscillatorTracker(ship, episodes), z, sd**2)
    kf = _run(LinearKalmanTracker(random_acceleration(moment_matched_motion(ship, length)), 2, episodes), z,
              sd**2)
    rmse = lambda est: float(np.sqrt(np.mean((est - x)[:, 100:] ** 2)))  # noqa: E731
    assert rmse(osc) < 0.3 * rmse(kf)
    assert rmse(osc) < 0.3 * sd


def test_limits_take_the_scenario_not_a_grid():
    assert set(LIMITS) >= {"vehicle_imm", "ship_oscillators"}
    with pytest.raises(ValueError, match="not tuned"):
        candidates("vehicle_imm")
    motion = moment_matched_motion(_land(), 200)
    with pytest.raises(ValueError, match="land vehicle"):
        build_tracker("vehicle_imm", motion, 2, {})
    assert isinstance(build_tracker("vehicle_imm", motion, 2, {"vehicle": _land()}), VehicleIMMTracker)


def test_evaluate_flies_the_limits_by_name_and_refuses_them_where_the_scenario_has_no_vehicle():
    """``depoint evaluate --baselines vehicle_imm``: the limit is a condition built from the scenario's own
    vehicle model; on a scenario without one (random acceleration) the name is refused, naming the field."""
    from rllib_depoint.env.batched import BatchedDepointEnv
    from rllib_depoint.env.config import load_scenario, with_step_actions
    from rllib_depoint.errors import UserInputError
    from rllib_depoint.evaluation.conditions import classical_conditions
    from rllib_depoint.resources import shipped_path

    land = BatchedDepointEnv(with_step_actions(load_scenario(shipped_path("scenario", "land_1d"), setting="project")),
                             num_envs=2)
    (cond,) = classical_conditions(land, ("vehicle_imm",))
    assert cond.key == "vehicle_imm" and "model-based limit" in cond.label
    assert isinstance(cond.controller.filter, VehicleIMMTracker)
    dish = BatchedDepointEnv(with_step_actions(load_scenario(shipped_path("scenario", "parabolic_1d"),
                                                      setting="project")), num_envs=2)
    with pytest.raises(UserInputError, match="motion.kind"):
        classical_conditions(dish, ("vehicle_imm",))
    ship = BatchedDepointEnv(with_step_actions(load_scenario(shipped_path("scenario", "ship_2d"), setting="project")),
                             num_envs=2)
    # the wrong vehicle for the limit: refused up front, naming the limit's vehicle and the allowed pairs
    with pytest.raises(UserInputError, match=r"vehicle_imm models a LandVehicleMotion scenario.*ShipMotion"):
        classical_conditions(ship, ("vehicle_imm",))
    (cond,) = classical_conditions(ship, ("ship_oscillators",))
    assert "model-based limit" in cond.label
