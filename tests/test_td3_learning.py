"""Tiny-budget learning tests on the 1D parabolic scenario (fixed seeds): after a few thousand env
steps through ``Algorithm.train()`` the deterministic policy's de-pointing RMSE (steps >= 50) must be
clearly better than UAVs moving at random on the same evaluation episodes. Each also checks the team return
the callback reports (a CTDE run's RLlib return is N times it)."""

import numpy as np
import pytest

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.evaluation.seeds import VALIDATION
from rllib_depoint.policies import load_inference_policy, make_algorithm_config

SCENARIO = "env/parabolic_1d.yaml"
EVAL_ENVS, EVAL_SEED = 8, VALIDATION.start  # validation episodes: nothing here is a reported figure
# Tiny budget: 2000 random warm-up steps + 6000 learning steps, 4 envs per EnvRunner (one iteration: an
# episode of each, 4000 env steps) and half an update per env step. Small nets and batch 128 buy more gradient
# steps per second of test time than Fujimoto's 256-256 / 256; the 4 batched envs (the shipped YAMLs' setting)
# sample 4 episodes for about the price of one, and the structures learn at least as well as they did with one
# env at 2 updates per env step (RMSE / random, 2026-12-25, seeds 0/1/2: centralized 0.21/0.07/-, ctde_joint
# 0.30-0.40 (it differs between processes)/0.08/0.11, where one env at 2 updates measured 0.65/0.85/0.39;
# ctde_local 0.26/0.08/-), in 48-65 s per structure against 62-208 s
FAST = {"td3.hidden": [64, 64], "td3.batch_size": 128, "td3.updates_per_env_step": 0.5,
        "td3.warmup_steps": 2000, "estimator.hidden": 32, "estimator.epochs": 20,
        "env_runners.num_envs_per_env_runner": 4}
ITERATIONS = 2  # x 4 envs x 1000 env steps


def rmse_over_episode(act, seed=EVAL_SEED):
    env = BatchedDepointEnv(load_scenario(SCENARIO), num_envs=EVAL_ENVS)
    obs = env.reset(episode_seeds=seed + np.arange(EVAL_ENVS))
    errs = []
    for _ in range(env.episode_length):
        obs, _, truncated, info = env.step(act(obs, env))
        if info["step"][0] >= env.cfg.reward.start_step:
            errs.append(info["error_deg"])
    return float(np.sqrt(np.mean(np.square(errs))))


def random_rmse():
    rng = np.random.default_rng(0)
    return rmse_over_episode(lambda obs, env: rng.uniform(-1, 1, (env.num_envs, env.n_uavs, env.dims)))


def _check_team_return(result, n_agents: int) -> None:
    """Each UAV receives the shared team reward and RLlib sums the agents' returns: the callback's
    team_return_mean is the team's return (1/N of RLlib's episode_return_mean of a CTDE run), and the
    metrics CSV row of `depoint train` records it."""
    from rllib_depoint.experiments.train import result_row

    er = result["env_runners"]
    assert er["num_episodes_lifetime"] >= 1 and er["team_return_mean"] < 0.0
    assert er["episode_return_mean"] == pytest.approx(n_agents * er["team_return_mean"], rel=1e-5)
    assert result_row(result, 1, 0.0)["episode_return_mean"] == er["team_return_mean"]


def train_and_compare(structure, margin=0.5, seed=0, iterations=ITERATIONS, **overrides):
    # the envs per EnvRunner pinned in FAST (the margins below were measured so, whatever the YAML ships)
    cfg = make_algorithm_config(SCENARIO, f"policies/{structure}.yaml", seed=seed, **{**FAST, **overrides})
    algo = cfg.build_algo()
    try:
        for _ in range(iterations):
            result = algo.train()
        assert np.isfinite(result["env_runners"]["depointing_rmse_deg"])
        if structure != "centralized":  # the CTDE structures: one agent per UAV
            _check_team_return(result, load_scenario(SCENARIO).geometry.n_uavs)
        policy = load_inference_policy(algo)
        learned = rmse_over_episode(lambda obs, env: policy.act(obs))
    finally:
        algo.stop()
    baseline = random_rmse()
    print(f"{structure}: policy RMSE {learned:.4f} deg vs random {baseline:.4f} deg")
    assert learned < margin * baseline, (learned, baseline)


