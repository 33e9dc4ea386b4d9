"""Scenario + policy YAML -> a ready ``TD3Config`` (what the CLI, tuning and the tests build from)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..env import load_scenario, register_envs
from .algorithm import TD3Config
from .config import PolicyConfig, load_policy_config
from .gru_warm_start import check_warm_start_scenario
from .overrides import apply_depoint_overrides, configure_env, policy_training_fields

__all__ = ["apply_depoint_overrides", "make_algorithm_config"]  # the former kept importable from here


def make_algorithm_config(
    scenario_cfg_or_path: Any,
    policy_cfg_or_path: str | Path | dict | PolicyConfig,
    seed: int | None = 0,
    *,
    n_uavs: int | None = None,
    num_env_runners: int = 0,
    num_learners: int = 0,
    num_envs_per_env_runner: int | None = None,
    rollout_fragment_length: int = 50,
    env_steps_per_iteration: int | None = None,
    minibatches_per_update: int = 50,
    torch_num_threads: int = 1,
    **policy_overrides: Any,
) -> TD3Config:
    """Build a ``TD3Config`` for one scenario and one policy structure.

    ``policy_overrides`` are dotted keys of the policy YAML (``**{"td3.warmup_steps": 500}``).
    ``num_learners`` > 0 puts the Learner in Ray actors; > 1 trains data-parallel (learner.py).
    ``num_envs_per_env_runner`` None: the policy YAML's ``env_runners.num_envs_per_env_runner``.
    ``env_steps_per_iteration`` defaults to one episode per env.  The scenario travels as a dict in
    ``env_config`` so remote EnvRunners need no access to the YAML file.
    """
    scen = load_scenario(scenario_cfg_or_path, n_uavs=n_uavs)
    pol = load_policy_config(policy_cfg_or_path, **policy_overrides)
    if pol.estimator.kind == "gru" and pol.estimator.warm_start.episodes:
        check_warm_start_scenario(scen)  # before anything is built or written (a ConfigError: exit 2)
    register_envs()
    if num_envs_per_env_runner is None:
        num_envs_per_env_runner = pol.env_runners.num_envs_per_env_runner
    per_iter = env_steps_per_iteration or scen.episode.length * max(1, num_envs_per_env_runner) * max(1, num_env_runners)
    cfg = (
        TD3Config()
        .env_runners(num_env_runners=num_env_runners, rollout_fragment_length=rollout_fragment_length)
        .learners(num_learners=num_learners)
        .training(
            **policy_training_fields(pol, scen), env_steps_per_iteration=per_iter,
            minibatches_per_update=minibatches_per_update, torch_num_threads=torch_num_threads,
        )
        .debugging(seed=seed)
    )
    configure_env(cfg, pol, scen, seed, num_envs_per_env_runner)
    cfg._finalize_structure()
    return cfg
