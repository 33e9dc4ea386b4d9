"""Single-environment views of ``BatchedDepointEnv``: a PettingZoo ``ParallelEnv`` (one agent per UAV)
and a gymnasium ``Env`` that controls the whole team (the fully centralized structure's view)."""

from __future__ import annotations

import functools

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

from .agent_ids import agent_ids
from .batched import BatchedDepointEnv
from .config import ScenarioConfig, load_scenario

OBS_LIMIT = 1e4  # observations are degrees and dB; finite bounds keep space checks meaningful


def _scalar_info(info: dict[str, np.ndarray]) -> dict:
    return {k: v[0] for k, v in info.items()}


class DepointParallelEnv(ParallelEnv):
    """PettingZoo parallel env: agents ``uav_0..uav_{N-1}``; every agent observes the team's (H, F) block
    (positions of all UAVs, measured powers, evaluation angle for an ESA), acts with a displacement in
    [-1, 1]^d (times ``max_step_deg``) and receives the shared team reward."""

    metadata = {"name": "depoint_v0", "render_modes": []}

    def __init__(self, cfg: ScenarioConfig | dict | str | None = None, seed: int | None = None, n_uavs: int | None = None):
        cfg = load_scenario(cfg if cfg is not None else {}, n_uavs=n_uavs)
        self._env = BatchedDepointEnv(cfg, num_envs=1, seed=seed)
        self.cfg = cfg
        self.possible_agents = agent_ids(cfg.geometry.n_uavs)
        self.agents: list[str] = []
        self._obs_space = gym.spaces.Box(-OBS_LIMIT, OBS_LIMIT, shape=self._env.obs_shape, dtype=np.float32)
        self._act_space = gym.spaces.Box(-1.0, 1.0, shape=(cfg.geometry.dims,), dtype=np.float32)

    @functools.lru_cache(maxsize=None)  # noqa: B019 - PettingZoo requires the same space object each call
    def observation_space(self, agent):
        return self._obs_space

    @functools.lru_cache(maxsize=None)  # noqa: B019
    def action_space(self, agent):
        return self._act_space

    @property
    def batched(self) -> BatchedDepointEnv:
        return self._env

    def reset(self, seed=None, options=None):
        obs = self._env.reset(seed=seed, positions_deg=(options or {}).get("positions_deg"))[0]
        self.agents = list(self.possible_agents)
        info = _scalar_info(self._env.last_info)
        return {a: obs for a in self.agents}, {a: dict(info) for a in self.agents}

    def step(self, actions):
        act = np.stack([np.asarray(actions[a], dtype=float) for a in self.possible_agents])[None]
        obs, reward, truncated, info = self._env.step(act)
        info = _scalar_info(info)
        agents = self.agents
        out = (
            {a: obs[0] for a in agents},
            {a: float(reward[0]) for a in agents},
            {a: False for a in agents},
            {a: bool(truncated[0]) for a in agents},
            {a: dict(info) for a in agents},
        )
        if truncated[0]:
            self.agents = []
        return out

    def close(self):
        pass


class DepointTeamEnv(gym.Env):
    """gymnasium view controlling all UAVs: action Box(-1, 1, (N*d,)), observation the (H, F) block."""

    metadata = {"render_modes": []}

    def __init__(self, cfg: ScenarioConfig | dict | str | None = None, seed: int | None = None, n_uavs: int | None = None):
        cfg = load_scenario(cfg if cfg is not None else {}, n_uavs=n_uavs)
        self.cfg = cfg
        self._env = BatchedDepointEnv(cfg, num_envs=1, seed=seed)
        n, d = cfg.geometry.n_uavs, cfg.geometry.dims
        self.observation_space = gym.spaces.Box(-OBS_LIMIT, OBS_LIMIT, shape=self._env.obs_shape, dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(n * d,), dtype=np.float32)

    @property
    def batched(self) -> BatchedDepointEnv:
        return self._env

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        obs = self._env.reset(seed=seed, positions_deg=(options or {}).get("positions_deg"))[0]
        return obs, _scalar_info(self._env.last_info)

    def step(self, action):
        obs, reward, truncated, info = self._env.step(np.asarray(action, float)[None])
        return obs[0], float(reward[0]), False, bool(truncated[0]), _scalar_info(info)
