"""Calibration: the static-sensor baseline lands on the paper's static rows of Table I.

The full evaluation uses 500 test episodes; here 100 (one batch of 100 envs, seeds from TEST_SEED_BASE)
keep the test fast.  The per-episode RMSE scatters by ~20% around its mean, so the mean of 100 episodes is
good to a few percent, well inside the +-15% calibration band.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rllib_depoint.env import BatchedDepointEnv
from rllib_depoint.evaluation.controllers import RandomController, StaticController
from rllib_depoint.evaluation.rollout import TEST_SEED_BASE, episode_rmse, run_episodes

REPO = Path(__file__).resolve().parents[1]
N_EPISODES = 100

#: the paper's Table I static rows (average RMSE over the test episodes, degrees)
PAPER_STATIC_DEG = {"parabolic_1d": 0.054, "ula_1d": 0.108}


@pytest.fixture(scope="module", params=sorted(PAPER_STATIC_DEG))
def scenario(request):
    env = BatchedDepointEnv(REPO / "env" / f"{request.param}.yaml", num_envs=N_EPISODES)
    static = run_episodes(env, StaticController(env), N_EPISODES, seed=TEST_SEED_BASE, with_crb=False)
    return request.param, env, static


def test_static_baseline_matches_the_paper(scenario):
    name, _, static = scenario
    row = static.row()
    assert row["episodes"] == N_EPISODES
    assert row["mean_rmse_deg"] == pytest.approx(PAPER_STATIC_DEG[name], rel=0.15)
    assert row["min_rmse_deg"] <= row["mean_rmse_deg"] <= row["max_rmse_deg"]
    assert row["collisions_per_episode"] == 0.0  # a static formation never collides


def test_static_formation_is_symmetric_around_the_nominal_direction(scenario):
    _, env, _ = scenario
    form = np.sort(StaticController(env).formation[:, 0])
    assert form.shape == (2,)
    assert form[0] < 0 < form[1]
    assert abs(form[0] + form[1]) < 0.1 * (form[1] - form[0])


def test_random_controller_is_far_worse(scenario):
    _, env, static = scenario
    rand = run_episodes(env, RandomController(env, seed=0), N_EPISODES, seed=TEST_SEED_BASE, with_crb=False)
    assert rand.row()["mean_rmse_deg"] > 5.0 * static.row()["mean_rmse_deg"]
    assert np.all(rand.mean_reward <= 0.0)
    # more negative reward: larger error and collisions
    assert rand.mean_reward.mean() < static.mean_reward.mean()


def test_episode_rmse_uses_steps_from_start_step():
    errors = np.array([[10.0, 10.0], [10.0, 10.0], [3.0, 0.0], [4.0, 0.0]])
    np.testing.assert_allclose(episode_rmse(errors, np.arange(4), start_step=2), [np.sqrt(12.5), 0.0])
