"""The Kalman tracker inside the env (observation.include_kalman, action.anchor: kalman) and the GRU as a
residual on it: the observation carries exactly the post-hoc filter of the env's own matches, the
formation is built around the filter's prediction, and an untrained GRU returns exactly the filter."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.config import SETTINGS
from rllib_depoint.env.layout import ObsLayout, obs_layout
from rllib_depoint.errors import ConfigError
from rllib_depoint.evaluation import seeds
from rllib_depoint.evaluation.controllers import kalman_filter_matches
from rllib_depoint.policies.nets import GRUEstimator

KALMAN = {**SETTINGS["project"], "observation.include_kalman": True, "action.anchor": "kalman"}


def _episode(cfg, steps=40, n=6):
    env = BatchedDepointEnv(cfg, num_envs=n)
    obs = env.reset(episode_seeds=seeds.VALIDATION.seeds(n))
    infos, blocks = [env.last_info], [obs]
    zero = np.zeros((n, env.n_uavs, env.dims))
    for _ in range(steps):
        obs, _, _, info = env.step(zero)
        infos.append(info)
        blocks.append(obs)
    return env, infos, blocks


@pytest.mark.parametrize("scenario, n_uavs", [("env/parabolic_1d.yaml", 2), ("env/parabolic_2d.yaml", 3)])
def test_the_observation_carries_the_filter_of_the_envs_own_matches(scenario, n_uavs):
    cfg = load_scenario(scenario, n_uavs=n_uavs, **KALMAN)
    env, infos, blocks = _episode(cfg)
    lay = env.layout
    matches = np.stack([i["estimate_deg"] for i in infos])
    positions = np.stack([i["positions_deg"] for i in infos])
    posthoc = kalman_filter_matches(env, matches, positions)
    observed = np.stack([b[:, -1, lay.kalman] for b in blocks])
    np.testing.assert_allclose(observed, posthoc, atol=1e-5)  # float32 columns
    assert np.all(np.stack([b[:, -1, lay.kalman_std] for b in blocks]) > 0)
    # later steps: the filter is closer to the truth than the raw match (same episodes)
    truth = np.stack([i["depointing_deg"] for i in infos])[10:]
    assert np.linalg.norm(observed[10:] - truth, axis=-1).mean() < np.linalg.norm(matches[10:] - truth, axis=-1).mean()


def test_offset_formation_is_built_around_the_filters_prediction():
    cfg = load_scenario("env/parabolic_1d.yaml", **KALMAN)
    env = BatchedDepointEnv(cfg, num_envs=4)
    env.reset(episode_seeds=seeds.VALIDATION.seeds(4))
    for _ in range(120):  # long enough to fly into formation (up to ~7 deg at 0.1 deg per step)
        predicted = env._kalman.prior_angle_deg.copy()
        env.step(np.zeros((4, 2, 1)))
    centre = env.positions.mean(axis=1) - env._base_offsets.mean(axis=0)
    np.testing.assert_allclose(centre, predicted, atol=1e-9)


def test_an_untrained_gru_returns_exactly_the_filter():
    cfg = load_scenario("env/parabolic_2d.yaml", **KALMAN)
    env, infos, blocks = _episode(cfg, steps=12, n=16)
    lay = obs_layout(cfg)
    assert lay.anchor_at == lay.kalman_at
    gru = GRUEstimator(lay, hidden=8)
    obs = torch.as_tensor(blocks[-1])
    gru.fit_normalizer(obs, torch.as_tensor(infos[-1]["depointing_deg"], dtype=torch.float32))
    est = gru(obs)
    torch.testing.assert_close(est, obs[..., lay.kalman])


def test_layout_round_trips_and_reads_the_older_form():
    lay = obs_layout(load_scenario("env/ula_1d.yaml", **KALMAN))
    assert ObsLayout.from_dict(lay.to_dict()) == lay
    assert lay.width == 2 + 2 + 1 + 1 + 2  # positions, powers, evaluation angle, match, kalman + std
    old = {"n_uavs": 2, "dims": 1, "n_features": 6, "horizon": 5, "estimate_at": 5}  # earlier checkpoints
    match_only = {**SETTINGS["project"], "observation.include_kalman": False, "action.anchor": "match"}
    assert ObsLayout.from_dict(old) == obs_layout(load_scenario("env/ula_1d.yaml", **match_only))


def test_kalman_settings_need_what_they_build_on():
    with pytest.raises(ConfigError, match="include_estimate"):
        load_scenario("env/parabolic_1d.yaml", **{"observation.include_kalman": True})
    with pytest.raises(ConfigError, match="include_kalman"):
        load_scenario("env/parabolic_1d.yaml", **{**SETTINGS["project"], "observation.include_kalman": False})
