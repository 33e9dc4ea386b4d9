"""The scanning formation of the Bayes filter (evaluation.bayes_scan): the CRB pair rotates about the
filter's prediction by the set angle per step; at 0 it is the Kalman controller's formation exactly."""

import numpy as np
import pytest

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.config import with_step_actions
from rllib_depoint.evaluation.bayes_scan import (
    RADIUS_KEY,
    ROTATION_KEY,
    SCAN_RADIUS_SCALES,
    SCAN_RATES_DEG,
    ScanningBayesController,
    rotated,
    scan_candidates,
    scan_controller,
    scan_label,
    split_scan_params,
)
from rllib_depoint.evaluation.rollout import run_episodes
from rllib_depoint.evaluation.tracker_baselines import TrackerController

PARAMS = {"q_scale": 4.0, "level_memory": 1.0, "n_particles": 300}


@pytest.fixture(scope="module")
def env():
    cfg = with_step_actions(load_scenario("rllib_depoint/configs/env/parabolic_2d.yaml", setting="project",
                                          n_uavs=2, **{"episode.length": 40, "reward.start_step": 10}))
    return BatchedDepointEnv(cfg, num_envs=2)


def test_rotation_keeps_the_pair_and_turns_it():
    pair = np.array([[0.6, 0.0], [-0.6, 0.0]])
    quarter = rotated(pair, 90.0)
    np.testing.assert_allclose(quarter, [[0.0, 0.6], [0.0, -0.6]], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(rotated(pair, 33.0), axis=1), 0.6)
    np.testing.assert_allclose(rotated(rotated(pair, 20.0), -20.0), pair, atol=1e-12)


def test_zero_rotation_is_the_kalman_formation_of_the_bayes_filter(env):
    a = run_episodes(env, TrackerController(env, "bayes_powers", PARAMS), 2, seed=123, with_crb=False,
                     with_kalman=False)
    b = run_episodes(env, ScanningBayesController(env, PARAMS, rotation_deg_per_step=0.0), 2, seed=123,
                     with_crb=False, with_kalman=False)
    np.testing.assert_array_equal(a.own_rmse_deg, b.own_rmse_deg)


def test_the_formation_turns_by_the_rate_around_the_prediction(env):
    ctl = ScanningBayesController(env, PARAMS, rotation_deg_per_step=3.0)
    obs = env.reset(episode_seeds=np.array([5, 6]), positions_deg=ctl.initial_positions_deg(env))
    ctl.reset(env)
    base = ctl.formation_at(0)
    step = env.cfg.geometry.max_step_deg
    for k in range(12):
        action = ctl.act(obs, env)
        want = ctl.filter.prior_angle_deg[:, None, :] + rotated(base, 3.0 * (k + 1))[None]
        np.testing.assert_allclose(action, np.clip((want - env.positions) / step, -1, 1))
        obs, *_ = env.step(action)
    # where the last move was not clipped the UAVs are where they were sent: the pair's axis has turned
    # by 3 deg per step (12 steps)
    free = np.all(np.abs(action) < 1, axis=(1, 2))
    assert free.any()
    axis = env.positions[:, 0] - env.positions[:, 1]
    turned = np.degrees(np.arctan2(axis[:, 1], axis[:, 0]) - np.arctan2(*(base[0] - base[1])[::-1]))
    np.testing.assert_allclose(((turned + 180) % 360 - 180)[free], 36.0, atol=1e-6)
    # and a new batch starts from the unrotated pair
    np.testing.assert_array_equal(ctl.initial_positions_deg(env), base)


def test_a_1d_scenario_is_refused():
    cfg = with_step_actions(load_scenario("rllib_depoint/configs/env/parabolic_1d.yaml", setting="project",
                                          n_uavs=2, **{"episode.length": 20, "reward.start_step": 5}))
    with pytest.raises(ValueError, match="2D"):
        ScanningBayesController(BatchedDepointEnv(cfg, num_envs=1), PARAMS)


def test_the_radius_scales_the_pair_about_the_prediction(env):
    crb = ScanningBayesController(env, PARAMS, rotation_deg_per_step=3.0)
    wide = scan_controller(env, {**PARAMS, ROTATION_KEY: 3.0, RADIUS_KEY: 2.5})
    assert wide.radius_scale == 2.5 and wide.rotation_deg_per_step == 3.0
    for k in (0, 1, 7):
        np.testing.assert_allclose(wide.formation_at(k), 2.5 * crb.formation_at(k), atol=1e-12)
    np.testing.assert_allclose(wide.initial_positions_deg(env), 2.5 * crb.initial_positions_deg(env), atol=1e-12)
    # the pair stays centred on the prediction: only its distance from it changes
    np.testing.assert_allclose(wide.formation_at(3).mean(axis=0), crb.formation_at(3).mean(axis=0) * 2.5,
                               atol=1e-12)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="radius_scale"):
            ScanningBayesController(env, PARAMS, 3.0, radius_scale=bad)


def test_the_candidates_and_records_of_a_scan():
    grid = scan_candidates(PARAMS)
    pairs = [(c[ROTATION_KEY], c[RADIUS_KEY]) for c in grid]
    # no rotation: the Kalman controller's pair only; every rotation at every radius
    assert pairs == [(0.0, 1.0)] + [(r, k) for r in SCAN_RATES_DEG if r for k in SCAN_RADIUS_SCALES]
    assert all({k: v for k, v in c.items() if k not in (ROTATION_KEY, RADIUS_KEY)} == PARAMS for c in grid)
    assert split_scan_params({**PARAMS, ROTATION_KEY: 11.459, RADIUS_KEY: 3.0}) == (PARAMS, 11.459, 3.0)
    # a record written before the radius was tuned flies the CRB pair's
    assert split_scan_params({**PARAMS, ROTATION_KEY: 11.459}) == (PARAMS, 11.459, 1.0)
    assert scan_label({ROTATION_KEY: 11.459}) == "rotating 11.459 deg per step"
    assert scan_label({ROTATION_KEY: 11.459, RADIUS_KEY: 3.0}) == "rotating 11.459 deg per step, 3x the CRB pair's radius"
