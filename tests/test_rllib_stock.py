"""RLlib's stock algorithms on the registered de-pointing envs: PPO and SAC, unchanged, on the flattened
observation variants (``depoint_team_flat``, ``depoint_multi_flat``), with the project's metrics callback;
the original names keep the (H, F) block the GRU reads."""

import numpy as np
import pytest

from rllib_depoint.env import (
    MULTI_AGENT_ENV,
    MULTI_AGENT_FLAT_ENV,
    TEAM_ENV,
    TEAM_FLAT_ENV,
    load_scenario,
    register_envs,
)
from rllib_depoint.env.rllib import make_multi_agent_env, make_team_env
from rllib_depoint.policies.callbacks import DepointMetricsCallback

EP_LEN = 80  # short episodes (the rewarded steps are >= 50) so that a few tiny iterations complete some
SCENARIO = load_scenario("env/parabolic_1d.yaml", **{"episode.length": EP_LEN}).model_dump()


def _env_config(seed=0):
    return {"scenario": SCENARIO, "seed": seed}


def _per_uav(cfg, n=2):
    return cfg.multi_agent(policies={f"uav_{i}" for i in range(n)},
                           policy_mapping_fn=lambda agent_id, *args, **kwargs: str(agent_id))


def _run(cfg, iters):
    algo = cfg.build_algo()
    try:
        results = [algo.train() for _ in range(iters)]
    finally:
        algo.stop()
    return results


def _check_returns(results, n_agents):
    er = results[-1]["env_runners"]
    assert er["num_episodes_lifetime"] >= 1
    ret = er["episode_return_mean"]
    assert np.isfinite(ret) and ret <= 0.0  # rewards are 0 before the start step, then <= 0
    # the project's callback reports the team return and the de-pointing RMSE for any algorithm
    assert er["team_return_mean"] == pytest.approx(ret / n_agents, rel=1e-5)
    assert np.isfinite(er["depointing_rmse_deg"]) and er["depointing_rmse_deg"] > 0.0
    assert "gru_rmse_deg" not in er  # no GRU in a stock algorithm's model


def test_flat_variants_are_the_same_env_flattened():
    base, flat = make_team_env(_env_config(5)), make_team_env({**_env_config(5), "flatten": True})
    h, f = base.observation_space.shape
    assert flat.observation_space.shape == (h * f,)
    o1, _ = base.reset(seed=5)
    o2, _ = flat.reset(seed=5)
    np.testing.assert_array_equal(o2.reshape(h, f), o1)
    a = base.action_space.sample()
    s1, s2 = base.step(a), flat.step(a)
    np.testing.assert_array_equal(s2[0].reshape(h, f), s1[0])
    assert s1[1:4] == s2[1:4]

    mbase = make_multi_agent_env(_env_config(6))
    mflat = make_multi_agent_env({**_env_config(6), "flatten": True})
    assert mflat.observation_space["uav_0"].shape == (h * f,)
    assert mbase.observation_space["uav_0"].shape == (h, f)
    o1, _ = mbase.reset(seed=6)
    o2, _ = mflat.reset(seed=6)
    acts = {a: np.zeros(1, np.float32) for a in o1}
    r1, r2 = mbase.step(acts), mflat.step(acts)
    for agent in o1:
        np.testing.assert_array_equal(o2[agent].reshape(h, f), o1[agent])
        np.testing.assert_array_equal(r2[0][agent].reshape(h, f), r1[0][agent])
        assert r1[1][agent] == r2[1][agent]


def test_original_names_reject_stock_ppo_and_flat_names_are_registered(ray_session):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.tune.registry import ENV_CREATOR, _global_registry

    register_envs()
    for name in (MULTI_AGENT_ENV, TEAM_ENV, MULTI_AGENT_FLAT_ENV, TEAM_FLAT_ENV):
        assert _global_registry.contains(ENV_CREATOR, name)
    # the (H, F) block is what stock catalogs refuse: the reason for the flat variants
    with pytest.raises(Exception, match="2D Box"):
        PPOConfig().environment(TEAM_ENV, env_config=_env_config()).env_runners(num_env_runners=0).build_algo()


def _ppo(env, **model):
    from ray.rllib.algorithms.ppo import PPOConfig

    return (PPOConfig().environment(env, env_config=_env_config())
            .env_runners(num_env_runners=0, rollout_fragment_length=EP_LEN)
            .training(train_batch_size_per_learner=2 * EP_LEN, minibatch_size=EP_LEN, num_epochs=1)
            .rl_module(model_config={"fcnet_hiddens": [16], **model})
            .callbacks(DepointMetricsCallback).debugging(seed=0))


def _sac(env, **training):
    from ray.rllib.algorithms.sac import SACConfig

    return (SACConfig().environment(env, env_config=_env_config())
            .env_runners(num_env_runners=0, rollout_fragment_length=EP_LEN)
            .training(train_batch_size_per_learner=32, num_steps_sampled_before_learning_starts=EP_LEN, **training)
            .rl_module(model_config={"fcnet_hiddens": [16]})
            .reporting(min_sample_timesteps_per_iteration=EP_LEN)
            .callbacks(DepointMetricsCallback).debugging(seed=0))


def test_stock_ppo_on_team_and_multi_agent_flat_envs(ray_session):
    register_envs()
    _check_returns(_run(_ppo(TEAM_FLAT_ENV), 2), n_agents=1)
    res = _run(_per_uav(_ppo(MULTI_AGENT_FLAT_ENV)), 2)
    _check_returns(res, n_agents=2)
    # RLlib sums the agents' returns; each UAV gets the shared team reward
    er = res[-1]["env_runners"]
    assert set(er["agent_episode_returns_mean"]) == {"uav_0", "uav_1"}
    assert er["agent_episode_returns_mean"]["uav_0"] == pytest.approx(er["team_return_mean"], rel=1e-5)


def test_stock_sac_on_team_and_multi_agent_flat_envs(ray_session):
    register_envs()
    res = _run(_sac(TEAM_FLAT_ENV), 3)
    _check_returns(res, n_agents=1)
    assert "learners" in res[-1] and np.isfinite(res[-1]["learners"]["default_policy"]["qf_loss"])
    # multi-agent: RLlib's multi-agent episode buffer (its default buffer is single-agent)
    res = _run(_per_uav(_sac(MULTI_AGENT_FLAT_ENV, replay_buffer_config={"type": "MultiAgentEpisodeReplayBuffer"})), 3)
    _check_returns(res, n_agents=2)
    assert np.isfinite(res[-1]["learners"]["uav_0"]["qf_loss"])


# TD3's CTDE team return (the callback's team_return_mean, 1/N of RLlib's sum over the UAVs, and the metrics
# CSV row): tests/test_td3_learning.py::_check_team_return, in the ctde_joint / ctde_local learning runs
