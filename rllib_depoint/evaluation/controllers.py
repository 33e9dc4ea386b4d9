"""Non-learning controllers: what a test engineer runs before (and beside) RL.

A controller maps the env's state to actions (E, N, d) in [-1, 1]; ``initial_positions_deg`` says where the
UAVs are placed at reset (None: at random, as for RL policies).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..env.batched import BatchedDepointEnv
from ..physics.crb import optimal_static_formation


@lru_cache(maxsize=32)
def _formation_cached(cfg_json: str) -> np.ndarray:
    from ..env.config import ScenarioConfig
    from ..env.scenario import build_scenario

    cfg = ScenarioConfig.model_validate_json(cfg_json)
    sc = build_scenario(cfg)
    return optimal_static_formation(sc.pattern, sc.noise, cfg.geometry.n_uavs, prior_rms_deg=cfg.motion.rms_deg,
                                    area_halfwidth_deg=cfg.geometry.area_halfwidth_deg,
                                    min_separation_deg=cfg.geometry.collision_distance_deg)


def crb_optimal_formation(env: BatchedDepointEnv) -> np.ndarray:
    """CRB-optimal static formation (N, d), degrees, averaged over the scenario's de-pointing motion."""
    return _formation_cached(env.cfg.model_dump_json()).copy()


class StaticController:
    """Sensors fixed at the CRB-optimal formation around the nominal direction (the paper's static rows)."""

    name = "static"

    def __init__(self, env: BatchedDepointEnv):
        self.formation = crb_optimal_formation(env)

    def initial_positions_deg(self, env: BatchedDepointEnv) -> np.ndarray:
        return self.formation

    def reset(self, env: BatchedDepointEnv) -> None:
        pass

    def act(self, obs: np.ndarray, env: BatchedDepointEnv) -> np.ndarray:
        return np.zeros((env.num_envs, env.n_uavs, env.dims))


class RandomController:
    """UAVs that move at random (uniform actions): the floor a learning test must beat."""

    name = "random"

    def __init__(self, env: BatchedDepointEnv, seed: int = 0):
        self._rng = np.random.default_rng(seed)

    def initial_positions_deg(self, env):
        return None

    def reset(self, env):
        pass

    def act(self, obs, env):
        return self._rng.uniform(-1.0, 1.0, size=(env.num_envs, env.n_uavs, env.dims))
