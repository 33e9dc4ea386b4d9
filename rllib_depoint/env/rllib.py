"""RLlib registration of the de-pointing envs.

``depoint_multi``: the PettingZoo env wrapped as an RLlib ``MultiAgentEnv`` (agents uav_i);
``depoint_team``: the gymnasium env that controls all UAVs.  Both take ``env_config`` keys
``scenario`` (YAML path or dict), ``n_uavs`` (optional override) and ``seed``.
"""

from __future__ import annotations

from .parallel import DepointParallelEnv, DepointTeamEnv

MULTI_AGENT_ENV = "depoint_multi"
TEAM_ENV = "depoint_team"


def _seed(env_config) -> int | None:
    seed = env_config.get("seed")
    if seed is None:
        return None
    # distinct streams per EnvRunner and per vector index, reproducible from the base seed
    worker = getattr(env_config, "worker_index", 0)
    vector = getattr(env_config, "vector_index", 0)
    return int(seed) + 1000 * int(worker) + int(vector)


def make_multi_agent_env(env_config):
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    return ParallelPettingZooEnv(DepointParallelEnv(env_config.get("scenario"), seed=_seed(env_config),
                                                    n_uavs=env_config.get("n_uavs")))


def make_team_env(env_config):
    return DepointTeamEnv(env_config.get("scenario"), seed=_seed(env_config), n_uavs=env_config.get("n_uavs"))


def register_envs() -> None:
    """Register both env names with Ray Tune's registry (idempotent)."""
    from ray.tune.registry import register_env

    register_env(MULTI_AGENT_ENV, make_multi_agent_env)
    register_env(TEAM_ENV, make_team_env)
