"""``action.mode``: step (the paper's displacements) and offset (formation relative to the measurement)."""

import numpy as np
import pytest
import torch

from rllib_depoint.env import BatchedDepointEnv, load_scenario, obs_layout
from rllib_depoint.errors import ConfigError
from rllib_depoint.evaluation.controllers import FollowController, crb_optimal_formation
from rllib_depoint.evaluation.rollout import run_episodes
from rllib_depoint.policies.nets import GRUEstimator, StateFeaturizer

OFFSET = {"action.mode": "offset", "observation.include_estimate": True}


def test_offset_mode_needs_the_estimate_in_the_observation():
    with pytest.raises(ConfigError) as err:
        load_scenario("env/parabolic_2d.yaml", **{"action.mode": "offset"})
    assert "observation.include_estimate" in str(err.value) and "step" in str(err.value)
    with pytest.raises(ConfigError) as err:
        load_scenario("env/parabolic_2d.yaml", **{"action.mode": "jump"})
    assert "'step'" in str(err.value) and "'offset'" in str(err.value)


def test_offset_actions_head_for_mean_free_offsets_around_the_measurement_within_the_step_limit():
    cfg = load_scenario("env/parabolic_2d.yaml", **OFFSET, **{"episode.length": 200})
    g = cfg.geometry
    env = BatchedDepointEnv(cfg, num_envs=4, seed=3)
    env.reset()
    a = np.random.default_rng(0).uniform(-1, 1, size=(4, 3, 2))
    off = a * cfg.action.offset_range_deg
    off -= off.mean(axis=1, keepdims=True)
    for _ in range(150):
        before, est = env.positions.copy(), env.estimate.copy()
        env.step(a)
        step = np.clip(est[:, None, :] + off - before, -g.max_step_deg, g.max_step_deg)
        np.testing.assert_allclose(env.positions, np.clip(before + step, -g.area_halfwidth_deg, g.area_halfwidth_deg))


def test_a_constant_crb_formation_in_offset_mode_measures_like_the_follow_baseline():
    """Offset actions equal to the CRB-optimal shape: no learning, and already near the classical baseline."""
    cfg = load_scenario("env/parabolic_2d.yaml", **OFFSET, **{"episode.length": 300})
    env = BatchedDepointEnv(cfg, num_envs=8)
    shape = crb_optimal_formation(env, prior_rms_deg=0.0)
    shape -= shape.mean(axis=0)

    class Shape:
        def initial_positions_deg(self, env):
            return None  # random start, as a policy

        def reset(self, env):
            pass

        def act(self, obs, env):
            return np.broadcast_to(shape / cfg.action.offset_range_deg, (env.num_envs, 3, 2))

    step_cfg = load_scenario("env/parabolic_2d.yaml", **{"episode.length": 300})
    step_env = BatchedDepointEnv(step_cfg, num_envs=8)
    ours = run_episodes(env, Shape(), 8, with_crb=False).rmse_deg.mean()
    follow = run_episodes(step_env, FollowController(step_env), 8, with_crb=False).rmse_deg.mean()
    assert ours < 1.5 * follow and ours < 0.1