def test_centralized_beats_random_motion(ray_session):
    train_and_compare("centralized")


# The GRU tests: what they measure is the GRU (trained every episode on the buffer, warm-up rows included),
# not the TD3 actor, so a quarter update per env step and 2000 learning steps suffice. Measured (match
# anchor, GRU / match on the validation episodes, seeds 0/1/2): 0.675 / 0.657 / 0.670 against the bound 0.85
# (at the former 8 iterations, 2 updates per step: 0.65); the Kalman anchor: gate held, GRU = Kalman.
GRU_FAST = {**FAST, "td3.updates_per_env_step": 0.25, "env_runners.num_envs_per_env_runner": 1}
GRU_ITERATIONS = 4  # x 1000 env steps


def _train_and_measure(scen):
    from rllib_depoint.evaluation.conditions import PolicyController
    from rllib_depoint.evaluation.rollout import run_episodes

    algo = make_algorithm_config(scen, "policies/centralized.yaml", seed=0, **GRU_FAST).build_algo()
    try:
        for _ in range(GRU_ITERATIONS):
            result = algo.train()
        # the gate judged at least one trained candidate on held-out episodes (else nothing was tested)
        assert "td3/gru_candidate_heldout_rmse_deg" in result, sorted(k for k in result if k.startswith("td3/"))
        policy = load_inference_policy(algo)
    finally:
        algo.stop()
    env = BatchedDepointEnv(scen, num_envs=EVAL_ENVS)
    return result, run_episodes(env, PolicyController(policy), EVAL_ENVS, seed=EVAL_SEED, with_crb=False).row()


def test_gru_on_the_per_step_match_learns_to_measure_better_than_the_match(ray_session):
    """Offset actions on the CRB formation, GRU residual on the matcher's estimate (no Kalman tracker in
    the observation): the GRU starts as exactly the per-step pattern match, so measuring the same
    validation episodes more accurately than the match is what it learned from the history of the block."""
    from rllib_depoint.env.config import SETTINGS

    scen = load_scenario("env/ula_1d.yaml", **{**SETTINGS["project"], "observation.include_kalman": False,
                                               "action.anchor": "match"})
    _, row = _train_and_measure(scen)
    print(f"match-anchored: match {row['mean_rmse_deg']:.4f} deg, GRU {row['own_mean_rmse_deg']:.4f} deg")
    assert row["mean_rmse_deg"] < 0.15  # the residual formation keeps the match near the static level
    assert row["own_mean_rmse_deg"] < 0.85 * row["mean_rmse_deg"]


def test_project_setting_gru_never_measures_worse_than_the_kalman_tracker_it_refines(ray_session):
    """The project setting: the GRU is a residual on the Kalman tracker's estimate and a trained GRU acts
    only once it measures a fresh episode better (the gate): on validation episodes it measures at least
    as well as the Kalman filter on the same matches, far better than the matches themselves."""
    from rllib_depoint.env.config import SETTINGS

    scen = load_scenario("env/ula_1d.yaml", **SETTINGS["project"])
    result, row = _train_and_measure(scen)
    print(f"kalman-anchored: match {row['mean_rmse_deg']:.4f}, Kalman on match {row['kalman_mean_rmse_deg']:.4f}, "
          f"GRU {row['own_mean_rmse_deg']:.4f} deg; candidates accepted {result['td3/gru_accepted_lifetime']}")
    assert row["own_mean_rmse_deg"] <= 1.01 * row["kalman_mean_rmse_deg"]
    assert row["own_mean_rmse_deg"] < 0.8 * row["mean_rmse_deg"]
