"""The team env as a native gymnasium ``VectorEnv``: one ``BatchedDepointEnv`` of E envs, stepped as one batch.

Why: RLlib's ``SingleAgentEnvRunner`` vectorises ``num_envs_per_env_runner`` copies of the team env with
gymnasium's ``SyncVectorEnv``, which steps E one-env ``BatchedDepointEnv``s in a Python loop, so the matcher,
the tracker and the CRB each ran E times per step on arrays of one env.  Measured in ``make demo``'s training
(cProfile, 2026-12-25): sampling was 60 % of an iteration, the env's step 3 ms per env.  With
``gym_env_vectorize_mode="vector_entry_point"`` RLlib asks the env creator for a vector env instead
(``rllib.make_team_env`` with ``num_envs`` in its config), and every step is one batched call
(``benchmarks/bench_td3.py``'s setting 7 flies the old path, ``gym_env_vectorize_mode="sync"``, for reference).

Semantics are gymnasium's ``AutoresetMode.NEXT_STEP``, what RLlib's runner expects: the step after an
episode ends resets it (the action is ignored, reward 0, not done) and returns its first observation.  Every
env of a batch has the same fixed length (``episode.length``, truncation only), so they end and reset
together.  Episode seeds come from one generator per EnvRunner (``BatchedDepointEnv.reset(seed=)``: RLlib
seeds it at the first reset with its per-worker seed), so the draws differ from the sync path's (one
generator per sub-env), not their distribution.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector.utils import batch_space

from .batched import BatchedDepointEnv
from .config import ScenarioConfig, load_scenario
from .parallel import OBS_LIMIT


def vector_info(info: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A batched info (E, ...) per key in gymnasium's vector format: each key with its ``_key`` mask (all
    envs report every key), which ``DictInfoToList`` turns into one dict per env."""
    out = {}
    for key, value in info.items():
        value = np.asarray(value)
        out[key], out[f"_{key}"] = value, np.ones(value.shape[0], dtype=bool)
    return out


class DepointTeamVectorEnv(gym.vector.VectorEnv):
    """E team envs (action Box(-1, 1, (N*d,)) each, observation the (H, F) block, or (H*F,) with ``flatten``)
    on one ``BatchedDepointEnv``."""

    metadata = {"render_modes": [], "autoreset_mode": gym.vector.AutoresetMode.NEXT_STEP}

    def __init__(self, cfg: ScenarioConfig | dict | str | None = None, num_envs: int = 1, seed: int | None = None,
                 n_uavs: int | None = None, flatten: bool = False):
        cfg = load_scenario(cfg if cfg is not None else {}, n_uavs=n_uavs)
        self.cfg, self.num_envs, self._flatten = cfg, int(num_envs), bool(flatten)
        self._env = BatchedDepointEnv(cfg, num_envs=self.num_envs, seed=seed)
        shape = self._env.obs_shape if not flatten else (int(np.prod(self._env.obs_shape)),)
        n, d = cfg.geometry.n_uavs, cfg.geometry.dims
        self.single_observation_space = gym.spaces.Box(-OBS_LIMIT, OBS_LIMIT, shape=shape, dtype=np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, shape=(n * d,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._shape = (self.num_envs, n, d)
        self._ended = False  # the last step ended the episodes: the next step resets them

    @property
    def batched(self) -> BatchedDepointEnv:
        return self._env

    def _obs(self, obs: np.ndarray) -> np.ndarray:
        return obs.reshape(self.num_envs, -1) if self._flatten else obs

    def reset(self, *, seed=None, options=None):
        self._ended = False
        obs = self._env.reset(seed=seed, positions_deg=(options or {}).get("positions_deg"))
        return self._obs(obs), vector_info(self._env.last_info)

    def step(self, actions):
        e = self.num_envs
        if self._ended:  # NEXT_STEP autoreset: this step starts the next episodes
            obs, info = self.reset()
            return obs, np.zeros(e), np.zeros(e, bool), np.zeros(e, bool), info
        obs, reward, truncated, info = self._env.step(np.asarray(actions, float).reshape(self._shape))
        self._ended = bool(np.any(truncated))
        return self._obs(obs), np.asarray(reward, float), np.zeros(e, bool), np.asarray(truncated, bool), vector_info(info)

    def close(self, **kwargs):
        pass
