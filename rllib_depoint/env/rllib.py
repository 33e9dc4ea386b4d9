"""RLlib registration of the de-pointing envs.

``depoint_multi``: the PettingZoo env wrapped as an RLlib ``MultiAgentEnv`` (agents uav_i);
``depoint_team``: the gymnasium env that controls all UAVs.  Both observe the (H, F) observation block,
which this project's GRU-TD3 reads as a sequence.

``depoint_multi_flat`` / ``depoint_team_flat``: the same envs with the block flattened row-major to
(H * F,), the observation RLlib's stock algorithms (PPO, SAC, ...) and their default models take as they
are (their catalogs reject 2D Box spaces).  Same dynamics, rewards, infos and seeds; ``reshape(H, F)``
gives the block back.  The key ``flatten: true`` in ``env_config`` does the same under the original names.

``env_config`` keys: ``scenario`` (YAML path, shipped name or dict), ``n_uavs`` (optional override),
``seed``, ``flatten``.
"""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

from .parallel import DepointParallelEnv, DepointTeamEnv
from .vector import DepointTeamVectorEnv

MULTI_AGENT_ENV = "depoint_multi"
TEAM_ENV = "depoint_team"
MULTI_AGENT_FLAT_ENV = "depoint_multi_flat"
TEAM_FLAT_ENV = "depoint_team_flat"
#: how RLlib's single-agent EnvRunner vectorises the team env: our own batched vector env (env/vector.py),
#: not gymnasium's loop over one-env copies ("sync")
TEAM_VECTORIZE_MODE = "vector_entry_point"


def _seed(env_config) -> int | None:
    seed = env_config.get("seed")
    if seed is None:
        return None
    # distinct streams per EnvRunner and per vector index, reproducible from the base seed
    worker = getattr(env_config, "worker_index", 0)
    vector = getattr(env_config, "vector_index", 0)
    return int(seed) + 1000 * int(worker) + int(vector)


def _flat_box(space: gym.spaces.Box) -> gym.spaces.Box:
    return gym.spaces.Box(space.low.reshape(-1), space.high.reshape(-1), dtype=space.dtype)


class FlatObservationParallelEnv(ParallelEnv):
    """A PettingZoo parallel env whose per-agent Box observations are flattened to 1D (row-major)."""

    def __init__(self, env: ParallelEnv):
        self.env = env
        self.metadata = dict(getattr(env, "metadata", {}))
        self.possible_agents = list(env.possible_agents)
        self._spaces = {a: _flat_box(env.observation_space(a)) for a in self.possible_agents}

    @property
    def agents(self) -> list:
        return self.env.agents

    @property
    def unwrapped(self) -> ParallelEnv:
        return self.env.unwrapped

    @property
    def batched(self):
        return self.env.batched

    @functools.lru_cache(maxsize=None)  # noqa: B019 - PettingZoo requires the same space object each call
    def observation_space(self, agent):
        return self._spaces[agent]

    @functools.lru_cache(maxsize=None)  # noqa: B019
    def action_space(self, agent):
        return self.env.action_space(agent)

    @staticmethod
    def _flat(obs: dict) -> dict:
        return {a: np.asarray(o).reshape(-1) for a, o in obs.items()}

    def reset(self, seed=None, options=None):
        obs, info = self.env.reset(seed=seed, options=options)
        return self._flat(obs), info

    def step(self, actions):
        obs, rew, term, trunc, info = self.env.step(actions)
        return self._flat(obs), rew, term, trunc, info

    def close(self):
        self.env.close()


def make_multi_agent_env(env_config):
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    env = DepointParallelEnv(env_config.get("scenario"), seed=_seed(env_config), n_uavs=env_config.get("n_uavs"))
    return ParallelPettingZooEnv(FlatObservationParallelEnv(env) if env_config.get("flatten") else env)


def make_team_env(env_config):
    """The team env; with ``num_envs`` in ``env_config`` (RLlib's ``gym_env_vectorize_mode=
    "vector_entry_point"``, ``TEAM_VECTORIZE_MODE``) all of them as one batched ``DepointTeamVectorEnv``."""
    if "num_envs" in env_config:
        return DepointTeamVectorEnv(env_config.get("scenario"), num_envs=env_config["num_envs"],
                                    seed=_seed(env_config), n_uavs=env_config.get("n_uavs"),
                                    flatten=bool(env_config.get("flatten")))
    env = DepointTeamEnv(env_config.get("scenario"), seed=_seed(env_config), n_uavs=env_config.get("n_uavs"))
    return gym.wrappers.FlattenObservation(env) if env_config.get("flatten") else env


def _flattened(make):
    def make_flat(env_config):
        # keep the EnvContext (worker_index / vector_index seed the streams); set the key on a copy
        cfg = env_config.copy_with_overrides(env_config={**env_config, "flatten": True}) \
            if hasattr(env_config, "copy_with_overrides") else {**dict(env_config or {}), "flatten": True}
        return make(cfg)

    return make_flat


make_multi_agent_flat_env = _flattened(make_multi_agent_env)
make_team_flat_env = _flattened(make_team_env)


def register_envs() -> None:
    """Register the four env names with Ray Tune's registry (idempotent)."""
    from ray.tune.registry import register_env

    register_env(MULTI_AGENT_ENV, make_multi_agent_env)
    register_env(TEAM_ENV, make_team_env)
    register_env(MULTI_AGENT_FLAT_ENV, make_multi_agent_flat_env)
    register_env(TEAM_FLAT_ENV, make_team_flat_env)
