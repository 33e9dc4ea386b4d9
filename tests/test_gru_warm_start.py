"""The GRU's warm start (``estimator.warm_start``, policies/gru_warm_start.py): simulated episodes of the Kalman
controller as supervised GRU data before the RL, in the paper's setting (step actions, the GRU on raw positions
and powers)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rllib_depoint.cli import main
from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.seeds import TRAINING, VALIDATION
from rllib_depoint.errors import ConfigError
from rllib_depoint.evaluation.controllers import KalmanController
from rllib_depoint.policies import load_inference_policy, make_algorithm_config
from rllib_depoint.policies.config import load_policy_config
from rllib_depoint.policies.gru_warm_start import warm_start_rows
from rllib_depoint.policies.rl_modules import DEP, DEP_NEXT, NEXT_OBS

ROOT = Path(__file__).resolve().parents[1]
POLICY = str(ROOT / "policies" / "centralized.yaml")


def paper_2d(length: int = 200):
    """The 2D dish with 3 UAVs in the paper's setting, ``length``-step episodes."""
    return load_scenario(ROOT / "env" / "parabolic_2d.yaml", setting="paper", n_uavs=3, **{"episode.length": length})


def test_warm_start_rows_are_the_envs_blocks_and_its_true_depointing():
    cfg = paper_2d(length=60)
    rows = warm_start_rows(cfg, episodes=3, action_noise=0.5, seed=4, num_envs=2)  # 2 batches, the last half kept
    env = BatchedDepointEnv(cfg, num_envs=1)
    assert rows[NEXT_OBS].shape == (180,) + env.obs_shape and rows[NEXT_OBS].dtype == np.float32
    assert rows[DEP].shape == rows[DEP_NEXT].shape == (180, 2)
    # time-major per batch: the de-pointing before a step is the one after the step before, within an episode
    first = rows[DEP_NEXT][:120].reshape(60, 2, 2)
    np.testing.assert_array_equal(rows[DEP][2:120].reshape(59, 2, 2), first[:-1])
    # the true de-pointing of training-range episodes (gru_warm_start's block of seeds for seed 4): a fresh env
    # reset with those seeds starts where the rows start
    env2 = BatchedDepointEnv(cfg, num_envs=2)
    env2.reset(episode_seeds=TRAINING.start + 7_000_000 + 4 * 100_000 + np.arange(2))
    np.testing.assert_allclose(rows[DEP][:2], env2.last_info["depointing_deg"])
    # deterministic in the seed, and another seed flies other episodes
    again = warm_start_rows(cfg, episodes=3, action_noise=0.5, seed=4, num_envs=2)
    assert all(np.array_equal(again[k], rows[k]) for k in rows)
    assert not np.array_equal(warm_start_rows(cfg, 3, 0.5, seed=5, num_envs=2)[DEP], rows[DEP])


def test_warm_start_needs_step_actions_and_names_the_field(tmp_path, capsys):
    project = load_scenario(ROOT / "env" / "parabolic_2d.yaml", setting="project", n_uavs=3)
    with pytest.raises(ConfigError, match=r"estimator\.warm_start\.episodes.*action\.mode 'step'"):
        warm_start_rows(project, episodes=2, action_noise=0.5)
    with pytest.raises(ConfigError, match=r"estimator\.warm_start\.episodes"):
        make_algorithm_config(project, POLICY, **{"estimator.warm_start.episodes": 2})
    # the CLI: exit 2 naming the field, before Ray starts or anything is written
    out = tmp_path / "run"
    assert main(["train", "--env", "parabolic_2d", "--policy", POLICY, "--steps", "100", "--no-track", "--no-progress",
                 "--set", "estimator.warm_start.episodes=5", "--out", str(out)]) == 2
    assert "estimator.warm_start.episodes" in capsys.readouterr().err and not out.exists()
    with pytest.raises(Exception, match=r"warm_start\.action_noise"):
        load_policy_config(POLICY, **{"estimator.warm_start.action_noise": -1.0})