def test_gru_on_the_matcher_estimate_starts_as_that_estimate():
    cfg = load_scenario("env/parabolic_2d.yaml", **OFFSET)
    net_lay = obs_layout(cfg)
    env = BatchedDepointEnv(cfg, num_envs=16, seed=0)
    obs = env.reset()
    for _ in range(10):
        obs, _, _, info = env.step(np.zeros((16, 3, 2)))
    obs_t = torch.as_tensor(obs)
    gru = GRUEstimator(net_lay, hidden=8)
    gru.fit_normalizer(obs_t, torch.as_tensor(info["depointing_deg"], dtype=torch.float32))
    est = gru(obs_t)
    np.testing.assert_allclose(est[:, -1].detach().numpy(), info["estimate_deg"], rtol=1e-6)
    feat = StateFeaturizer(net_lay, use_gru=True, use_rate=True)
    state = feat(obs_t, est).detach()
    assert state.shape == (16, feat.state_dim) and feat.state_dim == 6 + 2 + 2
    # positions are in the measurement's frame, the GRU's correction is (still) zero
    rel = (env.positions - info["estimate_deg"][:, None, :]).reshape(16, -1)
    np.testing.assert_allclose(state[:, :6].numpy(), rel / float(feat.pos_scale), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(state[:, 6:8].numpy(), 0.0, atol=1e-6)


def test_nominal_prior_keeps_the_search_window_on_the_commanded_direction():
    cfg = load_scenario("env/parabolic_2d.yaml", **{"estimator.prior": "nominal", "episode.length": 60})
    env = BatchedDepointEnv(cfg, num_envs=16, seed=2)
    env.reset(positions_deg=np.array([[3.0, 3.0], [4.0, 3.0], [3.0, 4.0]]))  # far off the beam
    for _ in range(20):
        _, _, _, info = env.step(np.zeros((16, 3, 2)))
        assert np.abs(info["estimate_deg"]).max() <= cfg.estimator.search_halfwidth_deg + 1e-9


def test_the_window_prior_is_clipped_to_the_plausible_depointing_range():
    cfg = load_scenario("env/parabolic_2d.yaml", **{"estimator.prior_limit_deg": 1.5})
    env = BatchedDepointEnv(cfg, num_envs=3, seed=0)
    far = np.array([[4.0, -4.5], [4.2, -4.0], [3.8, -4.2]])  # a formation far off the beam
    env.reset(positions_deg=far)
    np.testing.assert_allclose(env._prior(), np.tile([1.5, -1.5], (3, 1)))
    # the estimate is searched where the beam can be, not around the formation
    assert np.all(np.abs(env.estimate) <= 1.5 + cfg.estimator.search_halfwidth_deg + 1e-9)
    with pytest.raises(ConfigError) as err:
        load_scenario("env/parabolic_2d.yaml", **{"estimator.prior_limit_deg": -1})
    assert "estimator.prior_limit_deg" in str(err.value)


def test_a_clipped_prior_lets_a_formation_that_starts_far_from_the_beam_acquire_it():
    from rllib_depoint.env.config import SETTINGS
    from rllib_depoint.evaluation.seeds import VALIDATION

    def late_errors(limit):
        # the formation around the per-step match (the project setting's Kalman anchor acquires the beam
        # even with an unclipped window: its prediction is not dragged by one sidelobe match)
        cfg = load_scenario("env/parabolic_2d.yaml", **{**SETTINGS["project"], "action.anchor": "match",
                                                         "observation.include_kalman": False,
                                                         "estimator.prior_limit_deg": limit})
        env = BatchedDepointEnv(cfg, num_envs=200)
        corners = np.random.default_rng(2).choice([-4.0, 4.0], size=(200, 1, 2))
        # validation episodes (the failures are rare, ~2% of far starts: 200 episodes show several)
        env.reset(positions_deg=corners + crb_optimal_formation(env, 0.0)[None],
                  episode_seeds=VALIDATION.seeds(200))
        zero = np.zeros((200, 3, 2))
        errors = [env.step(zero)[3]["error_deg"] for _ in range(150)]
        return np.array(errors[100:])  # after the 40 steps a UAV needs to fly 4 deg

    free, clipped = late_errors(None), late_errors(1.5)
    # a window centred on the far formation keeps matching sidelobes in some episodes; clipped, every
    # episode has found the beam
    assert np.sqrt((clipped**2).mean(axis=0)).max() < 0.15
    assert (np.sqrt((free**2).mean(axis=0)) > 0.3).sum() >= 2


def test_a_calibrated_level_is_off_by_its_calibration_error_once_per_episode():
    cal = {"estimator.gain_offset": "calibrated", "estimator.calibration_error_db": 0.5}
    env = BatchedDepointEnv(load_scenario("env/parabolic_2d.yaml", **cal), num_envs=400, seed=0)
    env.reset()
    err = np.asarray(env._level_error_db)
    assert err.shape == (400, 1) and 0.4 < err.std() < 0.6
    first = err.copy()
    env.step(np.zeros((400, 3, 2)))
    np.testing.assert_array_equal(env._level_error_db, first)  # fixed within the episode
    # an unknown level draws nothing: the paper's random stream is unchanged
    assert np.all(BatchedDepointEnv(load_scenario("env/parabolic_2d.yaml"), num_envs=2)._level_error_db == 0)
    with pytest.raises(ConfigError) as bad:
        load_scenario("env/parabolic_2d.yaml", **{"estimator.gain_offset": "guess"})
    assert "'unknown'" in str(bad.value) and "'calibrated'" in str(bad.value)


def test_with_a_calibrated_level_two_uavs_measure_a_2d_depointing():
    from rllib_depoint.env.config import SETTINGS, with_step_actions

    def follow_rmse(level):
        cfg = with_step_actions(load_scenario("env/parabolic_2d.yaml", n_uavs=2, **{
            **SETTINGS["project"], "estimator.gain_offset": level, "episode.length": 300}))
        env = BatchedDepointEnv(cfg, num_envs=20, seed=0)
        return run_episodes(env, FollowController(env), 20).rmse_deg.mean()

    # unknown level: one power difference per step, the match wanders along a line (> 1 deg);
    # calibrated: the off-centre right-angle formation fixes both axes every step
    assert follow_rmse("calibrated") < 0.15 < 1.0 < follow_rmse("unknown")
