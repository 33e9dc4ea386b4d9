"""Scenario + policy YAML -> a ready ``TD3Config`` (what the CLI, tuning and the tests build from)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .algorithm import TD3Config
from .config import PolicyConfig, load_policy_config, td3_training_fields


def make_algorithm_config(
    scenario_cfg_or_path: Any,
    policy_cfg_or_path: str | Path | dict | PolicyConfig,
    seed: int | None = 0,
    *,
    n_uavs: int | None = None,
    num_env_runners: int = 0,
    num_learners: int = 0,
    num_envs_per_env_runner: int = 1,
    rollout_fragment_length: int = 50,
    env_steps_per_iteration: int | None = None,
    minibatches_per_update: int = 50,
    torch_num_threads: int = 1,
    **policy_overrides: Any,
) -> TD3Config:
    """Build a ``TD3Config`` for one scenario and one policy structure.

    ``policy_overrides`` are dotted keys of the policy YAML (``**{"td3.warmup_steps": 500}``).
    ``num_learners`` > 0 puts the Learner in Ray actors; > 1 trains data-parallel (learner.py).
    ``env_steps_per_iteration`` defaults to one episode per env.  The scenario travels as a dict in
    ``env_config`` so remote EnvRunners need no access to the YAML file.
    """
    from ..env import MULTI_AGENT_ENV, TEAM_ENV, load_scenario, register_envs

    scen = load_scenario(scenario_cfg_or_path, n_uavs=n_uavs)
    pol = load_policy_config(policy_cfg_or_path, **policy_overrides)
    register_envs()
    team = pol.structure != "centralized"
    per_iter = env_steps_per_iteration or scen.episode.length * max(1, num_envs_per_env_runner) * max(1, num_env_runners)
    cfg = (
        TD3Config()
        .environment(MULTI_AGENT_ENV if team else TEAM_ENV,
                     env_config={"scenario": scen.model_dump(), "seed": seed})
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=num_envs_per_env_runner,
                     rollout_fragment_length=rollout_fragment_length)
        .learners(num_learners=num_learners)
        .training(
            **_policy_training_fields(pol, scen), env_steps_per_iteration=per_iter,
            minibatches_per_update=minibatches_per_update, torch_num_threads=torch_num_threads,
        )
        .debugging(seed=seed)
    )
    cfg._finalize_structure()
    return cfg


def _policy_training_fields(pol: PolicyConfig, scen) -> dict[str, Any]:
    """The ``TD3Config.training()`` fields that come from the policy YAML (and the scenario's reward start)."""
    # the same field mapping that gives TD3Config() its defaults (policies/config.py)
    return dict(structure=pol.structure, **td3_training_fields(pol.td3, pol.estimator),
                metrics_start_step=scen.reward.start_step)


# --- sweeps (rllib_depoint/tune): dotted YAML fields carried by the TD3Config itself ----------------------
def apply_depoint_overrides(cfg: TD3Config) -> None:
    """Resolve ``cfg.depoint_overrides`` into the config, in place (called by ``TD3Config.validate``).

    ``depoint_overrides`` = ``{"scenario_base": <scenario dict or YAML path>, "policy_base": <policy dict or
    YAML path>, "n_uavs": <int or None>, "scenario": {dotted --env-set fields}, "policy": {dotted --set
    fields}}`` (other keys, e.g. a sweep's raw samples, are ignored).  The scenario and policy are loaded
    through ``load_scenario`` / ``load_policy_config``, so pydantic validates every value (a Tune sample
    included), and the env config and the policy's training fields are set from them.  Idempotent: it
    always starts from the bases, so validating a copy of the config again gives the same result.
    """
    from ..env import MULTI_AGENT_ENV, TEAM_ENV, load_scenario, register_envs

    ov = cfg.depoint_overrides
    scen = load_scenario(ov["scenario_base"], n_uavs=ov.get("n_uavs"), **dict(ov.get("scenario") or {}))
    pol = load_policy_config(ov["policy_base"], **dict(ov.get("policy") or {}))
    register_envs()
    team = pol.structure != "centralized"
    seed = (cfg.env_config or {}).get("seed", cfg.seed)
    cfg.environment(MULTI_AGENT_ENV if team else TEAM_ENV, env_config={"scenario": scen.model_dump(), "seed": seed})
    cfg.training(**_policy_training_fields(pol, scen))