def _kalman_formation_rmse(policy, cfg, episodes: int = 20) -> tuple[float, float]:
    """(GRU, per-step match) RMSE, degrees, over steps >= the reward's start on validation episodes flown by the
    Kalman controller from random starts: where a policy that has learned to hold the beam flies."""
    env = BatchedDepointEnv(cfg, num_envs=episodes)
    obs = env.reset(episode_seeds=VALIDATION.start + np.arange(episodes))
    controller = KalmanController(env)
    controller.reset(env)
    gru, match = [], []
    for _ in range(env.episode_length):
        obs, _, _, info = env.step(controller.act(obs, env))
        if info["step"][0] >= cfg.reward.start_step:
            gru.append(np.sum((policy.estimate_deg(obs) - info["depointing_deg"]) ** 2, axis=-1))
            match.append(np.sum((info["estimate_deg"] - info["depointing_deg"]) ** 2, axis=-1))
    return float(np.sqrt(np.mean(gru))), float(np.sqrt(np.mean(match)))


@pytest.mark.system  # two tiny trainings on the session's Ray
def test_a_warm_started_gru_measures_the_held_beam_better_than_the_match_where_the_warm_up_alone_does_not(
        ray_session):
    # 400 random warm-up steps, then the normalizer, the GRU's pre-training and the first policy steps; measured
    # 2026-12-25 (seed 0): warm start 0.105 deg against the match's 0.145 (steps 50-199 from random starts), the
    # warm-up alone 0.93
    cfg = paper_2d()
    fast = {"td3.hidden": [32, 32], "estimator.hidden": 32, "td3.warmup_steps": 400,
            "env_runners.num_envs_per_env_runner": 4}
    measured = {}
    for episodes in (0, 100):
        algo = make_algorithm_config(cfg, POLICY, seed=0, **fast, **{"estimator.warm_start.episodes": episodes,
                                                                     "estimator.warm_start.epochs": 6}).build_algo()
        try:
            algo.train()
            measured[episodes] = _kalman_formation_rmse(load_inference_policy(algo), cfg)
        finally:
            algo.stop()
    (cold, match), (warm, match_again) = measured[0], measured[100]
    assert match == match_again  # the same episodes, the same formation
    print(f"GRU on the held beam: warm start {warm:.4f} deg, warm-up alone {cold:.4f}, match {match:.4f}")
    assert warm < match < cold, measured


def _candidate_estimate(algo, blocks: np.ndarray) -> np.ndarray:
    """The GRU candidate's estimates (the one the rounds train, accepted or not) of ``blocks``, degrees."""
    import torch

    with torch.no_grad():
        return algo.learner_group._learner._team.candidate(torch.as_tensor(blocks))[:, -1].numpy()


def _two_more_iterations(algo, blocks: np.ndarray) -> tuple[np.ndarray, ...]:
    """Train two iterations; then the acting GRU's estimates, the actions and the candidate's estimates of
    ``blocks``."""
    for _ in range(2):
        algo.train()
    policy = load_inference_policy(algo)
    return policy.estimate_deg(blocks), policy.act(blocks), _candidate_estimate(algo, blocks)


@pytest.mark.system  # a tiny training, saved and restored
def test_a_run_that_keeps_warm_start_rows_resumes_exactly(ray_session, tmp_path):
    # the kept rows are not checkpointed: the restored run simulates them again (the same rows) and draws from
    # them with the buffer's checkpointed generator, so its GRU rounds are the uninterrupted run's
    from rllib_depoint.policies import TD3

    cfg = paper_2d(length=60)
    over = {"td3.hidden": [16, 16], "estimator.hidden": 8, "td3.warmup_steps": 120, "td3.batch_size": 32,
            "env_runners.num_envs_per_env_runner": 1, "estimator.warm_start.episodes": 4,
            "estimator.warm_start.keep": 0.5}
    probe = np.random.default_rng(0).normal(size=(4,) + BatchedDepointEnv(cfg, num_envs=1).obs_shape)
    probe = probe.astype(np.float32)
    algo = make_algorithm_config(cfg, POLICY, seed=0, **over).build_algo()
    try:
        for _ in range(3):  # the warm-up ends in the third: the warm start, then GRU rounds that keep its rows
            algo.train()
        algo.save_to_path(str(tmp_path / "ckpt"))
        expected = _two_more_iterations(algo, probe)
    finally:
        algo.stop()
    restored = TD3.from_checkpoint(str(tmp_path / "ckpt"))
    try:
        got = _two_more_iterations(restored, probe)
    finally:
        restored.stop()
    assert all(np.allclose(a, b, atol=1e-6) for a, b in zip(got, expected, strict=True))
