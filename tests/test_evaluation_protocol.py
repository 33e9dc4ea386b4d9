"""The evaluation protocol: paired episodes (every controller meets the same de-pointing trajectory and
noise draws per episode seed, whatever it does and however episodes are batched) and three disjoint,
named seed ranges."""

from __future__ import annotations

import numpy as np
import pytest

from rllib_depoint.env import BatchedDepointEnv, load_scenario
from rllib_depoint.env.config import SETTINGS, with_step_actions
from rllib_depoint.errors import UserInputError
from rllib_depoint.evaluation import seeds
from rllib_depoint.evaluation.controllers import (
    FollowController,
    RandomController,
    StaticController,
    ZeroResidualController,
)
from rllib_depoint.physics.measurement import ProbeNoise


def _record(env, controller, episode_seeds, steps=60):
    """(true de-pointing (T, E, d), noise normals (T, E, N, K)) the env drew for this controller."""
    drawn = []
    original = ProbeNoise.measure_db_from_normals

    def spy(self, gain_db, normals):
        drawn.append(np.array(normals))
        return original(self, gain_db, normals)

    ProbeNoise.measure_db_from_normals = spy
    try:
        obs = env.reset(episode_seeds=episode_seeds, positions_deg=controller.initial_positions_deg(env))
        controller.reset(env)
        dep = [env.depointing_deg.copy()]
        for _ in range(steps):
            obs, *_ = env.step(controller.act(obs, env))
            dep.append(env.depointing_deg.copy())
    finally:
        ProbeNoise.measure_db_from_normals = original
    return np.array(dep), np.array(drawn)


@pytest.mark.parametrize("scenario, n_uavs", [("env/parabolic_1d.yaml", 2), ("env/parabolic_2d.yaml", 3)])
def test_every_controller_meets_the_same_depointing_and_noise(scenario, n_uavs):
    project = load_scenario(scenario, n_uavs=n_uavs, **SETTINGS["project"])
    step_cfg = with_step_actions(project)
    episode = seeds.TEST.seeds(4)
    runs = {}
    for name, cfg, make in [("static", step_cfg, StaticController), ("follow", step_cfg, FollowController),
                            ("random", step_cfg, RandomController),
                            ("zero residual", project, lambda env: ZeroResidualController())]:
        env = BatchedDepointEnv(cfg, num_envs=4)
        runs[name] = _record(env, make(env), episode)
    dep0, noise0 = runs["static"]
    assert np.abs(dep0).max() > 0.05  # the motion is not trivially zero
    for name, (dep, noise) in runs.items():
        np.testing.assert_array_equal(dep, dep0, err_msg=name)
        np.testing.assert_array_equal(noise, noise0, err_msg=name)
    # and the policy's random starts differ from the static formation: pairing does not depend on them
    env = BatchedDepointEnv(project, num_envs=4)
    env.reset(episode_seeds=episode)
    assert not np.allclose(env.positions, StaticController(env).formation)


def test_an_episode_does_not_depend_on_its_batch():
    cfg = load_scenario("env/ula_1d.yaml")
    wide, narrow = BatchedDepointEnv(cfg, num_envs=5), BatchedDepointEnv(cfg, num_envs=2)
    ctl_w, ctl_n = FollowController(wide), FollowController(narrow)
    dep_w, noise_w = _record(wide, ctl_w, seeds.VALIDATION.seeds(5), steps=30)
    dep_n, noise_n = _record(narrow, ctl_n, seeds.VALIDATION.seeds(2, offset=3), steps=30)
    np.testing.assert_array_equal(dep_n, dep_w[:, 3:5])
    np.testing.assert_array_equal(noise_n, noise_w[:, 3:5])


def test_training_envs_draw_episodes_from_the_training_range():
    env = BatchedDepointEnv(load_scenario("env/parabolic_1d.yaml"), num_envs=64, seed=7)
    env.reset()
    first = env.episode_seeds.copy()
    assert all(s in seeds.TRAINING for s in first)
    env.reset()
    assert not np.array_equal(env.episode_seeds, first)  # a new episode, not a replay
    env.reset(seed=7)
    np.testing.assert_array_equal(env.episode_seeds, first)  # reseeding reproduces


def test_seed_ranges_are_disjoint_and_named():
    ranges = sorted(seeds.SPLITS.values(), key=lambda r: r.start)
    assert [r.name for r in ranges] == ["training", "test", "validation"]
    for a, b in zip(ranges, ranges[1:]):
        assert a.stop <= b.start
    assert seeds.split_of(10_000_005) == "test" and seeds.split_of(20_000_000) == "validation"
    with pytest.raises(UserInputError, match="allowed: training, validation, test"):
        seeds.split("holdout")
    with pytest.raises(UserInputError, match="leave the test seed range"):
        seeds.TEST.seeds(10, offset=seeds.TEST.stop - seeds.TEST.start - 5)
