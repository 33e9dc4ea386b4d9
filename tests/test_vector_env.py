"""The team env as one batched gymnasium VectorEnv (env/vector.py), which RLlib's single-agent EnvRunner
builds for the centralized structure (``gym_env_vectorize_mode="vector_entry_point"``)."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers.vector import DictInfoToList

from rllib_depoint.env import TEAM_VECTORIZE_MODE, BatchedDepointEnv, DepointTeamVectorEnv, load_scenario
from rllib_depoint.env.rllib import make_team_env

E = 3


@pytest.fixture(scope="module")
def cfg():
    return load_scenario("env/parabolic_1d.yaml", setting="project", **{"episode.length": 12, "reward.start_step": 4})


def test_steps_are_the_batched_envs_steps_and_the_next_step_after_the_end_resets(cfg):
    vec = DepointTeamVectorEnv(cfg, num_envs=E)
    ref = BatchedDepointEnv(cfg, num_envs=E)
    obs, info = vec.reset(seed=7)
    np.testing.assert_array_equal(obs, ref.reset(seed=7))
    assert obs.shape == (E,) + vec.single_observation_space.shape and vec.observation_space.shape == obs.shape
    rng = np.random.default_rng(0)
    for t in range(cfg.episode.length):
        act = rng.uniform(-1, 1, (E,) + vec.single_action_space.shape).astype(np.float32)
        obs, rew, term, trunc, info = vec.step(act)
        o, r, tr, _ = ref.step(act.reshape(E, cfg.geometry.n_uavs, cfg.geometry.dims))
        np.testing.assert_array_equal(obs, o)
        np.testing.assert_array_equal(rew, r)
        assert not term.any() and list(trunc) == [t == cfg.episode.length - 1] * E
        np.testing.assert_array_equal(info["error_deg"], ref.last_info["error_deg"])
    # gymnasium's NEXT_STEP autoreset (what RLlib's runner expects): the action is ignored, reward 0, not done
    obs, rew, term, trunc, info = vec.step(np.zeros((E,) + vec.single_action_space.shape, np.float32))
    assert vec.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
    assert not rew.any() and not term.any() and not trunc.any() and (info["step"] == 0).all()
    # and the episodes go on from there: the next seeds from the same generator
    np.testing.assert_array_equal(obs, ref.reset())


def test_infos_convert_to_one_dict_per_env_and_flatten_gives_the_flat_block(cfg):
    vec = DictInfoToList(DepointTeamVectorEnv(cfg, num_envs=E))
    _, infos = vec.reset(seed=1)
    assert len(infos) == E and set(infos[0]) >= {"error_deg", "positions_deg", "powers_db", "step"}
    assert infos[1]["positions_deg"].shape == (cfg.geometry.n_uavs, cfg.geometry.dims)
    flat = DepointTeamVectorEnv(cfg, num_envs=E, flatten=True)
    block = DepointTeamVectorEnv(cfg, num_envs=E)
    np.testing.assert_array_equal(flat.reset(seed=2)[0], block.reset(seed=2)[0].reshape(E, -1))


def test_the_creator_returns_the_vector_env_where_rllib_asks_for_one(cfg):
    assert isinstance(make_team_env({"scenario": cfg.model_dump(), "seed": 0, "num_envs": 2}), DepointTeamVectorEnv)
    assert not isinstance(make_team_env({"scenario": cfg.model_dump(), "seed": 0}), gym.vector.VectorEnv)


def test_the_centralized_structure_samples_from_one_batched_vector_env_and_ctde_from_copies(cfg):
    from rllib_depoint.policies import make_algorithm_config

    team = make_algorithm_config(cfg, "policies/centralized.yaml", num_envs_per_env_runner=4)
    assert team.gym_env_vectorize_mode == TEAM_VECTORIZE_MODE and team.num_envs_per_env_runner == 4
    ctde = make_algorithm_config(cfg, "policies/ctde_joint.yaml")
    assert ctde.gym_env_vectorize_mode == "sync"
    # what the runner does with it (RLlib's SingleAgentEnvRunner.make_env: register, then make_vec)
    gym.register("depoint-vector-check-v0", entry_point=lambda: None,
                 vector_entry_point=lambda num_envs: make_team_env({**team.env_config, "num_envs": num_envs}))
    env = gym.make_vec("depoint-vector-check-v0", num_envs=4, vectorization_mode=team.gym_env_vectorize_mode)
    assert isinstance(env.unwrapped, DepointTeamVectorEnv) and env.num_envs == 4
