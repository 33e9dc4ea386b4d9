"""Tiny-budget learning tests on the 1D parabolic scenario (fixed seeds): after a few thousand env
steps through ``Algorithm.train()`` the deterministic policy's de-pointing RMSE (steps >= 50) must be
clearly better than UAVs moving at random on the same evaluation episodes."""

import numpy as np
import pytest

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.policies import load_inference_policy, make_algorithm_config

SCENARIO = "env/parabolic_1d.yaml"
EVAL_ENVS, EVAL_SEED = 8, 123_456
# Small nets keep the budget at ~15 s per structure; the defaults (256-256) learn the same task.
FAST = {"td3.hidden": [64, 64], "td3.warmup_steps": 2000, "estimator.hidden": 32}


def rmse_over_episode(act, seed=EVAL_SEED):
    env = BatchedDepointEnv(load_scenario(SCENARIO), num_envs=EVAL_ENVS, seed=seed)
    obs = env.reset(seed=seed)
    errs = []
    for _ in range(env.episode_length):
        obs, _, truncated, info = env.step(act(obs, env))
        if info["step"][0] >= env.cfg.reward.start_step:
            errs.append(info["error_deg"])
    return float(np.sqrt(np.mean(np.square(errs))))


def random_rmse():
    rng = np.random.default_rng(0)
    return rmse_over_episode(lambda obs, env: rng.uniform(-1, 1, (env.num_envs, env.n_uavs, env.dims)))


@pytest.mark.parametrize("structure, iterations", [("centralized", 4), ("ctde_joint", 4), ("ctde_local", 4)])
def test_policy_beats_random_motion(ray_session, structure, iterations):
    cfg = make_algorithm_config(SCENARIO, f"policies/{structure}.yaml", seed=0, **FAST)
    algo = cfg.build_algo()
    try:
        for _ in range(iterations):  # 1000 env steps each: 2000 random warm-up + 2000 learning
            result = algo.train()
        assert np.isfinite(result["env_runners"]["depointing_rmse_deg"])
        policy = load_inference_policy(algo)
        learned = rmse_over_episode(lambda obs, env: policy.act(obs))
    finally:
        algo.stop()
    baseline = random_rmse()
    print(f"{structure}: policy RMSE {learned:.4f} deg vs random {baseline:.4f} deg")
    assert learned < 0.5 * baseline, (learned, baseline)
