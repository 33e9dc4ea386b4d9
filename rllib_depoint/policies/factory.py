"""Scenario + policy YAML -> a ready ``TD3Config`` (what the CLI, tuning and the tests build from)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .algorithm import TD3Config
from .config import PolicyConfig, load_policy_config


def make_algorithm_config(
    scenario_cfg_or_path: Any,
    policy_cfg_or_path: str | Path | dict | PolicyConfig,
    seed: int | None = 0,
    *,
    n_uavs: int | None = None,
    num_env_runners: int = 0,
    num_envs_per_env_runner: int = 1,
    rollout_fragment_length: int = 50,
    env_steps_per_iteration: int | None = None,
    minibatches_per_update: int = 50,
    torch_num_threads: int = 1,
    **policy_overrides: Any,
) -> TD3Config:
    """Build a ``TD3Config`` for one scenario and one policy structure.

    ``policy_overrides`` are dotted keys of the policy YAML (``**{"td3.warmup_steps": 500}``).
    ``env_steps_per_iteration`` defaults to one episode per env.  The scenario travels as a dict in
    ``env_config`` so remote EnvRunners need no access to the YAML file.
    """
    from ..env import MULTI_AGENT_ENV, TEAM_ENV, load_scenario, register_envs

    scen = load_scenario(scenario_cfg_or_path, n_uavs=n_uavs)
    pol = load_policy_config(policy_cfg_or_path, **policy_overrides)
    register_envs()
    t = pol.td3
    team = pol.structure != "centralized"
    per_iter = env_steps_per_iteration or scen.episode.length * max(1, num_envs_per_env_runner) * max(1, num_env_runners)
    cfg = (
        TD3Config()
        .environment(MULTI_AGENT_ENV if team else TEAM_ENV,
                     env_config={"scenario": scen.model_dump(), "seed": seed})
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=num_envs_per_env_runner,
                     rollout_fragment_length=rollout_fragment_length)
        .learners(num_learners=0)
        .training(
            structure=pol.structure, gamma=t.gamma, tau=t.tau, actor_lr=t.actor_lr, critic_lr=t.critic_lr,
            train_batch_size_per_learner=t.batch_size, hidden=list(t.hidden), policy_delay=t.policy_delay,
            target_noise=t.target_noise, target_noise_clip=t.target_noise_clip,
            exploration_noise=t.exploration_noise, num_steps_sampled_before_learning_starts=t.warmup_steps,
            updates_per_env_step=t.updates_per_env_step, replay_buffer_capacity=t.buffer_capacity,
            estimator_config=pol.estimator.model_dump(), env_steps_per_iteration=per_iter,
            minibatches_per_update=minibatches_per_update, torch_num_threads=torch_num_threads,
            metrics_start_step=scen.reward.start_step,
        )
        .debugging(seed=seed)
    )
    cfg._finalize_structure()
    return cfg
