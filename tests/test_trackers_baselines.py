"""Tracker baselines by name: tuned on validation episodes, kept in a JSON, flown in the Kalman formation."""

import json

import numpy as np
import pytest

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.config import with_step_actions
from rllib_depoint.evaluation import tracker_baselines as tb
from rllib_depoint.evaluation.compare import compare
from rllib_depoint.evaluation.conditions import classical_conditions
from rllib_depoint.evaluation.controllers import KalmanController
from rllib_depoint.evaluation.rollout import run_episodes
from rllib_depoint.physics.trackers.registry import candidates


@pytest.fixture(scope="module")
def cfg():
    return with_step_actions(load_scenario("rllib_depoint/configs/env/parabolic_1d.yaml", setting="project",
                                           n_uavs=2, **{"episode.length": 70, "reward.start_step": 10}))


def test_scaled_kalman_at_scale_one_is_the_kalman_controller(cfg):
    env = BatchedDepointEnv(cfg, num_envs=3)
    a = run_episodes(env, KalmanController(env), 3, seed=123)
    b = run_episodes(env, tb.TrackerController(env, "kalman_scaled", {"q_scale": 1.0}), 3, seed=123)
    assert np.array_equal(a.own_rmse_deg, b.own_rmse_deg) and np.array_equal(a.rmse_deg, b.rmse_deg)


def test_tune_tracker_picks_the_best_validation_candidate(cfg):
    scores = []
    best = tb.tune_tracker(cfg, "cv", episodes=3, scores=scores)
    assert [p for p, _ in scores] == candidates("cv")
    assert best == min(scores, key=lambda s: s[1])[0]
    # scored on validation episodes: the test episodes give other figures
    val = tb.score_tracker(cfg, "cv", best, 3)
    assert val.mean() == pytest.approx(min(s for _, s in scores))
    assert not np.allclose(val, tb.score_tracker(cfg, "cv", best, 3, split="test"))


def test_tracker_parameters_are_kept_and_reused(cfg, tmp_path, monkeypatch):
    stored = tmp_path / tb.TRACKER_PARAMS_FILE
    first = tb.tracker_parameters(cfg, ["static", "kalman", "kalman_scaled"], stored, episodes=2)
    assert list(first) == ["kalman_scaled"]
    record = json.loads(stored.read_text())[cfg.name]["trackers"]["kalman_scaled"]
    assert record["params"] == first["kalman_scaled"] and record["validation_episodes"] == 2

    def no_tuning(*a, **k):
        raise AssertionError("tuned again")

    monkeypatch.setattr(tb, "tune_tracker", no_tuning)
    assert tb.tracker_parameters(cfg, ["kalman_scaled"], stored) == first


def test_tracker_baselines_run_beside_the_kalman_controller(cfg):
    env = BatchedDepointEnv(cfg, num_envs=2)
    params = {"imm": {"q_scales": [0.05, 16.0], "stay": 0.95}, "bayes_powers": {"q_scale": 1.0, "n_particles": 200}}
    rows, per_episode, _ = compare(classical_conditions(env, ("kalman", "imm", "bayes_powers"), params), 2, 10_000_000)
    keys = {r["controller"] for r in rows}
    assert {"kalman_filtered", "imm_filtered", "bayes_powers_filtered"} <= keys
    # each flies its own estimator's formation, and measures about as well as the Kalman filter here
    for k in ("imm_filtered", "bayes_powers_filtered"):
        assert per_episode[k].mean() < 2 * per_episode["kalman_filtered"].mean()
    with pytest.raises(Exception, match="no tuned parameters"):
        classical_conditions(env, ("singer",), {})
