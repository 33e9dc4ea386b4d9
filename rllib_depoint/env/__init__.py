"""The multi-agent de-pointing environment: config, batched core, PettingZoo/gymnasium views, RLlib names."""

from .batched import BatchedDepointEnv, ObsLayout, obs_layout, pair_collisions
from .config import ScenarioConfig, load_scenario
from .parallel import DepointParallelEnv, DepointTeamEnv
from .rllib import (
    MULTI_AGENT_ENV,
    MULTI_AGENT_FLAT_ENV,
    TEAM_ENV,
    TEAM_FLAT_ENV,
    TEAM_VECTORIZE_MODE,
    register_envs,
)
from .scenario import Scenario, build_scenario
from .vector import DepointTeamVectorEnv

__all__ = [
    "BatchedDepointEnv", "DepointParallelEnv", "DepointTeamEnv", "DepointTeamVectorEnv", "MULTI_AGENT_ENV", "MULTI_AGENT_FLAT_ENV", "ObsLayout",
    "Scenario", "ScenarioConfig", "TEAM_ENV", "TEAM_FLAT_ENV", "TEAM_VECTORIZE_MODE", "build_scenario", "load_scenario", "obs_layout", "pair_collisions",
    "register_envs",
]
